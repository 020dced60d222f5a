//! The small fits the procedures need between the sensors and the solvers: a plane, a
//! circle in 3-D, the closest points of two lines, the two-line edge of a laser scan,
//! the rotation that best maps one set of directions onto another.
//!
//! Pure and total: bad geometry (too few points, collinear points, parallel lines, a scan
//! without a kink) is an error that names it, NaN never leaves as a number. Nothing here
//! knows about protocol or time.

use crate::geometry::{nearest_rotation, rot_from_matrix, Mat3, Rot, Vec3};
use nalgebra::{Matrix3, SymmetricEigen};
use thiserror::Error;

/// Why a fit cannot be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FitError {
    /// Fewer points than the fit needs.
    #[error("{what}: {found} points, {need} needed")]
    TooFew {
        /// The fit.
        what: &'static str,
        /// Points given.
        found: usize,
        /// Points needed.
        need: usize,
    },
    /// An input value is NaN or infinite.
    #[error("{what}: input {index} is not finite")]
    NotFinite {
        /// The fit.
        what: &'static str,
        /// The offending input.
        index: usize,
    },
    /// The points lie (nearly) on a line, so no plane or circle is determined.
    #[error("{what}: points are collinear (spread {spread_mm:.3} mm across the line)")]
    Collinear {
        /// The fit.
        what: &'static str,
        /// The RMS distance across the best line, mm.
        spread_mm: f64,
    },
    /// Two lines are (nearly) parallel, so they have no single closest point.
    #[error("lines are parallel (angle {angle_deg:.3} deg)")]
    Parallel {
        /// The angle between them, degrees.
        angle_deg: f64,
    },
    /// A scan profile shows no edge (no kink between two straight segments).
    #[error("scan: no edge found ({reason})")]
    NoEdge {
        /// Why.
        reason: &'static str,
    },
}

/// A fitted plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// The points' centroid, on the plane.
    pub centroid: Vec3,
    /// Unit normal.
    pub normal: Vec3,
    /// RMS distance of the points to the plane, mm.
    pub rms_mm: f64,
    /// Largest distance, mm.
    pub max_mm: f64,
    /// RMS spread of the points along the plane's weaker in-plane axis, mm.
    pub spread_mm: f64,
    /// Number of points.
    pub n: usize,
}

impl Plane {
    /// Signed distance of `p` from the plane along the normal, mm.
    pub fn distance(&self, p: &Vec3) -> f64 {
        self.normal.dot(&(p - self.centroid))
    }
}

fn check_finite(what: &'static str, points: &[Vec3]) -> Result<(), FitError> {
    match points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        Some(index) => Err(FitError::NotFinite { what, index }),
        None => Ok(()),
    }
}

/// Collinear below this in-plane spread ratio (weaker / stronger axis).
const COLLINEAR_RATIO: f64 = 1e-3;

/// The least-squares plane through at least three points.
pub fn fit_plane(points: &[Vec3]) -> Result<Plane, FitError> {
    const WHAT: &str = "plane";
    if points.len() < 3 {
        return Err(FitError::TooFew {
            what: WHAT,
            found: points.len(),
            need: 3,
        });
    }
    check_finite(WHAT, points)?;
    let n = points.len() as f64;
    let centroid = points.iter().sum::<Vec3>() / n;
    let cov: Matrix3<f64> = points
        .iter()
        .map(|p| (p - centroid) * (p - centroid).transpose())
        .sum::<Matrix3<f64>>()
        / n;
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|a, b| eig.eigenvalues[*a].total_cmp(&eig.eigenvalues[*b]));
    let [i_min, i_mid, i_max] = order;
    let mid = eig.eigenvalues[i_mid].max(0.0);
    let max = eig.eigenvalues[i_max].max(0.0);
    if max <= 0.0 || (mid / max).sqrt() < COLLINEAR_RATIO {
        return Err(FitError::Collinear {
            what: WHAT,
            spread_mm: mid.sqrt(),
        });
    }
    let normal = eig.eigenvectors.column(i_min).into_owned().normalize();
    let dists: Vec<f64> = points
        .iter()
        .map(|p| normal.dot(&(p - centroid)).abs())
        .collect();
    Ok(Plane {
        centroid,
        normal,
        rms_mm: rms(&dists),
        max_mm: dists.iter().copied().fold(0.0, f64::max),
        spread_mm: mid.sqrt(),
        n: points.len(),
    })
}

fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// A circle in 3-D.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// Centre, mm.
    pub center: Vec3,
    /// Unit normal of its plane (sign arbitrary).
    pub normal: Vec3,
    /// Radius, mm.
    pub radius: f64,
    /// RMS of the points' distance to the circle (in-plane radial and out-of-plane), mm.
    pub rms_mm: f64,
    /// Largest such distance, mm.
    pub max_mm: f64,
    /// How much the centre's uncertainty exceeds a point's: σ_centre ≈ dilution × σ_point.
    pub dilution: f64,
}

