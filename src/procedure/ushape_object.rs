//! `ushape-object` (4.4.2): the tip and axis of a coaxial object of unknown radius (a
//! drill bit) with the calibrated U-tool.
//!
//! `NOM MOUNT flange` (default): the object is on the flange, the U-tool stands in the
//! cell with its beam crossing `X` (B) from the stored `ushape-tool` record.
//! - Loops 1 and 2, one flange orientation `R`, the second lifted (toward the tip): each
//!   gives the flange position `cₖ` with the axis through `X`; `X = cₖ + R pₖ` for axis
//!   points `pₖ` (E), so the axis in E is `Rᵀ (c₁ − c₂)/|c₁ − c₂|` (toward the tip).
//! - `GET axis_rot`: the orientation nearest `R` that puts that axis along the beams'
//!   plane normal, tip down (opposite the lift).
//! - Loop 3 in that orientation puts the axis through `X`; the `TIP` step moves along the
//!   axis until both beams clear. With the axis perpendicular to the beams no recovery is
//!   needed: the flat end is at `X` (less half the hysteresis along the motion), and the
//!   tip in E is equation 13, `p_T = R_Eᵀ (X − p_E)` ([`ushape::tip_eq13`]).
//!
//! `NOM MOUNT fixed` (the mirror case): the U-tool is on the flange with its crossing `X_E`
//! (E, the record's `tframe_trans`), the object stands in the cell. The same steps give
//! the axis in B (`c₂ − c₁`, toward the tip), an orientation that puts the beams' plane
//! normal along it, and the tip in B as the crossing at the moment both beams clear.
//!
//! The clear point is the crossing on the flat end, wherever the end face met it; its
//! foot on the axis line (through loop 3's axis point) is the tip centre, so a tip
//! motion slightly off the axis does not move the result (more than
//! [`MAX_TIP_LATERAL_MM`] off is refused). The residual is loop 3's axis point against
//! the axis line of loops 1 and 2 (three axis points, one line).
//!
//! Checks: the lift must be ≥ 5 mm, loop 3 must be in `axis_rot`, the tip motion along
//! the lift direction.
//!
//! Pure state machine: the data arrive in each call's [`Ctx`]; no I/O, no clock.

use super::common::{
    end_in_phase, fit_delay, jv, last_clear_delayed, not_enough, orientation_putting, out_of_order,
    record_loop, refused, Ctx, LoopFix, LoopRecord, Outcome, PairDelay, Phase, Procedure,
};
use super::config::ProcedureConfig;
use crate::geometry::{angle_between_deg, rot_with_z_along, Pose, Rot, Vec3};
use crate::protocol::reply::ErrorReply;
use crate::protocol::request::{Mount, Nominal, Step};
use crate::rapid::literal::{format_orient, format_pos};
use crate::record::Quality;
use crate::solve::ushape;
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// Loops of the method (two heights, then the perpendicular one).
pub const LOOPS: usize = 3;
/// Smallest lift between loops 1 and 2, mm (the sequence lifts 20).
pub const MIN_LIFT_MM: f64 = 5.0;
/// Loops 1 and 2 must share their orientation within this, degrees.
pub const SAME_ORIENTATION_DEG: f64 = 0.05;
/// The tip motion must be within this of the lift direction, degrees.
pub const MAX_TIP_MOTION_DEG: f64 = 25.0;
/// The clear point may be this far from the axis line, mm.
pub const MAX_TIP_LATERAL_MM: f64 = 1.0;

/// The axis from loops 1 and 2.
#[derive(Debug, Clone, Copy)]
struct Axis {
    /// Toward the tip: in E (mount flange) or in B (mount fixed).
    dir: Vec3,
    /// The lift direction in B (the flange moved from loop 1 to loop 2).
    lift_dir_b: Vec3,
    lift_mm: f64,
    /// The orientation that puts the axis perpendicular to the beams.
    rot: Rot,
    /// An axis point from loop 1 (E for flange, B for fixed).
    point: Vec3,
}

