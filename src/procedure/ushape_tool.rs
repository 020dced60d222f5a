//! `ushape-tool` (4.4.1): the U-tool's beam crossing in B and the rod calibrator's TCP.
//!
//! Each `END LOOP` solves the loop's eight edges for the flange position with the rod
//! axis through the crossing (4.4.1.2); loops 2 (re-centred) and 3 (lifted) give the rod
//! axis in E. A loop after those, in the next tip's tilted orientation, aims that tip: it
//! gives the flange position with the tilted axis through the crossing, so the lift's
//! recovery (which assumes exactly that) holds whatever the crossing's height. Without
//! it the four-point fit returns the rod point the tilts pivoted about, not the tip.
//! Each `END TIP` takes the flange pose when the last beam cleared during the
//! lift along the axis, and moves it back along the axis by the exact recovery
//! ([`ushape::recovery_exact`]: the tip centre is `r·|cot φ|` past the crossing when a beam
//! at angle `φ` to the axis clears; the larger of the two beams' values, the beam that
//! clears last). Equation 12, `r·cos(angle)`, is its small-tilt form and is not used.
//! `FINISH` is the four-point solve over the tips: the TCP in E and the crossing in B.
//!
//! Pure state machine: the data arrive in each call's [`Ctx`].

use super::common::{
    delay_from_opposite_loops, end_in_phase, jv, last_clear_delayed, not_enough, out_of_order,
    record_loop, refused, Ctx, LoopFix, LoopRecord, Outcome, PairDelay, Phase, Procedure,
};
use super::config::ProcedureConfig;
use crate::align::Aligner;
use crate::geometry::{rot_with_z_along, Pose, Vec3};
use crate::protocol::reply::{figure, ErrorReply};
use crate::protocol::request::{Nominal, Step};
use crate::rapid::literal::{format_orient, format_pos};
use crate::record::Quality;
use crate::solve::fourpoint::{self, FourPointConfig};
use crate::solve::ushape;
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// Loops before the tips (find, re-centre, lift).
pub const AXIS_LOOPS: usize = 3;
/// Fewest tip orientations for `FINISH`.
pub const MIN_TIPS: usize = 4;

#[derive(Debug, Clone)]
struct LoopRec {
    record: LoopRecord,
    fix: LoopFix,
}

/// Loops 1 and 2 (same orientation, opposite directions) must share their orientation
/// within this to measure the residual delay, degrees.
const PAIR_ROT_TOL_DEG: f64 = 0.05;

/// The residual delay of the edge stamps, from loops 1 and 2, or why there is none.
#[derive(Debug, Clone, PartialEq)]
enum Delay {
    /// Loop 2 not done yet.
    Pending,
    /// Measured (and applied to every loop and tip).
    Measured(PairDelay),
    /// Not measurable; no delay applied.
    Unmeasured(String),
}

impl Delay {
    fn applied_ns(&self) -> crate::time::Nanos {
        match self {
            Delay::Measured(d) => d.delay_ns,
            _ => 0,
        }
    }

