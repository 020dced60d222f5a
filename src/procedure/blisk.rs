//! `blisk` (4.3.3): a work object from the blisk's inner circular edge, measured with the
//! calibrated laser tool.
//!
//! Each `END SCAN` takes a straight scan from inside the hole outward across the inner
//! edge, drops the readings above `procedures.blisk_threshold_mm` (the table seen through
//! the hole), finds the edge by the two-line least squares of 4.3.3.3
//! ([`crate::solve::edge`]) and answers the edge point in B through the stored laser tool
//! (`p_B = p_E + R (o + L d)`). `FINISH` fits the circle through the points and builds the
//! frame with [`crate::solve::blisk::solve`]: origin at the centre, z along the circle's
//! normal (signed like the nominal z), x from the nominal frame.
//!
//! On the vertical wall of the hole the two-line crossing lands about half a laser spot
//! beyond the wall, the same for every point: it biases the fitted radius, not the centre.
//! A nominal radius (`NOM RADIUS`) is therefore checked with the solver's 1 mm tolerance.
//!
//! Pure state machine: the data arrive in each call's [`Ctx`]; no I/O, no clock.

use super::common::{jv, not_enough, out_of_order, refused, scan_edge, Ctx, Outcome, Procedure};
use super::config::ProcedureConfig;
use crate::geometry::{Pose, Vec3};
use crate::protocol::reply::{figure, ErrorReply};
use crate::protocol::request::{Nominal, Step};
use crate::rapid::literal::{format_orient, format_pos};
use crate::record::Quality;
use crate::solve::blisk::{self, BliskConfig};
use crate::solve::laser_beam::LaserTool;
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// Fewest edge points for `FINISH` (three fix a circle).
pub const MIN_SCANS: usize = 3;
/// Most scans a run takes.
pub const MAX_SCANS: usize = 64;

#[derive(Debug, Clone)]
struct EdgePoint {
    point_b: Vec3,
    flange: Pose,
    reading_mm: f64,
    sigma_s_mm: f64,
    rms_mm: [f64; 2],
    invalid: usize,
}

/// The blisk state machine.
#[derive(Debug, Clone)]
pub struct BliskRun {
    tool: LaserTool,
    frame: Option<Pose>,
    radius_mm: Option<f64>,
    scanning: bool,
    points: Vec<EdgePoint>,
}

impl BliskRun {
    /// A run measuring with this laser tool.
    pub fn new(tool: LaserTool) -> Self {
        Self {
            tool,
            frame: None,
            radius_mm: None,
            scanning: false,
            points: Vec::new(),
        }
    }

    fn end_scan(&mut self, ctx: &Ctx) -> Result<String, ErrorReply> {
        let found = scan_edge(ctx, Some(ctx.config.blisk_threshold_mm))?;
        let reading_mm = found.edge.edge_reading;
        let point_b = self.tool.point_in_base(&found.flange, reading_mm);
        if !point_b.iter().all(|v| v.is_finite()) {
            return Err(refused("blisk scan: the edge point is not finite"));
        }
        tracing::info!(
            step = "scan",
            n = self.points.len() + 1,
            point = ?point_b,
            reading_mm,
            sigma_s_mm = found.edge.sigma_s,
            rms_mm = ?found.edge.rms_mm,
            valid = found.edge.n_valid,
            "blisk edge point"
        );
        self.points.push(EdgePoint {
            point_b,
            flange: found.flange,
            reading_mm,
            sigma_s_mm: found.edge.sigma_s,
            rms_mm: found.edge.rms_mm,
            invalid: found.invalid,
        });
        Ok(format_pos(&point_b))
    }

