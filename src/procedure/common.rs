//! What every procedure state machine shares: the [`Procedure`] trait the engine drives,
//! the [`Ctx`] of one step (the time, the pose track, the sensor events inside the step),
//! and the sensor-to-geometry helpers (a laser scan's profile, a loop's beam crossings,
//! the laser point in B).
//!
//! Pure: everything arrives in the [`Ctx`]; nothing here reads a clock or does I/O.

use super::config::ProcedureConfig;
use super::fit::{closest, Closest, Line};
use super::track::PoseTrack;
use crate::geometry::{Pose, Vec3};
use crate::protocol::reply::ErrorReply;
use crate::protocol::request::{Nominal, Step};
use crate::record::Quality;
use crate::sensor::{BeamState, EdgeEvent, LaserReading};
use crate::time::{from_ms, Nanos};
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// The time and data one request of a running procedure sees.
#[derive(Debug, Clone, Copy)]
pub struct Ctx<'a> {
    /// Now, daemon ns.
    pub now: Nanos,
    /// When the step being ended began (for `END`), or the start of the settle window
    /// (for `MEASURE`).
    pub since: Nanos,
    /// The session's pose stream.
    pub track: &'a PoseTrack,
    /// Laser readings stamped inside the window, in order.
    pub laser: &'a [LaserReading],
    /// Beam edges stamped inside the window, in order.
    pub edges: &'a [EdgeEvent],
    /// Whether edge events were lost inside the window (a gap in `seq`).
    pub edges_lost: bool,
    /// The configuration.
    pub config: &'a ProcedureConfig,
}

/// A finished procedure's result, before the quality limits are applied.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// RAPID literals by key.
    pub literals: BTreeMap<String, String>,
    /// The figures (`ok` and `reasons` are filled in by the engine's limits check).
    pub quality: Quality,
    /// Solver figures per step.
    pub diagnostics: Value,
}

/// A procedure's state machine. Each method answers one request; `Err` leaves the state
/// as it was unless the error says the run is over.
pub trait Procedure: std::fmt::Debug + Send {
    /// The step the run waits in (for `STATUS`).
    fn step_name(&self) -> &'static str;

    /// `NOM …`.
    fn nom(&mut self, nominal: &Nominal) -> Result<(), ErrorReply> {
        let _ = nominal;
        Err(out_of_order("NOM is not taken by this procedure"))
    }

    /// `BEGIN step [n]`.
    fn begin(&mut self, step: Step, n: Option<u32>) -> Result<(), ErrorReply>;

    /// `END step`, with the step's window in `ctx`; returns the reply body.
    fn end(&mut self, step: Step, ctx: &Ctx) -> Result<String, ErrorReply>;

    /// `MEASURE face i`, with the settle window in `ctx`; returns the reply body.
    fn measure(&mut self, face: u32, index: u32, ctx: &Ctx) -> Result<String, ErrorReply> {
        let _ = (face, index, ctx);
        Err(out_of_order("MEASURE is not a step of this procedure"))
    }

    /// `GET key [i]` while the run is going (intermediate results); `None` if unknown.
    fn get(&self, key: &str, index: Option<u32>) -> Option<Result<String, ErrorReply>> {
        let _ = (key, index);
        None
    }

    /// `FINISH`: solve.
    fn finish(&mut self, config: &ProcedureConfig) -> Result<Outcome, ErrorReply>;

    /// Everything the run's steps consumed, for the record.
    fn diagnostics(&self) -> Value;
}

/// `ERR 409`.
pub fn out_of_order(reason: impl Into<String>) -> ErrorReply {
    ErrorReply::new(409, reason)
}

/// `ERR 422`.
pub fn refused(reason: impl std::fmt::Display) -> ErrorReply {
    ErrorReply::new(422, reason.to_string())
}

/// `ERR 431`.
pub fn sensor(reason: impl std::fmt::Display) -> ErrorReply {
    ErrorReply::new(431, reason.to_string())
}

/// `ERR 432`.
pub fn not_enough(reason: impl std::fmt::Display) -> ErrorReply {
    ErrorReply::new(432, reason.to_string())
}

/// A calibrated laser beam in E: its tool point at the standoff reading and its unit
/// direction (increasing reading).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaserTool {
    /// Beam point where the reading equals `standoff_mm`, in E, mm.
    pub point: Vec3,
    /// Unit beam direction in E.
    pub dir: Vec3,
    /// The reading at `point`, mm.
    pub standoff_mm: f64,
}