/// The circle through three or more points (exact for three, least squares beyond).
pub fn fit_circle(points: &[Vec3]) -> Result<Circle, FitError> {
    const WHAT: &str = "circle";
    let plane = fit_plane(points).map_err(|e| match e {
        FitError::Collinear { spread_mm, .. } => FitError::Collinear {
            what: WHAT,
            spread_mm,
        },
        FitError::TooFew { found, need, .. } => FitError::TooFew {
            what: WHAT,
            found,
            need,
        },
        other => other,
    })?;
    let (u, v) = plane_axes(&plane.normal);
    // Kåsa fit in the plane: x² + y² + D x + E y + F = 0.
    let mut ata = Matrix3::<f64>::zeros();
    let mut atb = Vec3::zeros();
    for p in points {
        let d = p - plane.centroid;
        let (x, y) = (d.dot(&u), d.dot(&v));
        let row = Vec3::new(x, y, 1.0);
        ata += row * row.transpose();
        atb += row * (-(x * x + y * y));
    }
    let Some(inv) = ata.try_inverse() else {
        return Err(FitError::Collinear {
            what: WHAT,
            spread_mm: plane.spread_mm,
        });
    };
    let sol = inv * atb;
    let (cx, cy) = (-sol.x / 2.0, -sol.y / 2.0);
    let r2 = cx * cx + cy * cy - sol.z;
    if !r2.is_finite() || r2 <= 0.0 {
        return Err(FitError::Collinear {
            what: WHAT,
            spread_mm: plane.spread_mm,
        });
    }
    let radius = r2.sqrt();
    let center = plane.centroid + u * cx + v * cy;
    if !center.iter().all(|c| c.is_finite()) {
        return Err(FitError::Collinear {
            what: WHAT,
            spread_mm: plane.spread_mm,
        });
    }
    let dists: Vec<f64> = points
        .iter()
        .map(|p| {
            let d = p - center;
            let h = d.dot(&plane.normal);
            let radial = (d - plane.normal * h).norm() - radius;
            (radial * radial + h * h).sqrt()
        })
        .collect();
    // The centre is pinned by the points' angular spread: σ_c ≈ σ_p √(2/n) / spread, with
    // the spread the weaker in-plane RMS relative to the radius.
    let spread = (plane.spread_mm / radius).clamp(1e-6, 1.0);
    let dilution = (2.0 / points.len() as f64).sqrt() / spread;
    Ok(Circle {
        center,
        normal: plane.normal,
        radius,
        rms_mm: rms(&dists),
        max_mm: dists.iter().copied().fold(0.0, f64::max),
        dilution,
    })
}

/// Two unit vectors spanning the plane with this normal.
pub fn plane_axes(normal: &Vec3) -> (Vec3, Vec3) {
    let seed = if normal.x.abs() < 0.9 {
        Vec3::x()
    } else {
        Vec3::y()
    };
    let u = normal.cross(&seed).normalize();
    let v = normal.cross(&u);
    (u, v)
}

/// A line through `point` along unit `dir`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    /// A point on the line.
    pub point: Vec3,
    /// Unit direction.
    pub dir: Vec3,
}

impl Line {
    /// The line through two distinct points.
    pub fn through(a: &Vec3, b: &Vec3) -> Result<Self, FitError> {
        let d = b - a;
        if d.norm().is_nan() || d.norm() <= 1e-9 {
            return Err(FitError::TooFew {
                what: "line (the two points coincide)",
                found: 1,
                need: 2,
            });
        }
        Ok(Self {
            point: *a,
            dir: d.normalize(),
        })
    }
}

/// Where two lines come closest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    /// Middle of the common normal.
    pub midpoint: Vec3,
    /// Length of the common normal (the offset of skew lines), mm.
    pub distance: f64,
    /// Angle between the lines, degrees (0..90).
    pub angle_deg: f64,
}

/// The closest points of two lines; refuses lines within 1° of parallel.
pub fn closest(a: &Line, b: &Line) -> Result<Closest, FitError> {
    let cos = a.dir.dot(&b.dir).clamp(-1.0, 1.0);
    let angle_deg = cos.abs().acos().to_degrees();
    if angle_deg.is_nan() || angle_deg <= 1.0 {
        return Err(FitError::Parallel { angle_deg });
    }
    let w = a.point - b.point;
    let (d1, d2) = (a.dir.dot(&w), b.dir.dot(&w));
    let den = 1.0 - cos * cos;
    let s = (cos * d2 - d1) / den;
    let t = (d2 - cos * d1) / den;
    let pa = a.point + a.dir * s;
    let pb = b.point + b.dir * t;
    Ok(Closest {
        midpoint: (pa + pb) / 2.0,
        distance: (pa - pb).norm(),
        angle_deg,
    })
}

