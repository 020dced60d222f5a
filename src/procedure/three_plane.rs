//! `three-plane` (4.3.2): a work object from three faces measured with the calibrated
//! laser tool. The nominal (CAD) frame and points arrive with `NOM`; each stationary
//! `MEASURE` averages the settle window's readings and answers the point in B
//! (equations 10–11). `FINISH` fits a plane per face, turns the nominal normals onto the
//! measured ones (least squares), moves the nominal planes' cross point onto the measured
//! one, and carries the nominal frame along.
//!
//! Pure state machine: the data arrive in each call's [`Ctx`].

use super::common::{
    jv, not_enough, out_of_order, refused, sensor, Ctx, LaserTool, Outcome, Procedure,
};
use super::config::ProcedureConfig;
use super::fit::{best_rotation, fit_plane, mean_max, Plane};
use crate::geometry::{Mat3, Pose, Vec3};
use crate::protocol::reply::ErrorReply;
use crate::protocol::request::{Nominal, Step};
use crate::rapid::literal::{format_orient, format_pos};
use crate::record::Quality;
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// Faces of the method.
pub const FACES: u32 = 3;

/// The three-plane state machine.
#[derive(Debug, Clone)]
pub struct ThreePlaneRun {
    tool: LaserTool,
    frame: Option<Pose>,
    nominal: BTreeMap<(u32, u32), Vec3>,
    measured: BTreeMap<(u32, u32), Vec3>,
    scatter: BTreeMap<(u32, u32), f64>,
}

impl ThreePlaneRun {
    /// A run measuring with this laser tool.
    pub fn new(tool: LaserTool) -> Self {
        Self {
            tool,
            frame: None,
            nominal: BTreeMap::new(),
            measured: BTreeMap::new(),
            scatter: BTreeMap::new(),
        }
    }

    fn face_points(map: &BTreeMap<(u32, u32), Vec3>, face: u32) -> Vec<Vec3> {
        map.iter()
            .filter(|((f, _), _)| *f == face)
            .map(|(_, p)| *p)
            .collect()
    }

    fn planes(
        &self,
        map: &BTreeMap<(u32, u32), Vec3>,
        what: &str,
    ) -> Result<Vec<Plane>, ErrorReply> {
        (1..=FACES)
            .map(|f| {
                let pts = Self::face_points(map, f);
                if pts.len() < 3 {
                    return Err(not_enough(format!(
                        "{what} face {f}: {} points, 3 needed",
                        pts.len()
                    )));
                }
                fit_plane(&pts).map_err(|e| refused(format!("{what} face {f}: {e}")))
            })
            .collect()
    }

    fn solve(&self, config: &ProcedureConfig) -> Result<Outcome, ErrorReply> {
        let Some(frame) = self.frame else {
            return Err(not_enough("NOM FRAME missing"));
        };
        let nominal = self.planes(&self.nominal, "nominal")?;
        let mut measured = self.planes(&self.measured, "measured")?;
        for (m, n) in measured.iter_mut().zip(&nominal) {
            if m.normal.dot(&n.normal) < 0.0 {
                m.normal = -m.normal;
            }
        }
        let normals = |ps: &[Plane]| -> Vec<Vec3> { ps.iter().map(|p| p.normal).collect() };
        let (nn, mn) = (normals(&nominal), normals(&measured));
        let (Some(cross_nom), Some(cross_meas)) = (cross_point(&nominal), cross_point(&measured))
        else {
            return Err(refused("faces do not meet in one point"));
        };
        let independence = face_independence(&nn);
        if independence < config.min_face_independence {
            return Err(refused(format!(
                "face normals nearly coplanar (|det| {independence:.3}); pick 3 independent faces"
            )));
        }
        let rot = best_rotation(&nn, &mn);
        let trans = cross_meas - rot * cross_nom;
        let fit = Pose::new(trans, rot);
        let uframe = fit.compose(&frame);
        let mut dists = Vec::new();
        for ((f, _), m) in &self.measured {
            let Some(np) = nominal.get((*f as usize).wrapping_sub(1)) else {
                continue;
            };
            let n = rot * np.normal;
            let c = fit.transform_point(&np.centroid);
            dists.push(n.dot(&(m - c)).abs());
        }
        let (mean, max) = mean_max(&dists);
        let point_sigma = config.laser_sigma_mm.max(config.robot_sigma_mm);
        let sigma_mm = cross_sigma(&measured, point_sigma).unwrap_or(f64::INFINITY);
        let sigma_deg = measured
            .iter()
            .map(|p| {
                (p.rms_mm.max(point_sigma) / (p.spread_mm.max(1e-9) * (p.n as f64).sqrt()))
                    .to_degrees()
            })
            .fold(0.0, f64::max);
        let mut literals = BTreeMap::new();
        literals.insert("uframe_trans".to_string(), format_pos(&uframe.trans));
        literals.insert("uframe_rot".to_string(), format_orient(&uframe.rot));
        Ok(Outcome {
            literals,
            quality: Quality {
                mean_error_mm: mean,
                max_error_mm: max,
                sigma_mm,
                sigma_deg: Some(sigma_deg),
                ok: true,
                reasons: vec![],
            },
            diagnostics: json!({
                "cross_nominal": jv(&cross_nom),
                "cross_measured": jv(&cross_meas),
                "face_independence": independence,
                "faces": measured.iter().map(|p| json!({
                    "normal": jv(&p.normal), "rms_mm": p.rms_mm, "max_mm": p.max_mm, "n": p.n,
                })).collect::<Vec<_>>(),
                "residuals_mm": dists,
            }),
        })
    }
}