impl LaserTool {
    /// Where a reading `r` taken at flange pose `flange` hits, in B (equations 10–11).
    pub fn hit(&self, flange: &Pose, r: f64) -> Vec3 {
        flange.transform_point(&(self.point + self.dir * (r - self.standoff_mm)))
    }
}

/// A laser scan as a profile: travel `s` along the scan, reading `r`, flange pose.
#[derive(Debug, Clone)]
pub struct Profile {
    /// Travel from the first reading's flange position along the scan direction, mm.
    pub s: Vec<f64>,
    /// Readings, mm.
    pub r: Vec<f64>,
    /// Flange pose at each reading.
    pub poses: Vec<Pose>,
    /// Readings of the window without a valid distance.
    pub invalid: usize,
}

impl Profile {
    /// The flange pose at travel `s` (interpolated between readings).
    pub fn pose_at_s(&self, s: f64) -> Option<Pose> {
        let i = self.s.partition_point(|v| *v < s);
        let b = self.poses.get(i)?;
        if i == 0 {
            return Some(*b);
        }
        let a = self.poses.get(i - 1)?;
        let (sa, sb) = (*self.s.get(i - 1)?, *self.s.get(i)?);
        let f = if sb > sa { (s - sa) / (sb - sa) } else { 0.0 };
        Some(Pose::new(
            a.trans + (b.trans - a.trans) * f,
            a.rot.slerp(&b.rot, f),
        ))
    }
}

/// The profile of the laser readings in `ctx`'s window. Readings without a distance are
/// counted, not used; a reading the pose stream cannot place is a sensor error.
pub fn scan_profile(ctx: &Ctx) -> Result<Profile, ErrorReply> {
    let latency = from_ms(ctx.config.laser_extra_latency_ms);
    let mut poses = Vec::new();
    let mut r = Vec::new();
    let mut invalid = 0;
    for reading in ctx.laser {
        let Some(d) = reading.value.distance().filter(|d| d.is_finite()) else {
            invalid += 1;
            continue;
        };
        let pose = ctx
            .track
            .pose_at(reading.stamp - latency)
            .map_err(|e| sensor(format!("scan: {e}")))?;
        poses.push(pose);
        r.push(d);
    }
    if r.len() < ctx.config.min_readings {
        return Err(sensor(format!(
            "scan: {} valid laser readings ({} invalid); redo the scan",
            r.len(),
            invalid
        )));
    }
    let (Some(first), Some(last)) = (poses.first(), poses.last()) else {
        return Err(sensor("scan: no readings"));
    };
    let along = last.trans - first.trans;
    if along.norm().is_nan() || along.norm() <= 0.1 {
        return Err(not_enough("scan: the flange did not move"));
    }
    let dir = along.normalize();
    let origin = first.trans;
    let s: Vec<f64> = poses.iter().map(|p| (p.trans - origin).dot(&dir)).collect();
    if s.windows(2).any(|w| w[1] < w[0] - 1e-6) {
        return Err(not_enough("scan: the flange did not move straight"));
    }
    Ok(Profile {
        s,
        r,
        poses,
        invalid,
    })
}

/// One beam crossing of a loop: the flange position when the rod axis crossed the beam.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crossing {
    /// Beam 1 or 2.
    pub beam: u8,
    /// Midpoint of the blocked and clear flange positions, hysteresis-compensated, mm.
    pub mid: Vec3,
    /// Unit motion direction across the beam.
    pub motion: Vec3,
    /// The blocked stamp.
    pub blocked: Nanos,
    /// The clear stamp.
    pub clear: Nanos,
}

/// The flange pose at an edge's stamp less the configured extra latency.
pub fn pose_at_edge(ctx: &Ctx, edge: &EdgeEvent) -> Result<Pose, ErrorReply> {
    ctx.track
        .pose_at(edge.stamp - from_ms(ctx.config.edge_extra_latency_ms))
        .map_err(|e| sensor(format!("edge {}: {e}", edge.seq)))
}