/// A straight-line fit `r = a + b s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit2 {
    /// Intercept.
    pub a: f64,
    /// Slope.
    pub b: f64,
    /// RMS residual.
    pub rms: f64,
}

impl LineFit2 {
    /// The line's value at `s`.
    pub fn at(&self, s: f64) -> f64 {
        self.a + self.b * s
    }
}

/// Least-squares line through `(s, r)` pairs (at least two distinct `s`).
pub fn fit_line2(s: &[f64], r: &[f64]) -> Option<LineFit2> {
    let n = s.len().min(r.len());
    if n < 2 {
        return None;
    }
    let nf = n as f64;
    let ms = s.iter().take(n).sum::<f64>() / nf;
    let mr = r.iter().take(n).sum::<f64>() / nf;
    let (mut sss, mut ssr) = (0.0, 0.0);
    for (x, y) in s.iter().zip(r) {
        sss += (x - ms) * (x - ms);
        ssr += (x - ms) * (y - mr);
    }
    if sss.is_nan() || sss <= 1e-12 {
        return None;
    }
    let b = ssr / sss;
    let a = mr - b * ms;
    let res: Vec<f64> = s.iter().zip(r).map(|(x, y)| y - (a + b * x)).collect();
    Some(LineFit2 {
        a,
        b,
        rms: rms(&res),
    })
}

/// The edge of a scan profile: where the first straight segment meets the second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileEdge {
    /// Travel at the edge, mm.
    pub s: f64,
    /// Reading at the edge (on the first segment), mm.
    pub r: f64,
    /// Slope change between the segments (dimensionless).
    pub kink: f64,
    /// RMS residual of the two-line fit, mm.
    pub rms: f64,
    /// Points in the first and second segment.
    pub counts: (usize, usize),
}

/// The least-squares two-line edge of a profile `r(s)` (4.3.1.3): the breakpoint that
/// minimises the total squared residual of two lines, then the lines' crossing. `s` must
/// increase. At least `min_side` points on either side, and a kink of at least
/// `min_kink` in slope, or there is no edge.
pub fn two_line_edge(
    s: &[f64],
    r: &[f64],
    min_side: usize,
    min_kink: f64,
) -> Result<ProfileEdge, FitError> {
    let n = s.len().min(r.len());
    if n < 2 * min_side.max(2) {
        return Err(FitError::TooFew {
            what: "scan profile",
            found: n,
            need: 2 * min_side.max(2),
        });
    }
    if let Some(index) = s
        .iter()
        .chain(r.iter())
        .position(|v| !v.is_finite())
        .map(|i| i % n)
    {
        return Err(FitError::NotFinite {
            what: "scan profile",
            index,
        });
    }
    let prefix = Prefix::new(&s[..n], &r[..n]);
    let side = min_side.max(2);
    let mut best: Option<(f64, usize)> = None;
    for k in side..=(n - side) {
        let sse = prefix.sse(0, k) + prefix.sse(k, n);
        let better = match best {
            Some((b, _)) => sse < b,
            None => true,
        };
        if better {
            best = Some((sse, k));
        }
    }
    let Some((sse, k)) = best else {
        return Err(FitError::NoEdge {
            reason: "too few points",
        });
    };
    let (Some(l1), Some(l2)) = (fit_line2(&s[..k], &r[..k]), fit_line2(&s[k..n], &r[k..n])) else {
        return Err(FitError::NoEdge {
            reason: "a segment has no extent",
        });
    };
    let kink = l2.b - l1.b;
    if kink.is_nan() || kink.abs() < min_kink {
        return Err(FitError::NoEdge {
            reason: "the profile has no kink",
        });
    }
    let s_edge = (l1.a - l2.a) / (l2.b - l1.b);
    let (lo, hi) = (s[0], s[n - 1]);
    if !(s_edge >= lo && s_edge <= hi) {
        return Err(FitError::NoEdge {
            reason: "the lines cross outside the scan",
        });
    }
    Ok(ProfileEdge {
        s: s_edge,
        r: l1.at(s_edge),
        kink,
        rms: (sse / n as f64).sqrt(),
        counts: (k, n - k),
    })
}

/// Prefix sums for O(1) line-fit residuals of any index range.
struct Prefix {
    s: Vec<f64>,
    r: Vec<f64>,
    ss: Vec<f64>,
    sr: Vec<f64>,
    rr: Vec<f64>,
}

