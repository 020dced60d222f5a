//! The ushape-object procedure (4.4.2) against the beam physics of drawn cells: a drill
//! bit of unknown radius on the flange through the fixed U-tool, and the mirror case
//! (the U-tool on the flange, a rod fixed in the cell); plus the session cases.

mod procedure_support;

use cellcal::geometry::{angle_between_vectors_deg, rot_from_euler_zyx_deg, Pose, Rot, Vec3};
use cellcal::procedure::config::ProcedureConfig;
use cellcal::rapid::literal::format_pos;
use cellcal::sim::beams::UTool;
use cellcal::sim::truth::Truth;
use procedure_support::sim::{record, SimCell};
use procedure_support::utool::{run_loop, run_move, Blocker};
use procedure_support::{orient, pos, Cell};

const LOOP_HEIGHT: f64 = 30.0;
const LIFT: f64 = 20.0;
const TIP_SPEED: f64 = 20.0;

fn down() -> Rot {
    rot_from_euler_zyx_deg(0.0, 180.0, 0.0)
}

/// A U-tool record as ushape-tool would leave it: `crossing` (B) and `tframe_trans`.
fn utool_record(
    name: &str,
    crossing_b: Vec3,
    tframe_trans: Vec3,
) -> cellcal::record::CalibrationRecord {
    record(
        "ushape-tool",
        name,
        &[
            ("crossing", format_pos(&crossing_b)),
            ("tframe_trans", format_pos(&tframe_trans)),
        ],
    )
}

struct Run {
    sim: SimCell,
    utool: UTool,
    blocker: Blocker,
}

impl Run {
    fn lp(&mut self, n: usize, centre: Vec3, rot: Rot) -> String {
        run_loop(
            &mut self.sim,
            &self.utool,
            &self.blocker,
            n,
            centre,
            rot,
            Vec3::x(),
            Vec3::z(),
        )
    }

    fn tip(&mut self, from: Pose, to: Pose) -> String {
        run_move(
            &mut self.sim,
            &self.utool,
            &self.blocker,
            "BEGIN TIP 1",
            "END TIP",
            from,
            to,
            TIP_SPEED,
        )
    }
}

fn ok_pos(reply: &str) -> Vec3 {
    assert!(reply.starts_with("OK ["), "{reply}");
    pos(reply.trim_start_matches("OK "))
}

/// Loops 1-3 and the tip; `flange_at_loop1` puts the part to measure 30 mm past the beams.
fn run_procedure(run: &mut Run, start_line: &str, mount: &str, flange_at_loop1: Vec3) {
    run.sim.cell.ok(start_line);
    run.sim.cell.ok(&format!("NOM MOUNT {mount}"));
    let f1 = ok_pos(&run.lp(1, flange_at_loop1, down()));
    let f2 = ok_pos(&run.lp(2, f1 + Vec3::z() * LIFT, down()));
    assert!(((f2 - f1).norm() - LIFT).abs() < 1.0, "{f1} {f2}");
    let axis_rot = orient(&run.sim.cell.ok("GET axis_rot"));
    let f3 = ok_pos(&run.lp(3, f1, axis_rot));
    let from = Pose::new(f3, axis_rot);
    let to = Pose::new(f3 + Vec3::z() * (LOOP_HEIGHT + 4.0), axis_rot);
    ok_pos(&run.tip(from, to));
    let r = run.sim.cell.send("FINISH");
    assert!(r.starts_with("OK DONE"), "{r}");
}

#[test]
fn drill_tip_and_axis_from_the_beam_physics() {
    for seed in [2u64, 8, 13] {
        let (truth, nominal) = Truth::draw(seed);
        let (cross, _) = truth.utool.crossing().expect("crossing");
        let drill = truth.drill;
        let known = vec![utool_record("rodtool", cross, truth.rod.tip_e)];
        let cell = Cell::with_known(ProcedureConfig::default(), seed, known);
        // The nominal tip 30 mm below the beams.
        let f1 = nominal.utool.crossing + Vec3::z() * (nominal.drill.tip_e.z - LOOP_HEIGHT);
        let sim = SimCell::new(cell, Pose::new(f1 + Vec3::z() * 40.0, down()), seed);
        let mut run = Run {
            sim,
            utool: truth.utool,
            blocker: Blocker::OnFlange(drill),
        };
        run_procedure(&mut run, "START ushape-object drill1 rodtool", "flange", f1);
        let tip = pos(&run.sim.cell.ok("GET tframe_trans"));
        let z = orient(&run.sim.cell.ok("GET tframe_rot")) * Vec3::z();
        let tip_err = (tip - drill.tip_e).norm();
        let ang = angle_between_vectors_deg(&z, &drill.dir_e);
        let q = run.sim.cell.ok("GET quality");
        eprintln!(
            "seed {seed}: r {:.2} tip err {tip_err:.4} mm, axis {ang:.4} deg, {q}",
            drill.radius
        );
        assert!(tip_err < 0.06, "seed {seed}: tip off by {tip_err:.4} mm");
        assert!(ang < 0.2, "seed {seed}: axis off by {ang:.4} deg");
        assert_eq!(run.sim.cell.saved.len(), 1);
    }
}

