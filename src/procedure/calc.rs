//! The calculator: the report's switch cases of 4.4.1.7 on stacks of pushed points and
//! flange poses — circle centre (1), orientation from a vector (2), recovery by
//! equation 12 (3), four-point TCP (4).
//!
//! Pure: the stacks live in the session's engine; no I/O. Bad geometry is refused with
//! the reason, never answered with a number.

use super::common::refused;
use super::config::ProcedureConfig;
use crate::geometry::{rot_with_z_along, Pose, Vec3};
use crate::protocol::reply::{figure, ErrorReply};
use crate::protocol::request::CalcOp;
use crate::rapid::literal::{format_orient, format_pos};
use crate::record::Quality;
use crate::solve::circle::fit_circle;
use crate::solve::fourpoint::{self, FourPointConfig};
use crate::solve::ushape;
use std::collections::BTreeMap;

/// Most points or poses a stack holds.
pub const STACK_MAX: usize = 64;

/// The two stacks.
#[derive(Debug, Default, Clone)]
pub struct Calculator {
    points: Vec<Vec3>,
    poses: Vec<Pose>,
}

/// What `GET` can read after a `CALC`.
#[derive(Debug, Clone, PartialEq)]
pub struct CalcResult {
    /// Literals by key (`centre`, `orient`, `recovery`, `tcp`, `fixed_point`).
    pub literals: BTreeMap<String, String>,
    /// Quality, for the fits that have one.
    pub quality: Option<Quality>,
}

impl Calculator {
    /// `PT`: pushes a point; answers the stack depth.
    pub fn push_point(&mut self, p: [f64; 3]) -> Result<String, ErrorReply> {
        if self.points.len() >= STACK_MAX {
            return Err(ErrorReply::new(409, "point stack full (64): CLR first"));
        }
        self.points.push(Vec3::new(p[0], p[1], p[2]));
        Ok(self.points.len().to_string())
    }

    /// `PS`: pushes a flange pose; answers the stack depth.
    pub fn push_pose(&mut self, pos: [f64; 3], quat: [f64; 4]) -> Result<String, ErrorReply> {
        if self.poses.len() >= STACK_MAX {
            return Err(ErrorReply::new(409, "pose stack full (64): CLR first"));
        }
        let pose =
            Pose::from_abb(pos, quat).map_err(|e| ErrorReply::new(406, format!("PS: {e}")))?;
        self.poses.push(pose);
        Ok(self.poses.len().to_string())
    }

    /// `CLR`.
    pub fn clear(&mut self) {
        self.points.clear();
        self.poses.clear();
    }

    /// `CALC op`: the reply body and what `GET` reads afterwards.
    pub fn calc(
        &self,
        op: CalcOp,
        config: &ProcedureConfig,
    ) -> Result<(String, CalcResult), ErrorReply> {
        let mut literals = BTreeMap::new();
        match op {
            CalcOp::Circle => {
                let c =
                    fit_circle(&self.points).map_err(|e| refused(format!("CALC CIRCLE: {e}")))?;
                let body = format_pos(&c.center);
                literals.insert("centre".to_string(), body.clone());
                literals.insert("radius".to_string(), figure(c.radius));
                let quality = Quality {
                    mean_error_mm: c.rms_mm,
                    max_error_mm: c.max_residual_mm,
                    sigma_mm: c
                        .center_sigma_mm
                        .unwrap_or(0.0)
                        .max(c.center_sigma_for(config.laser_sigma_mm)),
                    sigma_deg: None,
                    ok: true,
                    reasons: vec![],
                };
                Ok((
                    body,
                    CalcResult {
                        literals,
                        quality: Some(quality),
                    },
                ))
            }
            CalcOp::Orient(v) => {
                let r = rot_with_z_along(&Vec3::new(v[0], v[1], v[2]))
                    .map_err(|e| refused(format!("CALC ORIENT: {e}")))?;
                let body = format_orient(&r);
                literals.insert("orient".to_string(), body.clone());
                Ok((
                    body,
                    CalcResult {
                        literals,
                        quality: None,
                    },
                ))
            }
            CalcOp::Recovery {
                angle_deg,
                radius_mm,
            } => {
                let recovery = ushape::recovery_eq12(angle_deg, radius_mm)
                    .map_err(|e| refused(format!("CALC RECOVERY: {e}")))?;
                let body = figure(recovery);
                literals.insert("recovery".to_string(), body.clone());
                Ok((
                    body,
                    CalcResult {
                        literals,
                        quality: None,
                    },
                ))
            }
            CalcOp::Tcp => {
                let cfg = FourPointConfig {
                    sigma_position_mm: config.robot_sigma_mm.max(1e-6),
                    ..FourPointConfig::default()
                };
                let fp = fourpoint::solve(&self.poses, &cfg).map_err(refused)?;
                let body = format_pos(&fp.tcp);
                literals.insert("tcp".to_string(), body.clone());
                literals.insert("fixed_point".to_string(), format_pos(&fp.fixed_point));
                let quality = Quality {
                    mean_error_mm: fp.mean_error_mm,
                    max_error_mm: fp.max_error_mm,
                    sigma_mm: fp.tcp_sigma_mm.iter().copied().fold(0.0, f64::max),
                    sigma_deg: None,
                    ok: true,
                    reasons: vec![],
                };
                Ok((
                    body,
                    CalcResult {
                        literals,
                        quality: Some(quality),
                    },
                ))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_case_answers_the_centre() {
        let mut c = Calculator::default();
        for a in [0.0f64, 2.0, 4.0] {
            c.push_point([10.0 + 5.0 * a.cos(), 20.0 + 5.0 * a.sin(), 3.0])
                .unwrap();
        }
        let (body, res) = c.calc(CalcOp::Circle, &ProcedureConfig::default()).unwrap();
        assert_eq!(body, "[10.000,20.000,3.000]");
        assert_eq!(res.literals["radius"], "5.0000");
    }

    #[test]
    fn degenerate_input_is_refused() {
        let mut c = Calculator::default();
        for x in [0.0, 1.0, 2.0] {
            c.push_point([x, x, 0.0]).unwrap();
        }
        let e = c
            .calc(CalcOp::Circle, &ProcedureConfig::default())
            .unwrap_err();
        assert_eq!(e.code, 422);
        assert!(c.calc(CalcOp::Tcp, &ProcedureConfig::default()).is_err());
        assert!(c
            .calc(CalcOp::Orient([0.0, 0.0, 0.0]), &ProcedureConfig::default())
            .is_err());
    }

    #[test]
    fn recovery_is_equation_12() {
        let c = Calculator::default();
        let cfg = ProcedureConfig::default();
        let op = |angle_deg, radius_mm| CalcOp::Recovery {
            angle_deg,
            radius_mm,
        };
        let (body, _) = c.calc(op(60.0, 5.0), &cfg).unwrap();
        assert!((body.parse::<f64>().unwrap() - 2.5).abs() < 1e-9, "{body}");
        let (body, _) = c.calc(op(90.0, 5.0), &cfg).unwrap();
        assert!(body.parse::<f64>().unwrap().abs() < 1e-9, "{body}");
        assert_eq!(c.calc(op(60.0, 0.0), &cfg).unwrap_err().code, 422);
    }
}