    fn json(&self) -> Value {
        match self {
            Delay::Pending => json!(null),
            Delay::Measured(d) => json!({
                "delay_ms": crate::time::to_ms(d.delay_ns),
                "sigma_ms": d.sigma_ns / 1e6,
                "disagreement_before_mm": d.disagreement_before_mm,
                "disagreement_mm": d.disagreement_mm,
                "sensitivity_mm_per_ms": d.sensitivity_mm_per_ms,
            }),
            Delay::Unmeasured(why) => json!({ "delay_ms": 0.0, "unmeasured": why }),
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct TipRec {
    raw: Pose,
    corrected: Pose,
    tilt_deg: f64,
    recovery_mm: f64,
    /// Whether an aim loop in this tip's orientation came just before it.
    aimed: bool,
    /// Loops done when this tip ended.
    loops_before: usize,
    /// How far the lift moved the axis off the aimed crossing (across the measured
    /// axis), mm; removed from `corrected`.
    drift_mm: f64,
}

/// An aim loop's orientation must match its tip's within this (degrees).
const AIM_ROT_TOL_DEG: f64 = 0.5;

/// The rod axis found by loops 2 and 3.
#[derive(Debug, Clone, Copy)]
struct Axis {
    in_e: Vec3,
    plane_up_b: Vec3,
    beam_dirs_b: [Vec3; 2],
    lift_mm: f64,
}

/// The ushape-tool state machine.
#[derive(Debug, Clone)]
pub struct UshapeToolRun {
    radius_mm: Option<f64>,
    phase: Phase,
    loops: Vec<LoopRec>,
    axis: Option<Axis>,
    tips: Vec<TipRec>,
    delay: Delay,
}

impl Default for UshapeToolRun {
    fn default() -> Self {
        Self::new()
    }
}

impl UshapeToolRun {
    /// A new run.
    pub fn new() -> Self {
        Self {
            radius_mm: None,
            phase: Phase::Between,
            loops: vec![],
            axis: None,
            tips: vec![],
            delay: Delay::Pending,
        }
    }

    fn end_loop(&mut self, ctx: &Ctx) -> Result<String, ErrorReply> {
        let record = record_loop(ctx)?;
        let fix = record.solve(self.delay.applied_ns())?;
        tracing::info!(
            step = "loop",
            n = self.loops.len() + 1,
            crossing = ?fix.crossing(),
            beam_angle_deg = fix.result.beam_angle_deg,
            skew_mm = fix.result.offset_mm,
            chords_mm = ?fix.result.chords_mm,
            delay_ms = crate::time::to_ms(fix.applied_delay_ns),
            "loop solved"
        );
        self.loops.push(LoopRec { record, fix });
        if self.loops.len() == 2 {
            if let Err(e) = self.measure_delay(ctx.track) {
                self.loops.pop();
                return Err(e);
            }
        }
        if self.loops.len() == AXIS_LOOPS {
            match self.axis_from_loops() {
                Ok(a) => self.axis = Some(a),
                Err(e) => {
                    self.loops.pop();
                    return Err(e);
                }
            }
        }
        let at = match self.loops.as_slice() {
            [_, _] => self.low_crossing(),
            [.., last] => last.fix.crossing(),
            [] => return Err(not_enough("no loop")),
        };
        Ok(format_pos(&at))
    }

    /// The flange position with the axis through the crossing from loops 1 and 2: their
    /// mean once the residual delay is measured (opposite loops: what the delay's
    /// uncertainty leaves moves them opposite ways), else loop 2's.
    fn low_crossing(&self) -> Vec3 {
        match (self.loops.as_slice(), &self.delay) {
            ([a, b, ..], Delay::Measured(_)) => (a.fix.crossing() + b.fix.crossing()) / 2.0,
            ([_, b, ..], _) => b.fix.crossing(),
            ([a], _) => a.fix.crossing(),
            ([], _) => Vec3::zeros(),
        }
    }

    /// Loops 1 and 2 ran in opposite directions about the same crossing: the residual
    /// delay is where their crossings agree. Applied to both (re-solved) and every later
    /// edge of the run.
    fn measure_delay(&mut self, track: &Aligner) -> Result<(), ErrorReply> {
        // Loop 1 was placed under the clock mapping of its own few samples; both loops
        // are compared under the mapping of now.
        for l in &mut self.loops {
            l.record = l.record.replaced(track);
        }
        let [a, b] = self.loops.as_slice() else {
            return Err(not_enough("loops 1 and 2 measure the delay"));
        };
        let tilt = crate::geometry::angle_between_deg(&a.fix.rot, &b.fix.rot);
        if tilt > PAIR_ROT_TOL_DEG {
            let why = format!("loops 1 and 2 differ in orientation by {tilt:.3} deg");
            tracing::warn!(reason = %why, "no residual delay measured");
            self.delay = Delay::Unmeasured(why);
            return Ok(());
        }
        let d = delay_from_opposite_loops(&a.record, &b.record)?;
        if !d.usable() {
            let why = format!(
                "the opposite loops see {:.2} ± {:.2} ms: too uncertain to apply",
                crate::time::to_ms(d.delay_ns),
                d.sigma_ns / 1e6
            );
            tracing::info!(reason = %why, "no residual delay applied");
            self.delay = Delay::Unmeasured(why);
            return Ok(());
        }
        tracing::info!(
            delay_ms = crate::time::to_ms(d.delay_ns),
            sigma_ms = d.sigma_ns / 1e6,
            disagreement_before_mm = d.disagreement_before_mm,
            disagreement_mm = d.disagreement_mm,
            "residual delay from the opposite loops 1 and 2 (applied)"
        );
        for l in &mut self.loops {
            l.fix = l.record.solve(d.delay_ns)?;
        }
        self.delay = Delay::Measured(d);
        Ok(())
    }

    fn axis_from_loops(&self) -> Result<Axis, ErrorReply> {
        let [first, .., second, third] = self.loops.as_slice() else {
            return Err(not_enough("three loops needed for the axis"));
        };
        let _ = second;
        let (f2, f3) = (self.low_crossing(), third.fix.crossing());
        let lift = f3 - f2;
        if lift.norm() < 5.0 {
            return Err(refused(format!(
                "loop 3 is only {:.2} mm from loop 2: lift 20 mm",
                lift.norm()
            )));
        }
        let mut up = first.fix.plane_normal;
        if up.dot(&lift) < 0.0 {
            up = -up;
        }
        // The axis crossing the beams moves toward the tip as the flange rises.
        let dir_b = -lift.normalize();
        Ok(Axis {
            in_e: third.fix.rot.inverse() * dir_b,
            plane_up_b: up,
            beam_dirs_b: first.fix.result.beam_dirs,
            lift_mm: lift.norm(),
        })
    }

    fn end_tip(&mut self, ctx: &Ctx) -> Result<String, ErrorReply> {
        let (Some(axis), Some(radius)) = (self.axis, self.radius_mm) else {
            return Err(out_of_order("TIP before the axis (3 loops) and NOM RADIUS"));
        };
        let (raw, _) = last_clear_delayed(ctx, &[1, 2], self.delay.applied_ns())?;
        let axis_b = raw.rot * axis.in_e;
        let cos_tilt = (-axis_b).dot(&axis.plane_up_b).clamp(-1.0, 1.0);
        if cos_tilt < 0.5 {
            return Err(refused(format!(
                "rod tilted {:.1} deg from the beam-plane normal (60 max)",
                cos_tilt.acos().to_degrees()
            )));
        }
        let tilt_deg = cos_tilt.acos().to_degrees();
        let mut recovery_mm = 0.0f64;
        for beam in &axis.beam_dirs_b {
            let s = ushape::recovery_exact(&axis_b, beam, radius)
                .map_err(|e| refused(format!("tip recovery: {e}")))?;
            recovery_mm = recovery_mm.max(s);
        }
        // A lift not exactly along the rod moves the axis off the crossing the aim loop
        // found; the tip sits where the axis passes, so take that drift back.
        let aim = self.aim_loop(&raw).map(|l| l.fix.crossing());
        let drift = aim.map_or(Vec3::zeros(), |at| {
            let moved = raw.trans - at;
            moved - axis_b * moved.dot(&axis_b)
        });
        let corrected = Pose::new(raw.trans + axis_b * recovery_mm - drift, raw.rot);
        let aimed = aim.is_some();
        let drift_mm = drift.norm();
        tracing::info!(
            step = "tip",
            tilt_deg,
            recovery_mm,
            aimed,
            drift_mm,
            "tip found"
        );
        self.tips.push(TipRec {
            raw,
            corrected,
            tilt_deg,
            recovery_mm,
            aimed,
            loops_before: self.loops.len(),
            drift_mm,
        });
        Ok(format_pos(&corrected.trans))
    }

    /// This tip's aim loop: the last loop, if it came after the axis loops and the
    /// previous tip, in this tip's orientation.
    fn aim_loop(&self, raw: &Pose) -> Option<&LoopRec> {
        let after = self.tips.last().map_or(AXIS_LOOPS, |t| t.loops_before);
        if self.loops.len() <= after {
            return None;
        }
        self.loops
            .last()
            .filter(|l| crate::geometry::angle_between_deg(&l.fix.rot, &raw.rot) <= AIM_ROT_TOL_DEG)
    }

    fn solve(&self, config: &ProcedureConfig) -> Result<Outcome, ErrorReply> {
        let Some(axis) = self.axis else {
            return Err(not_enough("the axis loops are not done"));
        };
        if self.tips.len() < MIN_TIPS {
            return Err(not_enough(format!(
                "{} tips, at least {MIN_TIPS} needed",
                self.tips.len()
            )));
        }
        let poses: Vec<Pose> = self.tips.iter().map(|t| t.corrected).collect();
        let cfg = FourPointConfig {
            sigma_position_mm: config.robot_sigma_mm.max(1e-6),
            ..FourPointConfig::default()
        };
        let fp = fourpoint::solve(&poses, &cfg).map_err(refused)?;
        let rot = rot_with_z_along(&axis.in_e).map_err(refused)?;
        let sigma_deg =
            (config.robot_sigma_mm * std::f64::consts::SQRT_2 / axis.lift_mm).to_degrees();
        let mut literals = BTreeMap::new();
        literals.insert("tframe_trans".into(), format_pos(&fp.tcp));
        literals.insert("tframe_rot".into(), format_orient(&rot));
        literals.insert("crossing".into(), format_pos(&fp.fixed_point));
        literals.insert("axis_rot".into(), format_orient(&rot));
        if let Some(r) = self.radius_mm {
            literals.insert("radius".into(), figure(r));
        }
        Ok(Outcome {
            literals,
            quality: Quality {
                mean_error_mm: fp.mean_error_mm,
                max_error_mm: fp.max_error_mm,
                sigma_mm: fp.tcp_sigma_mm.iter().copied().fold(0.0, f64::max),
                sigma_deg: Some(sigma_deg),
                ok: true,
                reasons: vec![],
            },
            diagnostics: json!({
                "fourpoint": {
                    "method": fp.method.name(),
                    "per_pose_error_mm": fp.per_pose_error_mm,
                    "observability": fp.observability,
                    "outlier": fp.outlier,
                },
                "axis_e": jv(&axis.in_e),
                "beam_plane_up_b": jv(&axis.plane_up_b),
                "residual_delay": self.delay.json(),
            }),
        })
    }
}

impl Procedure for UshapeToolRun {
    fn step_name(&self) -> &'static str {
        match self.phase {
            Phase::Loop => "LOOP",
            Phase::Tip => "TIP",
            Phase::Between if self.radius_mm.is_none() => "SETUP",
            Phase::Between if self.loops.len() < AXIS_LOOPS => "LOOP",
            Phase::Between if self.tips.len() >= MIN_TIPS => "READY",
            Phase::Between => "TIP",
        }
    }

    fn nom(&mut self, nominal: &Nominal) -> Result<(), ErrorReply> {
        match nominal {
            Nominal::Radius(r) if self.loops.is_empty() => {
                if r.is_nan() || *r <= 0.0 {
                    return Err(ErrorReply::new(405, "radius must be positive"));
                }
                self.radius_mm = Some(*r);
                Ok(())
            }
            Nominal::Radius(_) => Err(out_of_order("NOM RADIUS only before loop 1")),
            _ => Err(out_of_order("ushape-tool takes NOM RADIUS only")),
        }
    }

    fn begin(&mut self, step: Step, n: Option<u32>) -> Result<(), ErrorReply> {
        if self.phase != Phase::Between {
            return Err(out_of_order(format!(
                "BEGIN {} inside an open step",
                step.name()
            )));
        }
        if self.radius_mm.is_none() {
            return Err(out_of_order("NOM RADIUS first"));
        }
        match step {
            Step::Loop => {
                let next = self.loops.len() as u32 + 1;
                if n.is_some_and(|k| k != next) {
                    return Err(out_of_order(format!("loop {next} is next")));
                }
                self.phase = Phase::Loop;
                Ok(())
            }
            Step::Tip if self.axis.is_some() => {
                let next = self.tips.len() as u32 + 1;
                if n.is_some_and(|k| k != next) {
                    return Err(out_of_order(format!("tip {next} is next")));
                }
                self.phase = Phase::Tip;
                Ok(())
            }
            Step::Tip => Err(out_of_order("TIP before loops 1-3")),
            other => Err(out_of_order(format!(
                "ushape-tool has no {} step",
                other.name()
            ))),
        }
    }

    fn end(&mut self, step: Step, ctx: &Ctx) -> Result<String, ErrorReply> {
        let name = self.step_name();
        let r = match end_in_phase(step, self.phase, name)? {
            Phase::Loop => self.end_loop(ctx),
            _ => self.end_tip(ctx),
        };
        self.phase = Phase::Between;
        r
    }

    fn get(&self, key: &str, _index: Option<u32>) -> Option<Result<String, ErrorReply>> {
        match key {
            "axis_rot" => Some(match self.axis {
                Some(a) => rot_with_z_along(&a.in_e)
                    .map(|r| format_orient(&r))
                    .map_err(refused),
                None => Err(out_of_order("axis_rot after loop 3")),
            }),
            _ => None,
        }
    }

    fn finish(&mut self, config: &ProcedureConfig) -> Result<Outcome, ErrorReply> {
        if self.phase != Phase::Between {
            return Err(out_of_order("FINISH inside a step"));
        }
        self.solve(config)
    }

    fn diagnostics(&self) -> Value {
        json!({
            "radius_mm": self.radius_mm,
            "residual_delay": self.delay.json(),
            "loops": self.loops.iter().map(|l| json!({
                "crossing_flange": jv(&l.fix.crossing()),
                "skew_mm": l.fix.result.offset_mm,
                "beam_angle_deg": l.fix.result.beam_angle_deg,
                "chords_mm": l.fix.result.chords_mm,
                "mids": l.fix.mids.iter().map(|(b, m)| json!({"beam": b, "mid": jv(m)})).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
            "tips": self.tips.iter().map(|t| json!({
                "raw": jv(&t.raw.trans),
                "corrected": jv(&t.corrected.trans),
                "tilt_deg": t.tilt_deg,
                "recovery_mm": t.recovery_mm,
                "aimed": t.aimed,
                "drift_mm": t.drift_mm,
            })).collect::<Vec<_>>(),
        })
    }
}