#[test]
fn fixed_rod_tip_and_axis_in_the_mirror_case() {
    for seed in [2u64, 7] {
        let (truth, _) = Truth::draw(seed);
        let u = truth.utool_on_flange;
        let (cross_e, _) = u.crossing().expect("crossing");
        let rod = truth.fixed_rod;
        let known = vec![utool_record("flangeutool", Vec3::zeros(), cross_e)];
        let cell = Cell::with_known(ProcedureConfig::default(), seed, known);
        // Flange orientation down: the crossing 120 mm below the flange; put it 30 mm
        // below the rod's (nominal-ish) tip.
        let tip_guess = rod.root + Vec3::z() * 110.0;
        let f1 = tip_guess - Vec3::z() * LOOP_HEIGHT - down() * cross_e;
        let sim = SimCell::new(cell, Pose::new(f1 + Vec3::z() * 60.0, down()), seed);
        let mut run = Run {
            sim,
            utool: u,
            blocker: Blocker::Fixed(rod),
        };
        run_procedure(
            &mut run,
            "START ushape-object rod1 flangeutool",
            "fixed",
            f1,
        );
        let tip = pos(&run.sim.cell.ok("GET uframe_trans"));
        let z = orient(&run.sim.cell.ok("GET uframe_rot")) * Vec3::z();
        let tip_err = (tip - rod.tip).norm();
        let ang = angle_between_vectors_deg(&z, &(rod.tip - rod.root));
        let q = run.sim.cell.ok("GET quality");
        eprintln!("mirror seed {seed}: tip err {tip_err:.4} mm, axis {ang:.4} deg, {q}");
        assert!(tip_err < 0.06, "seed {seed}: tip off by {tip_err:.4} mm");
        assert!(ang < 0.2, "seed {seed}: axis off by {ang:.4} deg");
    }
}

#[test]
fn order_count_and_refusals() {
    let seed = 3;
    let (truth, nominal) = Truth::draw(seed);
    let (cross, _) = truth.utool.crossing().expect("crossing");
    let known = vec![utool_record("rodtool", cross, truth.rod.tip_e)];
    let cell = Cell::with_known(ProcedureConfig::default(), seed, known);
    let f1 = nominal.utool.crossing + Vec3::z() * (nominal.drill.tip_e.z - LOOP_HEIGHT);
    let sim = SimCell::new(cell, Pose::new(f1 + Vec3::z() * 40.0, down()), seed);
    let mut run = Run {
        sim,
        utool: truth.utool,
        blocker: Blocker::OnFlange(truth.drill),
    };
    let c = &mut run.sim.cell;
    assert!(c.send("START ushape-object drill1").starts_with("ERR 404"));
    assert!(c
        .send("START ushape-object drill1 nosuch")
        .starts_with("ERR 414"));
    c.ok("START ushape-object drill1 rodtool");
    assert!(c.send("GET axis_rot").starts_with("ERR 409"));
    assert!(c.send("BEGIN TIP 1").starts_with("ERR 409"));
    assert!(c.send("BEGIN LOOP 2").starts_with("ERR 409"));
    assert!(c.send("BEGIN LIFT 1").starts_with("ERR 409"));
    // A loop with no edges: not enough data, the loop can be redone.
    c.ok("BEGIN LOOP 1");
    assert!(c.send("END LOOP").starts_with("ERR 432"));
    let f = ok_pos(&run.lp(1, f1, down()));
    assert!(run.sim.cell.send("NOM MOUNT fixed").starts_with("ERR 409"));
    // Loop 2 at the same height: the axis is unobservable, refused, loop 2 again.
    let r = run.lp(2, f, down());
    assert!(r.starts_with("ERR 422"), "{r}");
    assert!(run.sim.cell.send("GET axis_rot").starts_with("ERR 409"));
    ok_pos(&run.lp(2, f + Vec3::z() * LIFT, down()));
    let axis_rot = orient(&run.sim.cell.ok("GET axis_rot"));
    // Loop 3 in the wrong orientation is refused.
    let wrong = rot_from_euler_zyx_deg(0.0, 0.0, 2.0) * axis_rot;
    assert!(run.lp(3, f, wrong).starts_with("ERR 422"));
    let f3 = ok_pos(&run.lp(3, f, axis_rot));
    // A tip that never leaves the beams: 432, then the real one.
    let from = Pose::new(f3, axis_rot);
    let short = Pose::new(f3 + Vec3::z() * 5.0, axis_rot);
    assert!(run.tip(from, short).starts_with("ERR 432"));
    assert!(run.sim.cell.send("FINISH").starts_with("ERR 432"));
    let to = Pose::new(f3 + Vec3::z() * (LOOP_HEIGHT + 4.0), axis_rot);
    ok_pos(&run.tip(Pose::new(f3, axis_rot), to));
    assert!(run.sim.cell.send("BEGIN TIP 2").starts_with("ERR 409"));
    assert!(run.sim.cell.send("ABORT").starts_with("OK ABORTED"));
    assert!(run.sim.cell.saved.is_empty());
}

/// ushape-object (drill) against the real `cellcal run` binary: lines over TCP on 127.0.0.1, laser
/// frames through a pseudo-terminal, beam edges as the controller's `E` lines.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "paced on the wall clock: needs an optimised build (cargo test --release)"
)]
fn drill_tip_and_axis_from_the_beam_physics_through_the_real_binary() {
    procedure_support::through_the_real_binary(drill_tip_and_axis_from_the_beam_physics);
}

/// ushape-object, mirror case against the real `cellcal run` binary: lines over TCP on 127.0.0.1, laser
/// frames through a pseudo-terminal, beam edges as the controller's `E` lines.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "paced on the wall clock: needs an optimised build (cargo test --release)"
)]
fn fixed_rod_tip_and_axis_in_the_mirror_case_through_the_real_binary() {
    procedure_support::through_the_real_binary(fixed_rod_tip_and_axis_in_the_mirror_case);
}