#[derive(Debug, Clone, Copy)]
struct Tip {
    raw: Pose,
    corrected: Vec3,
    /// The tip (E for flange, B for fixed).
    tip: Vec3,
    /// The clear point's distance from the axis line, mm.
    lateral_mm: f64,
    motion_angle_deg: f64,
}

/// The ushape-object state machine.
#[derive(Debug, Clone)]
pub struct UshapeObjectRun {
    mount: Mount,
    crossing_b: (Vec3, f64),
    crossing_e: (Vec3, f64),
    phase: Phase,
    loops: Vec<LoopFix>,
    /// The loops' edges, for solving them again under the residual delay.
    records: Vec<LoopRecord>,
    /// The residual delay of the edge stamps, from loop 3 run opposite to loops 1 and 2.
    delay: Option<PairDelay>,
    /// Loop 3's axis residual before the delay was removed, mm.
    residual_before_mm: Option<f64>,
    axis: Option<Axis>,
    /// Loop 3's axis point against the axis of loops 1 and 2, mm.
    axis_residual_mm: Option<f64>,
    tip: Option<Tip>,
}

impl UshapeObjectRun {
    /// A run with the U-tool record's crossing in B (`crossing`, for mount flange) and in
    /// E (`tframe_trans`, for mount fixed), each with its record's 1σ.
    pub fn new(crossing_b: (Vec3, f64), crossing_e: (Vec3, f64)) -> Self {
        Self {
            mount: Mount::Flange,
            crossing_b,
            crossing_e,
            phase: Phase::Between,
            loops: Vec::new(),
            records: Vec::new(),
            delay: None,
            residual_before_mm: None,
            axis: None,
            axis_residual_mm: None,
            tip: None,
        }
    }

    fn end_loop(&mut self, ctx: &Ctx) -> Result<String, ErrorReply> {
        let record = record_loop(ctx)?;
        let fix = record.solve(0)?;
        let n = self.loops.len() + 1;
        tracing::info!(
            step = "loop",
            n,
            crossing = ?fix.crossing(),
            beam_angle_deg = fix.result.beam_angle_deg,
            chords_mm = ?fix.result.chords_mm,
            "loop solved"
        );
        let fix = match n {
            2 => {
                let Some(first) = self.loops.first() else {
                    return Err(not_enough("loop 1 first"));
                };
                self.axis = Some(self.axis_from(first, &fix)?);
                fix
            }
            3 => {
                // Loops 1 and 2 under the clock mapping of now, as loop 3 is.
                for r in &mut self.records {
                    *r = r.replaced(ctx.track);
                }
                self.end_axis_loop(record.clone(), fix)?
            }
            _ => fix,
        };
        let at = fix.crossing();
        self.loops.push(fix);
        self.records.push(record);
        Ok(format_pos(&at))
    }

    /// Loop 3 runs opposite to loops 1 and 2 with the axis point of loop 1 at the
    /// crossing: a residual delay of the edge stamps moves its axis point off their axis
    /// one way and theirs the other, so the delay is where it meets their axis. All three
    /// are solved again under it; what is left is the axis residual.
    fn end_axis_loop(&mut self, record: LoopRecord, fix: LoopFix) -> Result<LoopFix, ErrorReply> {
        self.check_axis_orientation(&fix)?;
        let [r1, r2] = self.records.as_slice() else {
            return Err(not_enough("loops 1 and 2 first"));
        };
        let before = self.axis_residual(&fix)?;
        let offset = |d| -> Result<Vec3, ErrorReply> {
            let (f1, f2, f3) = (r1.solve(d)?, r2.solve(d)?, record.solve(d)?);
            let axis = self.axis_from(&f1, &f2)?;
            let p = self.axis_point(&f3) - axis.point;
            Ok(p - axis.dir * p.dot(&axis.dir))
        };
        let delay = fit_delay(offset)?;
        if !delay.usable() {
            tracing::info!(
                delay_ms = crate::time::to_ms(delay.delay_ns),
                sigma_ms = delay.sigma_ns / 1e6,
                axis_residual_mm = before,
                "loop 3 on the axis; the residual delay is too uncertain to apply"
            );
            self.residual_before_mm = Some(before);
            self.axis_residual_mm = Some(before);
            return Ok(fix);
        }
        let (f1, f2, f3) = (
            r1.solve(delay.delay_ns)?,
            r2.solve(delay.delay_ns)?,
            record.solve(delay.delay_ns)?,
        );
        self.axis = Some(self.axis_from(&f1, &f2)?);
        self.loops = vec![f1, f2];
        let residual = self.axis_residual(&f3)?;
        tracing::info!(
            step = "loop",
            n = 3,
            delay_ms = crate::time::to_ms(delay.delay_ns),
            sigma_ms = delay.sigma_ns / 1e6,
            axis_residual_before_mm = before,
            axis_residual_mm = residual,
            "loop 3 on the axis; residual delay from the opposite loops (applied)"
        );
        self.delay = Some(delay);
        self.residual_before_mm = Some(before);
        self.axis_residual_mm = Some(residual);
        Ok(f3)
    }