impl Prefix {
    fn new(s: &[f64], r: &[f64]) -> Self {
        // Centre the data so the sums keep their precision.
        let s0 = s.first().copied().unwrap_or(0.0);
        let r0 = r.first().copied().unwrap_or(0.0);
        let mut p = Prefix {
            s: vec![0.0],
            r: vec![0.0],
            ss: vec![0.0],
            sr: vec![0.0],
            rr: vec![0.0],
        };
        let (mut a, mut b, mut c, mut d, mut e) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (x, y) in s.iter().zip(r) {
            let (x, y) = (x - s0, y - r0);
            a += x;
            b += y;
            c += x * x;
            d += x * y;
            e += y * y;
            p.s.push(a);
            p.r.push(b);
            p.ss.push(c);
            p.sr.push(d);
            p.rr.push(e);
        }
        p
    }

    fn sse(&self, i: usize, j: usize) -> f64 {
        let n = (j - i) as f64;
        let sum = |v: &Vec<f64>| v[j] - v[i];
        let (sx, sy) = (sum(&self.s), sum(&self.r));
        let sxx = sum(&self.ss) - sx * sx / n;
        let sxy = sum(&self.sr) - sx * sy / n;
        let syy = sum(&self.rr) - sy * sy / n;
        if sxx <= 1e-15 {
            return syy.max(0.0);
        }
        (syy - sxy * sxy / sxx).max(0.0)
    }
}

/// The rotation `R` minimising Σ|R aᵢ − bᵢ|² (Kabsch) for unit direction pairs.
pub fn best_rotation(from: &[Vec3], to: &[Vec3]) -> Rot {
    let mut h = Mat3::zeros();
    for (a, b) in from.iter().zip(to) {
        h += b * a.transpose();
    }
    rot_from_matrix(&nearest_rotation(&h))
}

/// Mean and max of a list of distances (0, 0 when empty).
pub fn mean_max(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    (
        v.iter().sum::<f64>() / v.len() as f64,
        v.iter().copied().fold(0.0, f64::max),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn circle_through_three_points_is_exact() {
        let c = Vec3::new(10.0, -5.0, 3.0);
        let pts: Vec<Vec3> = [0.3f64, 2.0, 4.1]
            .iter()
            .map(|a| c + Vec3::new(a.cos(), a.sin(), 0.0) * 25.0)
            .collect();
        let fit = fit_circle(&pts).unwrap();
        assert!((fit.center - c).norm() < 1e-9);
        assert!((fit.radius - 25.0).abs() < 1e-9);
        assert!(fit.normal.z.abs() > 0.999_999);
    }

    #[test]
    fn collinear_points_are_refused() {
        let pts = [
            Vec3::zeros(),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(2.0, 2.0, 0.0),
        ];
        assert!(matches!(fit_circle(&pts), Err(FitError::Collinear { .. })));
    }

    #[test]
    fn skew_lines_meet_at_their_common_normal() {
        let a = Line::through(&Vec3::new(-1.0, 0.0, 0.0), &Vec3::new(1.0, 0.0, 0.0)).unwrap();
        let b = Line::through(&Vec3::new(0.0, -1.0, 0.04), &Vec3::new(0.0, 1.0, 0.04)).unwrap();
        let c = closest(&a, &b).unwrap();
        assert!((c.distance - 0.04).abs() < 1e-12);
        assert!((c.midpoint - Vec3::new(0.0, 0.0, 0.02)).norm() < 1e-12);
        assert!(closest(&a, &a).is_err());
    }

    #[test]
    fn two_line_edge_finds_the_kink() {
        let s: Vec<f64> = (0..200).map(|i| i as f64 * 0.05).collect();
        let r: Vec<f64> = s
            .iter()
            .map(|x| if *x < 4.321 { 85.0 } else { 85.0 + (x - 4.321) })
            .collect();
        let e = two_line_edge(&s, &r, 5, 0.2).unwrap();
        assert!((e.s - 4.321).abs() < 0.01, "{e:?}");
        assert!((e.r - 85.0).abs() < 0.01);
        let flat = vec![85.0; 200];
        assert!(two_line_edge(&s, &flat, 5, 0.2).is_err());
    }

    proptest! {
        #[test]
        fn fits_never_panic(pts in prop::collection::vec(
            prop::array::uniform3(prop::num::f64::ANY), 0..8)) {
            let pts: Vec<Vec3> = pts.iter().map(|p| Vec3::new(p[0], p[1], p[2])).collect();
            if let Ok(c) = fit_circle(&pts) {
                prop_assert!(c.center.iter().all(|v| v.is_finite()));
            }
            let _ = fit_plane(&pts);
        }

        #[test]
        fn edge_never_panics(r in prop::collection::vec(prop::num::f64::ANY, 0..40)) {
            let s: Vec<f64> = (0..r.len()).map(|i| i as f64).collect();
            if let Ok(e) = two_line_edge(&s, &r, 3, 0.1) {
                prop_assert!(e.s.is_finite() && e.r.is_finite());
            }
        }
    }
}
