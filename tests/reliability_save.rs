//! A result that cannot be saved never reaches the robot: the real `cellcal run` binary
//! with a data dir it cannot write a result into (RLIMIT_FSIZE, which holds for root
//! too), a whole ushape-tool run played against it, `FINISH` → `ERR 500`, then `GET` →
//! `ERR 414` (nothing finished), and the previous saved result untouched on disk.
//!
//! The file size limit is set on this test process before the daemon is spawned, so the
//! daemon inherits it (and SIGXFSZ ignored, so a write past it fails with EFBIG instead
//! of killing the process). Only this one test runs in this binary: the limit is
//! process-wide. The harness's own files (config, the stored previous result) are far
//! below it; a ushape-tool record with its raw inputs is far above it.

mod procedure_support;

use cellcal::geometry::{rot_from_euler_zyx_deg, Pose, Rot, Vec3};
use cellcal::procedure::config::ProcedureConfig;
use cellcal::time::{Nanos, MS};
use procedure_support::sim::record;
use procedure_support::{pos, Cell};

/// Bytes one file may grow to. The previous result stored by the harness is ~1 kB; the
/// new record with its inputs is hundreds of kB.
const FILE_SIZE_LIMIT: u64 = 64 * 1024;

const RADIUS: f64 = 4.0;
const HYST: f64 = 0.05;
const OBJECT: &str = "utool4";

fn crossing() -> Vec3 {
    Vec3::new(600.0, -200.0, 500.0)
}
fn beam_dirs() -> [Vec3; 2] {
    [
        Vec3::new(1.0, 1.0, 0.0).normalize(),
        Vec3::new(1.0, -1.0, 0.0).normalize(),
    ]
}
fn axis_e() -> Vec3 {
    Vec3::new(0.02, -0.01, 1.0).normalize()
}
fn tcp_e() -> Vec3 {
    axis_e() * 120.0
}
fn loop_rot() -> Rot {
    Rot::rotation_between(&axis_e(), &-Vec3::z()).expect("rotation")
}

/// Where the rod axis meets the beam plane.
fn axis_in_plane(p: &Pose) -> Vec3 {
    let a = p.transform_point(&Vec3::zeros());
    let u = p.transform_vector(&axis_e());
    let t = (crossing().z - a.z) / u.z;
    a + u * t
}

/// Beam edges from the rod's distance to each beam, with hysteresis (the same cell as
/// `tests/procedure_ushape_tool.rs`).
struct Beams {
    blocked: [bool; 2],
    last: [f64; 2],
    last_t: Nanos,
}

impl Beams {
    fn new() -> Self {
        Self {
            blocked: [false; 2],
            last: [f64::NAN; 2],
            last_t: 0,
        }
    }
    fn step(&mut self, t: Nanos, p: &Pose, cell: &mut Cell) {
        let q = axis_in_plane(p) - crossing();
        for (b, dir) in beam_dirs().iter().enumerate() {
            let d = (q - dir * q.dot(dir)).norm();
            let (threshold, now_blocked) = if self.blocked[b] {
                (RADIUS + HYST / 2.0, d < RADIUS + HYST / 2.0)
            } else {
                (RADIUS - HYST / 2.0, d < RADIUS - HYST / 2.0)
            };
            if now_blocked != self.blocked[b] && self.last[b].is_finite() {
                let f = (threshold - self.last[b]) / (d - self.last[b]);
                let te = self.last_t + ((t - self.last_t) as f64 * f) as Nanos;
                cell.edge(te, b as u8 + 1, now_blocked);
                self.blocked[b] = now_blocked;
            }
            self.last[b] = d;
        }
        self.last_t = t;
    }
}

/// A horizontal 12 mm loop around flange centre `fc`; returns the loop's answer.
fn run_loop(cell: &mut Cell, n: usize, fc: Vec3) -> Vec3 {
    cell.ok(&format!("BEGIN LOOP {n}"));
    let rot = loop_rot();
    let path = move |u: f64| {
        let a = u * std::f64::consts::TAU;
        Pose::new(fc + Vec3::new(a.cos(), a.sin(), 0.0) * 12.0, rot)
    };
    let mut beams = Beams::new();
    cell.motion(754, path, |t, p, c| beams.step(t, p, c));
    cell.wait_ms(10);
    pos(&cell.ok("END LOOP"))
}