    fn axis_from(&self, first: &LoopFix, second: &LoopFix) -> Result<Axis, ErrorReply> {
        let tilt = angle_between_deg(&first.rot, &second.rot);
        if tilt > SAME_ORIENTATION_DEG {
            return Err(refused(format!(
                "loops 1 and 2 differ in orientation by {tilt:.3} deg: keep it for both"
            )));
        }
        let lift = second.crossing() - first.crossing();
        let lift_mm = lift.norm();
        if lift_mm.is_nan() || lift_mm < MIN_LIFT_MM {
            return Err(refused(format!(
                "loop 2 is only {lift_mm:.2} mm from loop 1: the axis is unobservable; lift 20 mm"
            )));
        }
        let lift_dir_b = lift / lift_mm;
        let mut up = first.plane_normal;
        if up.dot(&lift_dir_b) < 0.0 {
            up = -up;
        }
        let (dir, rot) = match self.mount {
            Mount::Flange => {
                // The object point at the crossing moves toward the tip as the flange
                // rises: the axis toward the tip is opposite the lift.
                let dir_e = first.rot.inverse() * -lift_dir_b;
                (dir_e, orientation_putting(&first.rot, &dir_e, &-up)?)
            }
            Mount::Fixed => {
                let normal_e = first.rot.inverse() * up;
                (
                    lift_dir_b,
                    orientation_putting(&first.rot, &normal_e, &lift_dir_b)?,
                )
            }
        };
        tracing::debug!(
            step = "axis",
            lift_mm,
            axis = ?dir,
            tilt_from_normal_deg = lift_dir_b.angle(&up).to_degrees(),
            "object axis"
        );
        Ok(Axis {
            dir,
            lift_dir_b,
            lift_mm,
            rot,
            point: self.axis_point(first),
        })
    }

    /// The point of the object's axis that a loop put through the crossing: in E for
    /// mount flange (`Rᵀ (X − c)`), in B for mount fixed (`c + R X_E`).
    fn axis_point(&self, fix: &LoopFix) -> Vec3 {
        match self.mount {
            Mount::Flange => fix.rot.inverse() * (self.crossing_b.0 - fix.crossing()),
            Mount::Fixed => fix.crossing() + fix.rot * self.crossing_e.0,
        }
    }

    fn axis_residual(&self, third: &LoopFix) -> Result<f64, ErrorReply> {
        let Some(axis) = self.axis else {
            return Err(not_enough("the axis (loops 1 and 2) first"));
        };
        Ok(distance_to_line(
            &self.axis_point(third),
            &axis.point,
            &axis.dir,
        ))
    }

    fn check_axis_orientation(&self, third: &LoopFix) -> Result<(), ErrorReply> {
        let Some(axis) = self.axis else {
            return Err(not_enough("the axis (loops 1 and 2) first"));
        };
        let off = angle_between_deg(&axis.rot, &third.rot);
        if off > SAME_ORIENTATION_DEG {
            return Err(refused(format!(
                "loop 3 is {off:.3} deg from axis_rot: run it in that orientation"
            )));
        }
        Ok(())
    }