/// |det| of the three unit normals: 1 for orthogonal faces, 0 for a common direction.
fn face_independence(n: &[Vec3]) -> f64 {
    match n {
        [a, b, c] => a.dot(&b.cross(c)).abs(),
        _ => 0.0,
    }
}

fn normal_matrix(ps: &[Plane]) -> Option<Mat3> {
    match ps {
        [a, b, c] => Some(Mat3::from_rows(&[
            a.normal.transpose(),
            b.normal.transpose(),
            c.normal.transpose(),
        ])),
        _ => None,
    }
}

/// The point on all three planes.
fn cross_point(ps: &[Plane]) -> Option<Vec3> {
    let n = normal_matrix(ps)?;
    let d = Vec3::from_iterator(ps.iter().map(|p| p.normal.dot(&p.centroid)));
    let x = n.try_inverse()? * d;
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// 1σ of the cross point (largest axis) from each plane's offset uncertainty.
fn cross_sigma(ps: &[Plane], point_sigma: f64) -> Option<f64> {
    let inv = normal_matrix(ps)?.try_inverse()?;
    let var = Mat3::from_diagonal(&Vec3::from_iterator(
        ps.iter()
            .map(|p| p.rms_mm.max(point_sigma).powi(2) / p.n as f64),
    ));
    let cov = inv * var * inv.transpose();
    Some((0..3).map(|i| cov[(i, i)]).fold(0.0, f64::max).sqrt())
}

impl Procedure for ThreePlaneRun {
    fn step_name(&self) -> &'static str {
        if self.measured.is_empty() {
            "SETUP"
        } else if self.measured.len() == self.nominal.len() {
            "READY"
        } else {
            "MEASURE"
        }
    }

    fn nom(&mut self, nominal: &Nominal) -> Result<(), ErrorReply> {
        if !self.measured.is_empty() {
            return Err(out_of_order("NOM after the first MEASURE"));
        }
        match nominal {
            Nominal::Frame { pos, quat } => {
                let f = Pose::from_abb(*pos, *quat)
                    .map_err(|e| ErrorReply::new(406, format!("NOM FRAME: {e}")))?;
                self.frame = Some(f);
                Ok(())
            }
            Nominal::Point { face, index, pos } => {
                if !(1..=FACES).contains(face) {
                    return Err(ErrorReply::new(406, format!("face {face}: faces are 1..3")));
                }
                self.nominal
                    .insert((*face, *index), Vec3::new(pos[0], pos[1], pos[2]));
                Ok(())
            }
            _ => Err(out_of_order("three-plane takes NOM FRAME and NOM PT")),
        }
    }

    fn begin(&mut self, step: Step, _n: Option<u32>) -> Result<(), ErrorReply> {
        Err(out_of_order(format!(
            "three-plane has no {} step: MEASURE",
            step.name()
        )))
    }

    fn end(&mut self, step: Step, _ctx: &Ctx) -> Result<String, ErrorReply> {
        Err(out_of_order(format!(
            "three-plane has no {} step",
            step.name()
        )))
    }

    fn measure(&mut self, face: u32, index: u32, ctx: &Ctx) -> Result<String, ErrorReply> {
        if !self.nominal.contains_key(&(face, index)) {
            return Err(out_of_order(format!("no NOM PT {face} {index}")));
        }
        if self.measured.contains_key(&(face, index)) {
            return Err(out_of_order(format!(
                "point {face} {index} already measured"
            )));
        }
        let valid: Vec<(i64, f64)> = ctx
            .laser
            .iter()
            .filter_map(|r| {
                r.value
                    .distance()
                    .filter(|d| d.is_finite())
                    .map(|d| (r.stamp, d))
            })
            .collect();
        if valid.len() < ctx.config.min_readings {
            return Err(sensor(format!(
                "{} valid readings in the settle window ({} in all)",
                valid.len(),
                ctx.laser.len()
            )));
        }
        let n = valid.len() as f64;
        let mean = valid.iter().map(|(_, d)| d).sum::<f64>() / n;
        let sd = (valid.iter().map(|(_, d)| (d - mean).powi(2)).sum::<f64>() / n).sqrt();
        if sd > 10.0 * ctx.config.laser_sigma_mm.max(1e-3) {
            return Err(sensor(format!(
                "readings scatter {sd:.3} mm while standing; redo"
            )));
        }
        let (Some((t0, _)), Some((t1, _))) = (valid.first(), valid.last()) else {
            return Err(sensor("no readings"));
        };
        let p0 = ctx
            .track
            .pose_at(*t0)
            .map_err(|e| sensor(format!("measure: {e}")))?;
        let p1 = ctx
            .track
            .pose_at(*t1)
            .map_err(|e| sensor(format!("measure: {e}")))?;
        if (p1.trans - p0.trans).norm() > 0.05 {
            return Err(not_enough("the robot moved during the settle window; redo"));
        }
        let mid = ctx
            .track
            .pose_at((t0 + t1) / 2)
            .map_err(|e| sensor(format!("measure: {e}")))?;
        let point = self.tool.hit(&mid, mean);
        self.measured.insert((face, index), point);
        self.scatter.insert((face, index), sd);
        Ok(format_pos(&point))
    }

    fn finish(&mut self, config: &ProcedureConfig) -> Result<Outcome, ErrorReply> {
        self.solve(config)
    }

    fn diagnostics(&self) -> Value {
        json!({
            "nominal": self.nominal.iter().map(|((f, i), p)| json!([f, i, jv(p)])).collect::<Vec<_>>(),
            "measured": self.measured.iter().map(|((f, i), p)| json!([f, i, jv(p)])).collect::<Vec<_>>(),
            "reading_sd_mm": self.scatter.iter().map(|((f, i), s)| json!([f, i, s])).collect::<Vec<_>>(),
        })
    }
}