fn tip_rot(k: usize) -> Rot {
    let tilt = match k {
        0 => rot_from_euler_zyx_deg(0.0, 0.0, 10.0),
        1 => rot_from_euler_zyx_deg(0.0, 10.0, 0.0),
        2 => rot_from_euler_zyx_deg(0.0, -8.0, 6.0),
        3 => rot_from_euler_zyx_deg(0.0, 6.0, -9.0),
        _ => rot_from_euler_zyx_deg(0.0, -9.0, -5.0),
    };
    tilt * loop_rot()
}

/// A lift along the axis from 10 mm below the crossing; each beam clears at its point.
fn run_tip(cell: &mut Cell, k: usize) {
    let rot = tip_rot(k);
    let u_b = rot * axis_e();
    let clear_at: Vec<f64> = beam_dirs()
        .iter()
        .map(|b| {
            let cos = u_b.dot(b).abs();
            RADIUS * cos / (1.0 - cos * cos).sqrt()
        })
        .collect();
    let start_tip = crossing() + u_b * 10.0;
    cell.ok(&format!("BEGIN TIP {}", k + 1));
    let path = move |s: f64| {
        let tip = start_tip - u_b * (20.0 * s);
        Pose::new(tip - rot * tcp_e(), rot)
    };
    let mut cleared = [false; 2];
    let mut last: Option<(Nanos, f64)> = None;
    cell.motion(1000, path, |t, _, c| {
        if let Some((t0, u0)) = last {
            let u1 = u0 + 0.001;
            let (along0, along1) = (20.0 * u0 - 10.0, 20.0 * u1 - 10.0);
            for (b, at) in clear_at.iter().enumerate() {
                if !cleared[b] && along0 < *at && along1 >= *at {
                    let f = (at - along0) / (along1 - along0);
                    c.edge(t0 + (MS as f64 * f) as Nanos, b as u8 + 1, false);
                    cleared[b] = true;
                }
            }
            last = Some((t, u1));
        } else {
            last = Some((t, 0.0));
        }
    });
    cell.wait_ms(10);
    pos(&cell.ok("END TIP"));
}

/// Limits every file this process and its children write to [`FILE_SIZE_LIMIT`], a write
/// past it failing with EFBIG.
fn limit_file_size() {
    let lim = libc::rlimit {
        rlim_cur: FILE_SIZE_LIMIT,
        rlim_max: FILE_SIZE_LIMIT,
    };
    // SAFETY: plain libc calls with valid arguments; no memory is shared.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
        assert_eq!(libc::setrlimit(libc::RLIMIT_FSIZE, &lim), 0, "setrlimit");
    }
}

fn failed_save_is_not_served() {
    let previous = record(
        "ushape-tool",
        OBJECT,
        &[
            ("tframe_trans", "[1,2,3]".into()),
            ("crossing", "[600,-200,500]".into()),
        ],
    );
    let mut cell = Cell::with_known(ProcedureConfig::default(), 21, vec![previous]);
    let latest = {
        let d = cell.daemon.as_ref().expect("the real binary");
        let found = d.files_under("results", &format!("{OBJECT}/latest.json"));
        found.first().cloned().expect("the previous result on disk")
    };
    let before = std::fs::read(&latest).expect("read the previous result");

    cell.ok(&format!("START ushape-tool {OBJECT}"));
    cell.ok(&format!("NOM RADIUS {RADIUS}"));
    let guess = crossing() - loop_rot() * (axis_e() * 90.0) + Vec3::new(3.0, -2.0, 0.0);
    let f1 = run_loop(&mut cell, 1, guess);
    let f2 = run_loop(&mut cell, 2, f1);
    run_loop(&mut cell, 3, f2 + Vec3::new(0.0, 0.0, 20.0));
    for k in 0..5 {
        run_tip(&mut cell, k);
    }
    let finish = cell.send("FINISH");
    println!("FINISH with the result file past RLIMIT_FSIZE -> {finish}");
    assert!(finish.starts_with("ERR 500"), "{finish}");
    for key in ["tframe_trans", "crossing", "quality"] {
        let r = cell.send(&format!("GET {key}"));
        println!("GET {key} -> {r}");
        assert!(
            r.starts_with("ERR 414"),
            "an unsaved result was served: {r}"
        );
    }
    assert_eq!(cell.send("STATUS"), "OK IDLE");
    let after = std::fs::read(&latest).expect("read the previous result again");
    assert_eq!(before, after, "the previous result changed");
    let d = cell.daemon.as_mut().expect("the real binary");
    assert!(d.new_records().is_empty(), "a record was written");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "paced on the wall clock: needs an optimised build (cargo test --release)"
)]
fn a_result_that_cannot_be_saved_is_not_served_through_the_real_binary() {
    limit_file_size();
    procedure_support::through_the_real_binary(failed_save_is_not_served);
}
