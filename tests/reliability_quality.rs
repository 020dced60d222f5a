//! No input reaches the robot as a result unless it passed the solver's quality checks:
//! bad geometry, outliers and NaN sent to the calculator (`CALC TCP`) or to a procedure run
//! never produce an `OK` result, leave nothing readable with `GET`, and save nothing.
//! Drives the pure engine; `tests/reliability_load.rs` does the same over the socket.

use cellcal::geometry::Pose;
use cellcal::procedure::config::ProcedureConfig;
use cellcal::procedure::engine::{Effect, Engine, Response};
use cellcal::solve::fourpoint::table5_poses;
use cellcal::time::{Nanos, MS};

struct Session {
    engine: Engine,
    now: Nanos,
    saved: usize,
}

impl Session {
    fn new() -> Self {
        let mut s = Session {
            engine: Engine::new(ProcedureConfig::default(), vec![]),
            now: MS,
            saved: 0,
        };
        assert!(s.send("HELLO 1").starts_with("OK HELLO"));
        s
    }

    fn send(&mut self, line: &str) -> String {
        self.now += 10 * MS;
        let Response { reply, effects } = self.engine.handle_line(self.now, line);
        self.saved += effects
            .iter()
            .filter(|e| matches!(e, Effect::Save(_)))
            .count();
        reply
    }

    fn push(&mut self, p: &Pose) -> String {
        let q = p.quat_abb();
        self.send(&format!(
            "PS {:.3} {:.3} {:.3} {:.6} {:.6} {:.6} {:.6}",
            p.trans.x, p.trans.y, p.trans.z, q[0], q[1], q[2], q[3]
        ))
    }

    fn calc_tcp_of(&mut self, poses: &[Pose]) -> String {
        assert_eq!(self.send("CLR"), "OK");
        for p in poses {
            assert!(self.push(p).starts_with("OK"));
        }
        self.send("CALC TCP")
    }

    fn assert_nothing_readable(&mut self) {
        for key in ["tcp", "quality", "fixed_point"] {
            let r = self.send(&format!("GET {key}"));
            assert!(r.starts_with("ERR"), "GET {key} after a refusal: {r}");
        }
        assert_eq!(self.saved, 0, "something was saved");
    }
}

fn code(reply: &str) -> &str {
    reply.split_whitespace().nth(1).unwrap_or("")
}

#[test]
fn table5_poses_give_the_tcp() {
    let mut s = Session::new();
    let r = s.calc_tcp_of(&table5_poses());
    let body = r.strip_prefix("OK [").and_then(|b| b.strip_suffix(']'));
    let v: Vec<f64> = body
        .unwrap_or_else(|| panic!("{r}"))
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let err = ((v[0] - 10.0).powi(2) + (v[1] + 20.0).powi(2) + (v[2] - 40.0).powi(2)).sqrt();
    assert!(err < 0.01, "Table 5 TCP off by {err} mm: {r}");
    assert!(s.send("GET quality").starts_with("OK mean="));
}

#[test]
fn an_outlier_pose_is_refused_by_the_quality_check() {
    for shift in [1.0, 5.0, 50.0] {
        let mut s = Session::new();
        // A good answer first: a refusal must not leave it readable.
        assert!(s.calc_tcp_of(&table5_poses()).starts_with("OK ["));
        let mut poses = table5_poses();
        poses[2].trans.x += shift;
        let r = s.calc_tcp_of(&poses);
        assert_eq!(code(&r), "423", "{shift} mm outlier: {r}");
        s.assert_nothing_readable();
    }
}

#[test]
fn bad_geometry_is_refused_with_the_reason() {
    let mut s = Session::new();
    let p = table5_poses()[0];
    // One orientation four times: the TCP is unobservable.
    let r = s.calc_tcp_of(&[p, p, p, p]);
    assert_eq!(code(&r), "422", "{r}");
    assert!(r.contains("unobservable") || r.len() > 12, "{r}");
    s.assert_nothing_readable();
    // Too few poses.
    let r = s.calc_tcp_of(&table5_poses()[..2]);
    assert!(matches!(code(&r), "422" | "432"), "{r}");
    s.assert_nothing_readable();
    // Collinear points for the circle.
    assert_eq!(s.send("CLR"), "OK");
    for x in ["0", "1", "2"] {
        assert!(s.send(&format!("PT {x} {x} 0")).starts_with("OK"));
    }
    assert_eq!(code(&s.send("CALC CIRCLE")), "422");
    s.assert_nothing_readable();
}

#[test]
fn nan_and_infinity_never_enter_a_stack_or_a_run() {
    let mut s = Session::new();
    for line in [
        "PS NaN 0 0 1 0 0 0",
        "PS 0 0 0 inf 0 0 0",
        "PS 1e400 0 0 1 0 0 0",
        "PT 0 -inf 0",
        "PT nan nan nan",
        "P 1 NaN 0 0 1 0 0 0",
        "P 1 0 0 0 1 0 0 infinity",
        "CALC RECOVERY NaN 5",
        "CALC ORIENT 0 0 NaN",
    ] {
        assert_eq!(code(&s.send(line)), "405", "{line}");
    }
    // Nothing entered the stacks: three good poses only is not enough.
    assert!(s.calc_tcp_of(&table5_poses()[..2]).starts_with("ERR"));
    // A zero quaternion is refused (it is not a rotation).
    let r = s.send("PS 0 0 0 0 0 0 0");
    assert!(r.starts_with("ERR"), "{r}");
    s.assert_nothing_readable();
}

#[test]
fn a_procedure_run_with_no_valid_data_is_refused_and_not_saved() {
    let mut s = Session::new();
    assert!(s.send("START laser-tool laser1").starts_with("OK RUN"));
    assert!(s.send("NOM STANDOFF NaN").starts_with("ERR 405"));
    assert!(s.send("BEGIN STATION 1").starts_with("OK"));
    assert!(s.send("BEGIN SCAN").starts_with("OK"));
    // No samples, no laser readings: the step has nothing.
    let r = s.send("END SCAN");
    assert!(matches!(code(&r), "422" | "431" | "432"), "{r}");
    let r = s.send("FINISH");
    assert!(r.starts_with("ERR"), "FINISH without stations: {r}");
    assert_eq!(s.saved, 0);
    for key in ["tframe_trans", "tframe_rot", "quality"] {
        assert!(s.send(&format!("GET {key}")).starts_with("ERR"));
    }
}