/// The beam crossings of a loop: each beam's edges must alternate blocked, clear.
pub fn crossings(ctx: &Ctx, expected: usize) -> Result<Vec<Crossing>, ErrorReply> {
    if ctx.edges_lost {
        return Err(sensor("lost edge events in the step; redo it"));
    }
    if ctx.edges.len() != 2 * expected {
        return Err(not_enough(format!(
            "{} beam edges in the loop, {} expected; redo it",
            ctx.edges.len(),
            2 * expected
        )));
    }
    let mut open: [Option<&EdgeEvent>; 2] = [None, None];
    let mut out = Vec::new();
    for e in ctx.edges {
        let slot = match e.beam {
            1 => 0,
            2 => 1,
            b => return Err(sensor(format!("edge from unknown beam {b}"))),
        };
        match (e.state, open[slot]) {
            (BeamState::Blocked, None) => open[slot] = Some(e),
            (BeamState::Clear, Some(b)) => {
                let pb = pose_at_edge(ctx, b)?;
                let pc = pose_at_edge(ctx, e)?;
                let delta = pc.trans - pb.trans;
                let motion = if delta.norm() > 1e-9 {
                    delta.normalize()
                } else {
                    Vec3::zeros()
                };
                out.push(Crossing {
                    beam: e.beam,
                    mid: (pb.trans + pc.trans) / 2.0,
                    motion,
                    blocked: b.stamp,
                    clear: e.stamp,
                });
                open[slot] = None;
            }
            _ => {
                return Err(not_enough(format!(
                    "beam {} edges do not alternate blocked/clear; redo the step",
                    e.beam
                )))
            }
        }
    }
    Ok(out)
}

/// A loop's result: the flange position that puts the rod axis through the crossing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopFix {
    /// The four crossings in the order they came.
    pub mids: [Crossing; 4],
    /// Beam lines (in flange-position space) and their closest approach.
    pub closest: Closest,
    /// Beam 1's and beam 2's line.
    pub lines: [Line; 2],
}

/// Solves one loop (4.4.1.2): each beam's two crossing midpoints give its line; the lines'
/// closest approach is the flange position with the axis through the beams' crossing.
/// The hysteresis shifts each midpoint by half its width along the motion across the
/// beam; that shift is removed.
pub fn solve_loop(ctx: &Ctx) -> Result<LoopFix, ErrorReply> {
    let found = crossings(ctx, 4)?;
    let Ok(mut mids) = <[Crossing; 4]>::try_from(found) else {
        return Err(not_enough("a loop needs 4 beam crossings"));
    };
    let lines = beam_lines(&mids)?;
    let half = ctx.config.hysteresis_mm / 2.0;
    for m in mids.iter_mut() {
        let line = if m.beam == 1 { &lines[0] } else { &lines[1] };
        let across = m.motion - line.dir * m.motion.dot(&line.dir);
        if across.norm() > 1e-6 {
            m.mid -= across.normalize() * half;
        }
    }
    let lines = beam_lines(&mids)?;
    let closest = closest(&lines[0], &lines[1]).map_err(|e| refused(format!("loop: {e}")))?;
    Ok(LoopFix {
        mids,
        closest,
        lines,
    })
}

fn beam_lines(mids: &[Crossing; 4]) -> Result<[Line; 2], ErrorReply> {
    let of = |beam: u8| -> Result<Line, ErrorReply> {
        let pts: Vec<&Crossing> = mids.iter().filter(|m| m.beam == beam).collect();
        match pts.as_slice() {
            [a, b] => {
                Line::through(&a.mid, &b.mid).map_err(|e| refused(format!("loop beam {beam}: {e}")))
            }
            _ => Err(not_enough(format!(
                "loop: beam {beam} crossed {} times, 2 expected",
                pts.len()
            ))),
        }
    };
    Ok([of(1)?, of(2)?])
}

/// The flange pose when the last beam cleared in the step (a lift until clear).
pub fn last_clear(ctx: &Ctx, beams: &[u8]) -> Result<(Pose, Nanos), ErrorReply> {
    if ctx.edges_lost {
        return Err(sensor("lost edge events in the step; redo it"));
    }
    let mut last: Option<&EdgeEvent> = None;
    for beam in beams {
        let Some(e) = ctx
            .edges
            .iter()
            .rev()
            .find(|e| e.beam == *beam)
            .filter(|e| e.state == BeamState::Clear)
        else {
            return Err(not_enough(format!(
                "beam {beam} did not end clear in the step; redo it"
            )));
        };
        match last {
            Some(l) if l.stamp >= e.stamp => {}
            _ => last = Some(e),
        }
    }
    let Some(e) = last else {
        return Err(not_enough("no beam named"));
    };
    Ok((pose_at_edge(ctx, e)?, e.stamp))
}

/// JSON of a point.
pub fn jv(p: &Vec3) -> Value {
    json!([p.x, p.y, p.z])
}

/// A checked unit-or-zero: NaN anywhere becomes a refusal.
pub fn finite_or(p: &Vec3, what: &str) -> Result<Vec3, ErrorReply> {
    if p.iter().all(|v| v.is_finite()) {
        Ok(*p)
    } else {
        Err(refused(format!("{what} is not finite")))
    }
}