    fn end_tip(&mut self, ctx: &Ctx) -> Result<String, ErrorReply> {
        let (Some(axis), Some(third)) = (self.axis, self.loops.get(2)) else {
            return Err(out_of_order("TIP after loop 3"));
        };
        let delay = self.delay.map_or(0, |d| d.delay_ns);
        let (raw, stamp) = last_clear_delayed(ctx, &[1, 2], delay)?;
        let motion = ctx
            .track
            .velocity_at(stamp)
            .map_err(|e| super::common::sensor(format!("tip: {e}")))?;
        let Some(motion_dir) = motion.try_normalize(1e-9) else {
            return Err(not_enough(
                "tip: the flange stood still when the beams cleared",
            ));
        };
        let motion_angle_deg = motion_dir.angle(&axis.lift_dir_b).to_degrees();
        if motion_angle_deg > MAX_TIP_MOTION_DEG {
            return Err(refused(format!(
                "tip: the motion is {motion_angle_deg:.1} deg from the axis; move along it"
            )));
        }
        // A beam clears half the hysteresis past the flat end.
        let corrected = raw.trans - motion_dir * (ctx.config.hysteresis_mm / 2.0);
        let at = Pose::new(corrected, raw.rot);
        let clear_point = match self.mount {
            Mount::Flange => ushape::tip_eq13(&at, &self.crossing_b.0),
            Mount::Fixed => at.transform_point(&self.crossing_e.0),
        };
        let on_axis = self.axis_point(third);
        let along = (clear_point - on_axis).dot(&axis.dir);
        let tip = on_axis + axis.dir * along;
        let lateral_mm = (clear_point - tip).norm();
        if lateral_mm.is_nan() || lateral_mm > MAX_TIP_LATERAL_MM {
            return Err(refused(format!(
                "tip: the beams cleared {lateral_mm:.2} mm off the axis; move along axis_rot's axis"
            )));
        }
        tracing::info!(step = "tip", tip = ?tip, lateral_mm, motion_angle_deg, "tip found");
        self.tip = Some(Tip {
            raw,
            corrected,
            tip,
            lateral_mm,
            motion_angle_deg,
        });
        Ok(format_pos(&corrected))
    }

    fn solve(&self, config: &ProcedureConfig) -> Result<Outcome, ErrorReply> {
        let (Some(axis), Some(tip), Some(residual)) = (self.axis, self.tip, self.axis_residual_mm)
        else {
            return Err(not_enough("loops 1-3 and the tip are needed"));
        };
        let rot = rot_with_z_along(&axis.dir).map_err(refused)?;
        let record_sigma = match self.mount {
            Mount::Flange => self.crossing_b.1,
            Mount::Fixed => self.crossing_e.1,
        };
        let sigma_mm = record_sigma.hypot(config.robot_sigma_mm);
        let sigma_deg = (config.robot_sigma_mm * std::f64::consts::SQRT_2 / axis.lift_mm)
            .atan()
            .to_degrees();
        let (trans_key, rot_key) = match self.mount {
            Mount::Flange => ("tframe_trans", "tframe_rot"),
            Mount::Fixed => ("uframe_trans", "uframe_rot"),
        };
        let mut literals = BTreeMap::new();
        literals.insert(trans_key.to_string(), format_pos(&tip.tip));
        literals.insert(rot_key.to_string(), format_orient(&rot));
        literals.insert("axis_rot".to_string(), format_orient(&axis.rot));
        Ok(Outcome {
            literals,
            quality: Quality {
                mean_error_mm: residual,
                max_error_mm: residual,
                sigma_mm,
                sigma_deg: Some(sigma_deg),
                ok: true,
                reasons: vec![],
            },
            diagnostics: json!({
                "mount": mount_word(self.mount),
                "axis": jv(&axis.dir),
                "lift_mm": axis.lift_mm,
                "tip": jv(&tip.tip),
                "axis_residual_mm": residual,
                "axis_residual_before_delay_mm": self.residual_before_mm,
                "residual_delay": self.delay_json(),
                "tip_lateral_mm": tip.lateral_mm,
            }),
        })
    }
}