    fn solve(&self, config: &ProcedureConfig) -> Result<Outcome, ErrorReply> {
        let Some(frame) = self.frame else {
            return Err(not_enough("NOM FRAME missing"));
        };
        if self.points.len() < MIN_SCANS {
            return Err(not_enough(format!(
                "{} edge points, at least {MIN_SCANS} needed",
                self.points.len()
            )));
        }
        let point_sigma = config.laser_sigma_mm.hypot(config.robot_sigma_mm);
        let cfg = BliskConfig {
            nominal_radius_mm: self.radius_mm,
            point_sigma_mm: point_sigma.max(BliskConfig::default().point_sigma_mm),
            ..BliskConfig::default()
        };
        let pts: Vec<Vec3> = self.points.iter().map(|p| p.point_b).collect();
        let r = blisk::solve(&pts, &frame, &cfg).map_err(|e| refused(format!("blisk: {e}")))?;
        let c = &r.circle;
        // With three points the normal has no redundancy: its 1σ from the a-priori point
        // noise over the circle's size.
        let sigma_deg = c.normal_sigma_deg.unwrap_or_else(|| {
            (cfg.point_sigma_mm / (c.radius.max(1e-9) * (c.n_points as f64 / 2.0).sqrt()))
                .atan()
                .to_degrees()
        });
        let mut literals = BTreeMap::new();
        literals.insert("uframe_trans".to_string(), format_pos(&r.frame.trans));
        literals.insert("uframe_rot".to_string(), format_orient(&r.frame.rot));
        literals.insert("radius".to_string(), figure(c.radius));
        tracing::info!(
            step = "finish",
            centre = ?c.center,
            radius_mm = c.radius,
            tilt_deg = r.tilt_deg,
            offset_mm = r.offset_mm,
            "blisk frame solved"
        );
        Ok(Outcome {
            literals,
            quality: Quality {
                mean_error_mm: c.rms_mm,
                max_error_mm: c.max_residual_mm,
                sigma_mm: r.center_sigma_mm,
                sigma_deg: Some(sigma_deg),
                ok: true,
                reasons: vec![],
            },
            diagnostics: json!({
                "centre_b": jv(&c.center),
                "normal_b": jv(&c.normal),
                "radius_mm": c.radius,
                "tilt_from_nominal_deg": r.tilt_deg,
                "offset_from_nominal_mm": r.offset_mm,
                "radius_note": "the wall's edge lands ~half a spot beyond the wall: radius biased, centre not",
            }),
        })
    }
}

impl Procedure for BliskRun {
    fn step_name(&self) -> &'static str {
        if self.scanning {
            "SCAN"
        } else if self.frame.is_none() {
            "SETUP"
        } else if self.points.len() >= MIN_SCANS {
            "READY"
        } else {
            "SCAN"
        }
    }

    fn nom(&mut self, nominal: &Nominal) -> Result<(), ErrorReply> {
        if !self.points.is_empty() || self.scanning {
            return Err(out_of_order("NOM only before the first scan"));
        }
        match nominal {
            Nominal::Frame { pos, quat } => {
                let f = Pose::from_abb(*pos, *quat)
                    .map_err(|e| ErrorReply::new(406, format!("NOM FRAME: {e}")))?;
                self.frame = Some(f);
                Ok(())
            }
            Nominal::Radius(r) => {
                if r.is_nan() || *r <= 0.0 {
                    return Err(ErrorReply::new(405, "radius must be positive"));
                }
                self.radius_mm = Some(*r);
                Ok(())
            }
            _ => Err(out_of_order("blisk takes NOM FRAME and NOM RADIUS")),
        }
    }

    fn begin(&mut self, step: Step, n: Option<u32>) -> Result<(), ErrorReply> {
        if step != Step::Scan {
            return Err(out_of_order(format!(
                "blisk has no {} step: SCAN",
                step.name()
            )));
        }
        if self.scanning {
            return Err(out_of_order("BEGIN SCAN inside an open scan"));
        }
        if self.frame.is_none() {
            return Err(out_of_order("NOM FRAME first"));
        }
        if self.points.len() >= MAX_SCANS {
            return Err(out_of_order(format!("at most {MAX_SCANS} scans: FINISH")));
        }
        let next = self.points.len() as u32 + 1;
        if n.is_some_and(|k| k != next) {
            return Err(out_of_order(format!("scan {next} is next")));
        }
        self.scanning = true;
        Ok(())
    }

    fn end(&mut self, step: Step, ctx: &Ctx) -> Result<String, ErrorReply> {
        if step != Step::Scan || !self.scanning {
            return Err(out_of_order(format!(
                "END {} does not fit {}",
                step.name(),
                self.step_name()
            )));
        }
        self.scanning = false;
        self.end_scan(ctx)
    }

    fn finish(&mut self, config: &ProcedureConfig) -> Result<Outcome, ErrorReply> {
        if self.scanning {
            return Err(out_of_order("FINISH inside a scan"));
        }
        self.solve(config)
    }

    fn diagnostics(&self) -> Value {
        json!({
            "nominal_radius_mm": self.radius_mm,
            "points": self.points.iter().map(|p| json!({
                "point_b": jv(&p.point_b),
                "flange": jv(&p.flange.trans),
                "reading_mm": p.reading_mm,
                "sigma_s_mm": p.sigma_s_mm,
                "edge_rms_mm": p.rms_mm,
                "invalid_readings": p.invalid,
            })).collect::<Vec<_>>(),
        })
    }
}