fn mount_word(m: Mount) -> &'static str {
    match m {
        Mount::Flange => "flange",
        Mount::Fixed => "fixed",
    }
}

/// Distance of `p` from the line through `a` along the unit `dir`.
impl UshapeObjectRun {
    fn delay_json(&self) -> Value {
        match &self.delay {
            Some(d) => json!({
                "delay_ms": crate::time::to_ms(d.delay_ns),
                "sigma_ms": d.sigma_ns / 1e6,
                "disagreement_before_mm": d.disagreement_before_mm,
                "disagreement_mm": d.disagreement_mm,
                "sensitivity_mm_per_ms": d.sensitivity_mm_per_ms,
            }),
            None => json!(null),
        }
    }
}

fn distance_to_line(p: &Vec3, a: &Vec3, dir: &Vec3) -> f64 {
    let d = p - a;
    (d - dir * d.dot(dir)).norm()
}

impl Procedure for UshapeObjectRun {
    fn step_name(&self) -> &'static str {
        match self.phase {
            Phase::Loop => "LOOP",
            Phase::Tip => "TIP",
            Phase::Between if self.loops.is_empty() => "SETUP",
            Phase::Between if self.loops.len() < LOOPS => "LOOP",
            Phase::Between if self.tip.is_some() => "READY",
            Phase::Between => "TIP",
        }
    }

    fn nom(&mut self, nominal: &Nominal) -> Result<(), ErrorReply> {
        match nominal {
            Nominal::Mount(m) if self.loops.is_empty() && self.phase == Phase::Between => {
                self.mount = *m;
                Ok(())
            }
            Nominal::Mount(_) => Err(out_of_order("NOM MOUNT only before loop 1")),
            _ => Err(out_of_order("ushape-object takes NOM MOUNT only")),
        }
    }

    fn begin(&mut self, step: Step, n: Option<u32>) -> Result<(), ErrorReply> {
        if self.phase != Phase::Between {
            return Err(out_of_order(format!(
                "BEGIN {} inside an open step",
                step.name()
            )));
        }
        match step {
            Step::Loop if self.loops.len() < LOOPS => {
                let next = self.loops.len() as u32 + 1;
                if n.is_some_and(|k| k != next) {
                    return Err(out_of_order(format!("loop {next} is next")));
                }
                self.phase = Phase::Loop;
                Ok(())
            }
            Step::Loop => Err(out_of_order("three loops done: TIP")),
            Step::Tip if self.loops.len() == LOOPS && self.tip.is_none() => {
                if n.is_some_and(|k| k != 1) {
                    return Err(out_of_order("ushape-object has one tip: TIP 1"));
                }
                self.phase = Phase::Tip;
                Ok(())
            }
            Step::Tip if self.tip.is_some() => Err(out_of_order("the tip is done: FINISH")),
            Step::Tip => Err(out_of_order("TIP after loops 1-3")),
            other => Err(out_of_order(format!(
                "ushape-object has no {} step",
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
                Some(a) => Ok(format_orient(&a.rot)),
                None => Err(out_of_order("axis_rot after loop 2")),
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
            "mount": mount_word(self.mount),
            "residual_delay": self.delay_json(),
            "crossing_b": jv(&self.crossing_b.0),
            "crossing_e": jv(&self.crossing_e.0),
            "loops": self.loops.iter().map(|l| json!({
                "crossing_flange": jv(&l.crossing()),
                "beam_angle_deg": l.result.beam_angle_deg,
                "chords_mm": l.result.chords_mm,
            })).collect::<Vec<_>>(),
            "tip": self.tip.map(|t| json!({
                "raw": jv(&t.raw.trans),
                "corrected": jv(&t.corrected),
                "lateral_mm": t.lateral_mm,
                "motion_angle_deg": t.motion_angle_deg,
            })),
        })
    }
}
