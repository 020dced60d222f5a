//! The U-shaped two-beam tool (4.4.1, 4.4.2): the beams' crossing from one loop of the
//! rod, the rod's axis from two loops, the recovery of a tilted rod (equation 12 and the
//! exact version) and the object tip by equation 13.
//!
//! **A loop.** The rod (axis ⟂ the beams' plane) moves on a circle around the crossing
//! and blocks and unblocks each beam twice: 8 edges. A block and the following unblock
//! of one beam are at flange positions whose axis is `+r` and `−r` from that beam, so
//! their midpoint has the axis exactly on the beam (distance is linear along the chord).
//! The two midpoints of a beam give the beam's line in flange-position space, and the
//! closest point of the two lines is the flange position with the axis through the
//! crossing. Their shortest distance is the beams' offset (4.4.1.3) — meaningful when
//! the midpoints' heights come from the lift-off measurement of Figure 54; within one
//! flat loop both lines lie in the loop's plane.
//!
//! **Recovery, exact.** A flat-ended rod of radius `r` whose axis (unit `a`) makes the
//! angle `φ` with a beam line through the crossing `X`: put the tip centre at
//! `T = X + s a`, the rod occupying axial positions `≥ s`. The beam point `X + λ b` is at
//! axial position `λ cos φ` and at distance `|λ| sin φ` from the axis, so it is inside
//! the rod's radius for axial positions in `[−r |cot φ|, r |cot φ|]`. The beam is clear
//! of the rod exactly when `s ≥ r |cot φ|`: that is the recovery. Equation 12,
//! `cos φ · r`, is its small-tilt form (`sin φ ≈ 1`); at φ = 75° they differ by 3.5 %.
//! With a 25° tilt, `|cot φ|` moves by about 1 per radian of the beam's inclination
//! out of the loop's plane, so the beams' directions must be known in 3D: a flat loop
//! sees only their projections; [`beam_dirs_from_tilted_loops`] adds loops with
//! the rod tilted.
//!
//! **A loop's beam line and the rod axis.** The flange positions that put the axis
//! (unit `a`) through a beam (unit `b`) form the plane spanned by `a` and `b`; a flat
//! loop sees the line where that plane cuts the loop's plane: tilting the rod turns a
//! beam's line by its inclination times the tilt across it. A delay of the edge stamps
//! turns a whole loop (both lines) about its centre, so the tilted loops' turns are
//! solved for with the beams' inclinations.
//!
//! Pure: no I/O, no clock.

use crate::geometry::{Pose, Vec3};
use crate::solve::lines::{closest_points, Line3, LineError};

/// One beam edge of a loop, in time order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopEdge {
    /// Which beam: 0 or 1.
    pub beam: u8,
    /// `true` when the beam became blocked, `false` when it cleared.
    pub blocked: bool,
    /// The flange position at the edge, B, mm.
    pub flange: Vec3,
}

/// Midpoints closer than this (mm) cannot give a beam's direction.
pub const MIN_MIDPOINT_SEPARATION_MM: f64 = 1.0;
/// Beams closer than this to parallel (degrees) have no usable crossing.
pub const MIN_BEAM_ANGLE_DEG: f64 = 10.0;

/// Why a loop or a derived quantity could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UshapeError {
    /// A loop must have exactly 8 edges.
    #[error("a loop needs exactly 8 beam edges, got {found}")]
    EdgeCount {
        /// How many were given.
        found: usize,
    },
    /// A beam id other than 0 or 1.
    #[error("edge {index}: beam {beam} does not exist (0 or 1)")]
    UnknownBeam {
        /// Edge index.
        index: usize,
        /// The id found.
        beam: u8,
    },
    /// A beam does not have two blocks and two unblocks, alternating.
    #[error("beam {beam}: edges must alternate block/unblock, two of each ({blocks} blocks, {clears} unblocks, alternating: {alternating})")]
    EdgePattern {
        /// The beam.
        beam: u8,
        /// Blocks found.
        blocks: usize,
        /// Unblocks found.
        clears: usize,
        /// Whether they alternate.
        alternating: bool,
    },
    /// A coordinate or argument is NaN or infinite.
    #[error("{what} is not finite")]
    NotFinite {
        /// Which input.
        what: String,
    },
    /// The two midpoints on a beam coincide: its direction is unobservable.
    #[error("beam {beam}: its two midpoints are {distance_mm:.3} mm apart (need ≥ {MIN_MIDPOINT_SEPARATION_MM} mm): the beam's direction is unobservable")]
    MidpointsCoincide {
        /// The beam.
        beam: u8,
        /// Their distance.
        distance_mm: f64,
    },
    /// The beams are (nearly) parallel.
    #[error("the beams are {angle_deg:.2}° apart (need ≥ {MIN_BEAM_ANGLE_DEG}°): their crossing is unobservable")]
    ParallelBeams {
        /// Their angle.
        angle_deg: f64,
    },
    /// The two loops' crossings are too close to give the rod's axis.
    #[error("the two crossings are {distance_mm:.3} mm apart (need ≥ {MIN_MIDPOINT_SEPARATION_MM} mm): the rod axis is unobservable")]
    CrossingsCoincide {
        /// Their distance.
        distance_mm: f64,
    },
    /// A radius that is not positive.
    #[error("the rod radius must be > 0, got {radius}")]
    BadRadius {
        /// The value.
        radius: f64,
    },
    /// The rod axis is (nearly) along the beam: it never clears.
    #[error("the rod axis is {angle_deg:.3}° from the beam: the beam would never clear")]
    AxisAlongBeam {
        /// The angle.
        angle_deg: f64,
    },
    /// Fewer than two tilted loops, or none tilted enough, to see the beams' inclination.
    #[error("{views} tilted loop(s), the most tilted {angle_deg:.2}° (need two, one ≥ {MIN_AXES_ANGLE_DEG}°): the beams' inclination out of the loop plane is unobservable")]
    AxesTooClose {
        /// How many tilted loops were given.
        views: usize,
        /// The largest tilt from the loop plane's normal.
        angle_deg: f64,
    },
    /// The tilts cannot tell a beam's inclination from the loops' turns (e.g. all along
    /// one beam).
    #[error("the tilted loops cannot separate the beams' inclinations from their turns (condition {condition:.4}, need ≥ {MIN_VIEW_CONDITION}): tilt the rod across both beams")]
    TiltAlongBeam {
        /// Smallest over largest singular value of the least-squares design.
        condition: f64,
    },
    /// A tilted loop's rod axis is too far from the loop plane's normal.
    #[error("a tilted loop's rod axis is {angle_deg:.2}° from the loop plane's normal (60° max)")]
    AxisOffNormal {
        /// The angle.
        angle_deg: f64,
    },
    /// A line computation failed.
    #[error("{0}")]
    Line(#[from] LineError),
}

/// One loop's result.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopResult {
    /// The flange position with the rod axis through the crossing, B, mm.
    pub crossing_flange: Vec3,
    /// The block/unblock midpoints, `[beam][pass]`, B, mm.
    pub midpoints: [[Vec3; 2]; 2],
    /// The shortest distance between the two beam lines, mm (4.4.1.3's offset).
    pub offset_mm: f64,
    /// The beams' unit directions (flange-position space = B), from pass 0 to pass 1.
    pub beam_dirs: [Vec3; 2],
    /// The angle between the beams, degrees.
    pub beam_angle_deg: f64,
    /// Each beam's chord length between its block and unblock, `[beam][pass]`, mm: the
    /// rod's diameter over the crossing angle (a check on the rod and the timing).
    pub chords_mm: [[f64; 2]; 2],
}

/// The most tilted loop must be this far from the loop plane's normal (degrees) to
/// show the beams' inclination.
pub const MIN_AXES_ANGLE_DEG: f64 = 5.0;

/// One loop with the rod tilted, for [`beam_dirs_from_tilted_loops`]: its rod axis and
/// the two beams' lines it saw (B).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltedView {
    /// The rod axis during the loop (either sense).
    pub axis: Vec3,
    /// Beam 1's and beam 2's lines in flange-position space.
    pub lines: [Vec3; 2],
}

/// The two beams' 3D directions from their lines in flat loops (`flat`, free of any
/// turn: e.g. the sum of two opposite loops) and in loops with the rod tilted, each of
/// which may be turned about the loop plane's normal `normal` by an unknown angle (a
/// delay of the edge stamps turns a loop's answer about its centre by `v·δ/R`).
///
/// A beam inclined `δ` out of the plane turns its line in a loop with axis `a` by
/// `−δ (a_h·m)/(a·n)` (`a_h` the axis's part in the plane, `m` the in-plane normal of
/// the beam); the loop's own turn `θ` adds to both beams. Least squares over the views
/// for `δ₁, δ₂` and each `θ`: at least two tilts, not all along one beam. Returns the
/// directions and each view's turn (rad).
pub fn beam_dirs_from_tilted_loops(
    normal: &Vec3,
    flat: &[Vec3; 2],
    views: &[TiltedView],
) -> Result<([Vec3; 2], Vec<f64>), UshapeError> {
    check(normal, || "loop plane normal".into())?;
    let Some(n) = normal.try_normalize(1e-12) else {
        return Err(UshapeError::Line(LineError::ZeroDirection));
    };
    let mut b_h = [Vec3::zeros(); 2];
    for (i, f) in flat.iter().enumerate() {
        check(f, || format!("beam {} flat line", i + 1))?;
        let in_plane = f - n * n.dot(f);
        b_h[i] = in_plane
            .try_normalize(1e-9)
            .ok_or(UshapeError::Line(LineError::ZeroDirection))?;
    }
    if views.len() < 2 {
        return Err(UshapeError::AxesTooClose {
            views: views.len(),
            angle_deg: 0.0,
        });
    }
    let cols = 2 + views.len();
    let mut a = nalgebra::DMatrix::<f64>::zeros(2 * views.len(), cols);
    let mut y = nalgebra::DVector::<f64>::zeros(2 * views.len());
    let mut max_tilt_deg = 0.0f64;
    for (k, v) in views.iter().enumerate() {
        check(&v.axis, || format!("view {k} axis"))?;
        let ax = v
            .axis
            .try_normalize(1e-12)
            .ok_or(UshapeError::Line(LineError::ZeroDirection))?;
        let an = ax.dot(&n);
        if an.abs() < 0.5 {
            return Err(UshapeError::AxisOffNormal {
                angle_deg: an.abs().acos().to_degrees(),
            });
        }
        max_tilt_deg = max_tilt_deg.max(an.abs().min(1.0).acos().to_degrees());
        let a_h = ax - n * an;
        for (i, line) in v.lines.iter().enumerate() {
            check(line, || format!("view {k} beam {} line", i + 1))?;
            let m = n.cross(&b_h[i]);
            let l = line - n * n.dot(line);
            let l = if l.dot(&b_h[i]) < 0.0 { -l } else { l };
            let row = 2 * k + i;
            y[row] = l.dot(&m).atan2(l.dot(&b_h[i]));
            a[(row, i)] = -a_h.dot(&m) / an;
            a[(row, 2 + k)] = 1.0;
        }
    }
    if max_tilt_deg < MIN_AXES_ANGLE_DEG {
        return Err(UshapeError::AxesTooClose {
            views: views.len(),
            angle_deg: max_tilt_deg,
        });
    }
    let svd = a.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    // The inclination of a beam is seen only through how its turn differs from the
    // other beam's across the tilts.
    if smax.is_nan() || smax <= 0.0 || smin / smax < MIN_VIEW_CONDITION {
        return Err(UshapeError::TiltAlongBeam {
            condition: smin / smax.max(1e-300),
        });
    }
    let x = svd
        .solve(&y, 1e-12)
        .map_err(|_| UshapeError::TiltAlongBeam { condition: 0.0 })?;
    let dirs = [0, 1].map(|i| (b_h[i] + n * x[i]).normalize());
    let turns = (0..views.len()).map(|k| x[2 + k]).collect();
    Ok((dirs, turns))
}

/// The tilted views must separate the beams' inclinations from the loops' turns: the
/// smallest singular value of the design over the largest.
pub const MIN_VIEW_CONDITION: f64 = 0.02;

/// Solves one loop of 8 edges (time order).
pub fn solve_loop(edges: &[LoopEdge]) -> Result<LoopResult, UshapeError> {
    if edges.len() != 8 {
        return Err(UshapeError::EdgeCount { found: edges.len() });
    }
    for (index, e) in edges.iter().enumerate() {
        if e.beam > 1 {
            return Err(UshapeError::UnknownBeam {
                index,
                beam: e.beam,
            });
        }
        check(&e.flange, || format!("edge {index} flange position"))?;
    }
    let mut midpoints = [[Vec3::zeros(); 2]; 2];
    let mut chords_mm = [[0.0; 2]; 2];
    for beam in 0..2u8 {
        let pairs = pair_edges(edges, beam)?;
        for (pass, (b, c)) in pairs.iter().enumerate() {
            midpoints[beam as usize][pass] = (b + c) / 2.0;
            chords_mm[beam as usize][pass] = (b - c).norm();
        }
    }
    let crossing = beams_from_midpoints(&midpoints)?;
    Ok(LoopResult {
        chords_mm,
        ..crossing
    })
}

/// The crossing from the four midpoints `[beam][pass]` (e.g. with heights from the
/// lift-off measurement, to get the beams' true offset).
pub fn beams_from_midpoints(midpoints: &[[Vec3; 2]; 2]) -> Result<LoopResult, UshapeError> {
    let mut lines = Vec::with_capacity(2);
    for (beam, m) in midpoints.iter().enumerate() {
        check(&m[0], || format!("beam {beam} midpoint 0"))?;
        check(&m[1], || format!("beam {beam} midpoint 1"))?;
        let distance_mm = (m[1] - m[0]).norm();
        if distance_mm < MIN_MIDPOINT_SEPARATION_MM {
            return Err(UshapeError::MidpointsCoincide {
                beam: beam as u8,
                distance_mm,
            });
        }
        lines.push(Line3::through(&m[0], &m[1])?);
    }
    let (a, b) = (lines[0], lines[1]);
    let cross_angle = a.dir.cross(&b.dir).norm().asin().to_degrees();
    if cross_angle < MIN_BEAM_ANGLE_DEG {
        return Err(UshapeError::ParallelBeams {
            angle_deg: cross_angle,
        });
    }
    let cp = closest_points(&a, &b)?;
    Ok(LoopResult {
        crossing_flange: cp.midpoint,
        midpoints: *midpoints,
        offset_mm: cp.distance,
        beam_dirs: [a.dir, b.dir],
        beam_angle_deg: cp.angle_deg,
        chords_mm: [[0.0; 2]; 2],
    })
}

/// The block/unblock pairs of one beam, in pass order. The loop may start with the
/// beam blocked: then its first edge is an unblock, paired with its last (a block).
fn pair_edges(edges: &[LoopEdge], beam: u8) -> Result<[(Vec3, Vec3); 2], UshapeError> {
    let mine: Vec<&LoopEdge> = edges.iter().filter(|e| e.beam == beam).collect();
    let blocks = mine.iter().filter(|e| e.blocked).count();
    let clears = mine.len() - blocks;
    let alternating = mine.windows(2).all(|w| w[0].blocked != w[1].blocked);
    if mine.len() != 4 || blocks != 2 || !alternating {
        return Err(UshapeError::EdgePattern {
            beam,
            blocks,
            clears,
            alternating,
        });
    }
    let f = |i: usize| mine[i].flange;
    Ok(if mine[0].blocked {
        [(f(0), f(1)), (f(2), f(3))]
    } else {
        [(f(1), f(2)), (f(3), f(0))]
    })
}

/// The rod's axis direction (unit, B) from the crossings of two loops at two heights:
/// from `c1` towards `c2`, i.e. the direction the flange moved. The point of the rod at
/// the crossing moved the other way along the rod.
pub fn rod_axis(c1: &Vec3, c2: &Vec3) -> Result<Vec3, UshapeError> {
    check(c1, || "crossing 1".into())?;
    check(c2, || "crossing 2".into())?;
    let d = c2 - c1;
    let distance_mm = d.norm();
    if distance_mm < MIN_MIDPOINT_SEPARATION_MM {
        return Err(UshapeError::CrossingsCoincide { distance_mm });
    }
    Ok(d / distance_mm)
}

/// Equation 12 as printed: `cos(angle) · radius`, with `angle_deg` the angle between
/// the rod axis and the beam. The small-tilt form of [`recovery_exact`].
pub fn recovery_eq12(angle_deg: f64, radius: f64) -> Result<f64, UshapeError> {
    if !angle_deg.is_finite() {
        return Err(UshapeError::NotFinite {
            what: "angle".into(),
        });
    }
    check_radius(radius)?;
    Ok(angle_deg.to_radians().cos().abs() * radius)
}

/// The exact recovery (see the module documentation): how far past the crossing, along
/// the axis, the flat tip's centre is when the beam clears: `r · |cot φ|`.
pub fn recovery_exact(axis_b: &Vec3, beam_dir_b: &Vec3, radius: f64) -> Result<f64, UshapeError> {
    check(axis_b, || "rod axis".into())?;
    check(beam_dir_b, || "beam direction".into())?;
    check_radius(radius)?;
    let (na, nb) = (axis_b.norm(), beam_dir_b.norm());
    if na < 1e-12 || nb < 1e-12 {
        return Err(UshapeError::Line(LineError::ZeroDirection));
    }
    let cos = (axis_b.dot(beam_dir_b) / (na * nb)).abs();
    let sin = (axis_b.cross(beam_dir_b).norm() / (na * nb)).abs();
    let angle_deg = sin.atan2(cos).to_degrees();
    if angle_deg < 0.1 {
        return Err(UshapeError::AxisAlongBeam { angle_deg });
    }
    Ok(radius * cos / sin)
}

/// Equation 13 solved for the tip: `p_T(E) = R_Eᵀ (C_B − p_E)`, the crossing `C_B`
/// expressed in the flange frame of `flange` (the pose at the moment the tip clears).
pub fn tip_eq13(flange: &Pose, crossing_b: &Vec3) -> Vec3 {
    flange.inverse().transform_point(crossing_b)
}

fn check_radius(radius: f64) -> Result<(), UshapeError> {
    if radius.is_finite() && radius > 0.0 {
        Ok(())
    } else {
        Err(UshapeError::BadRadius { radius })
    }
}

fn check(v: &Vec3, what: impl FnOnce() -> String) -> Result<(), UshapeError> {
    if v.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(UshapeError::NotFinite { what: what() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rot_from_euler_zyx_deg;
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const ROD_R: f64 = 4.0;

    /// Beams through `cross` in the horizontal plane, at ±`half_angle` from x. The flange
    /// carries a vertical rod whose axis is at `axis_offset` from the flange (xy).
    /// The flange circles `centre` with radius `path_r`; edges are found by sampling
    /// finely and sorted by time; `sigma` is robot noise per axis.
    fn simulate_loop(
        cross: Vec3,
        centre: Vec3,
        path_r: f64,
        axis_offset: Vec3,
        sigma: f64,
        seed: u64,
        start_deg: f64,
    ) -> Vec<LoopEdge> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma.max(1e-300)).unwrap();
        let dirs = [
            Vec3::new(1.0, 0.3, 0.0).normalize(),
            Vec3::new(-0.4, 1.0, 0.0).normalize(),
        ];
        let blocked = |flange: &Vec3, b: usize| {
            let axis = flange + axis_offset;
            let d = axis - cross;
            let perp = d - dirs[b] * d.dot(&dirs[b]);
            Vec3::new(perp.x, perp.y, 0.0).norm() < ROD_R
        };
        let n = 20_000;
        let at = |k: usize| {
            let t = (start_deg + 360.0 * k as f64 / n as f64).to_radians();
            centre + Vec3::new(path_r * t.cos(), path_r * t.sin(), 0.0)
        };
        let mut edges = Vec::new();
        let mut prev = [blocked(&at(0), 0), blocked(&at(0), 1)];
        for k in 1..=n {
            let p = at(k);
            for (b, was) in prev.iter_mut().enumerate() {
                let now = blocked(&p, b);
                if now != *was {
                    let jitter = Vec3::new(
                        noise.sample(&mut rng),
                        noise.sample(&mut rng),
                        noise.sample(&mut rng),
                    );
                    edges.push(LoopEdge {
                        beam: b as u8,
                        blocked: now,
                        flange: p + jitter * (sigma > 0.0) as u8 as f64,
                    });
                    *was = now;
                }
            }
        }
        edges
    }

    #[test]
    fn loop_round_trip() {
        let cross = Vec3::new(600.0, -50.0, 300.0);
        let offset = Vec3::new(2.0, -1.0, -150.0);
        let expect = cross - offset;
        for (seed, start) in [(0, 0.0), (1, 37.0), (2, 200.0)] {
            // Loop centre 5 mm off the crossing, radius 15 mm, robot noise 0.02 mm.
            let edges = simulate_loop(
                cross,
                expect + Vec3::new(3.0, 4.0, 0.0),
                15.0,
                offset,
                0.02,
                seed,
                start,
            );
            let r = solve_loop(&edges).unwrap();
            let err = (r.crossing_flange - expect).norm();
            // Tolerance 0.05 mm (robot 0.02 mm on each of 8 edges, ~1.5 mm sampling step).
            assert!(err < 0.05, "start {start}: {err}");
            assert!(r.offset_mm < 0.1);
            assert!(
                (r.beam_angle_deg - 84.83).abs() < 0.1,
                "{}",
                r.beam_angle_deg
            );
        }
    }

    #[test]
    fn offset_of_skew_beams_from_lifted_midpoints() {
        let m = [
            [Vec3::new(0.0, 0.0, 10.0), Vec3::new(20.0, 0.0, 10.0)],
            [Vec3::new(5.0, -10.0, 10.04), Vec3::new(5.0, 10.0, 10.04)],
        ];
        let r = beams_from_midpoints(&m).unwrap();
        assert!((r.offset_mm - 0.04).abs() < 1e-9);
        assert!((r.crossing_flange - Vec3::new(5.0, 0.0, 10.02)).norm() < 1e-9);
    }

    #[test]
    fn refuses_bad_loops() {
        let cross = Vec3::new(0.0, 0.0, 0.0);
        let edges = simulate_loop(cross, cross, 15.0, Vec3::zeros(), 0.0, 0, 10.0);
        assert_eq!(edges.len(), 8);
        assert!(matches!(
            solve_loop(&edges[..7]),
            Err(UshapeError::EdgeCount { found: 7 })
        ));
        let mut bad = edges.clone();
        bad[0].beam = 2;
        assert!(matches!(
            solve_loop(&bad),
            Err(UshapeError::UnknownBeam { index: 0, beam: 2 })
        ));
        let mut bad = edges.clone();
        bad[0].blocked = !bad[0].blocked;
        assert!(matches!(
            solve_loop(&bad),
            Err(UshapeError::EdgePattern { .. })
        ));
        let mut bad = edges.clone();
        bad[3].flange.y = f64::NAN;
        assert!(matches!(
            solve_loop(&bad),
            Err(UshapeError::NotFinite { .. })
        ));
        let parallel = [
            [Vec3::new(0.0, 0.0, 0.0), Vec3::new(20.0, 0.0, 0.0)],
            [Vec3::new(0.0, 5.0, 0.0), Vec3::new(20.0, 5.5, 0.0)],
        ];
        assert!(matches!(
            beams_from_midpoints(&parallel),
            Err(UshapeError::ParallelBeams { .. })
        ));
        let same = [
            [Vec3::zeros(), Vec3::new(0.5, 0.0, 0.0)],
            [Vec3::zeros(), Vec3::y() * 10.0],
        ];
        assert!(matches!(
            beams_from_midpoints(&same),
            Err(UshapeError::MidpointsCoincide { beam: 0, .. })
        ));
    }

    #[test]
    fn rod_axis_from_two_heights() {
        let cross = Vec3::new(100.0, 0.0, 0.0);
        // A rod tilted 5° about x: lifting the flange 20 mm along the rod.
        let axis = rot_from_euler_zyx_deg(0.0, 0.0, 5.0) * Vec3::z();
        let c1 = cross + Vec3::new(1.0, 2.0, 150.0);
        let c2 = c1 + axis * 20.0;
        let a = rod_axis(&c1, &c2).unwrap();
        assert!((a - axis).norm() < 1e-12);
        assert!(matches!(
            rod_axis(&c1, &c1),
            Err(UshapeError::CrossingsCoincide { .. })
        ));
    }

    /// Brute force: is any point of the beam line inside the flat-ended rod?
    fn beam_hits_rod(axis: &Vec3, beam: &Vec3, r: f64, s: f64) -> bool {
        (-20_000..=20_000).any(|k| {
            let p = beam * (k as f64 * 0.001);
            let axial = p.dot(axis);
            let radial = (p - axis * axial).norm();
            axial >= s && radial < r
        })
    }

    #[test]
    fn exact_recovery_matches_brute_force_and_eq12_is_small_tilt() {
        let beam = Vec3::x();
        for phi_deg in [90.0f64, 80.0, 70.0, 60.0] {
            let phi = phi_deg.to_radians();
            let axis = Vec3::new(phi.cos(), 0.0, phi.sin());
            let s = recovery_exact(&axis, &beam, ROD_R).unwrap();
            assert!((s - ROD_R / phi.tan()).abs() < 1e-12);
            assert!(beam_hits_rod(&axis, &beam, ROD_R, s - 0.01), "φ {phi_deg}");
            assert!(!beam_hits_rod(&axis, &beam, ROD_R, s + 0.01), "φ {phi_deg}");
            let eq12 = recovery_eq12(phi_deg, ROD_R).unwrap();
            assert!((eq12 - s * phi.sin()).abs() < 1e-12);
        }
        assert!(recovery_exact(&Vec3::x(), &Vec3::x(), ROD_R).is_err());
        assert!(recovery_exact(&Vec3::z(), &Vec3::x(), 0.0).is_err());
        assert!(recovery_eq12(f64::NAN, 1.0).is_err());
    }

    #[test]
    fn beam_directions_from_tilted_loops_that_are_turned() {
        // Beams inclined 0.8° and −0.5°; four loops tilted 25° four ways, each turned
        // by its own timing angle about the normal (both beams alike).
        let beams = [
            rot_from_euler_zyx_deg(45.0, 0.8, 0.0) * Vec3::x(),
            rot_from_euler_zyx_deg(-45.0, -0.5, 0.0) * Vec3::x(),
        ];
        let seen = |a: &Vec3, b: &Vec3, turn: f64| {
            let l = b - a * (b.z / a.z);
            rot_from_euler_zyx_deg(turn, 0.0, 0.0) * l
        };
        let flat = beams.map(|b| seen(&Vec3::z(), &b, 0.0));
        let turns = [0.3, -0.2, 0.5, 0.1];
        let views: Vec<TiltedView> = (0..4)
            .map(|k| {
                let axis = rot_from_euler_zyx_deg(90.0 * k as f64, 25.0, 0.0) * Vec3::z();
                TiltedView {
                    axis,
                    lines: beams.map(|b| seen(&axis, &b, turns[k])),
                }
            })
            .collect();
        let (dirs, found) = beam_dirs_from_tilted_loops(&Vec3::z(), &flat, &views).unwrap();
        for (d, b) in dirs.iter().zip(beams) {
            // Linearised in the inclination: within 1e-4 rad at 0.8°.
            assert!(d.angle(&b) < 1e-4, "{d:?} vs {b:?}");
            assert!(d.angle(&(b - Vec3::z() * b.z)) > 0.004, "not flattened");
        }
        for (t, want) in found.iter().zip(turns) {
            assert!((t - want.to_radians()).abs() < 1e-4, "{t} vs {want}");
        }
        // One tilt cannot separate the inclinations from its turn.
        assert!(matches!(
            beam_dirs_from_tilted_loops(&Vec3::z(), &flat, &views[..1]),
            Err(UshapeError::AxesTooClose { views: 1, .. })
        ));
        // Two tilts along one beam, both ways: only that beam's direction is seen.
        let along: Vec<TiltedView> = [45.0, 225.0]
            .iter()
            .map(|yaw| {
                let axis = rot_from_euler_zyx_deg(*yaw, 25.0, 0.0) * Vec3::z();
                TiltedView {
                    axis,
                    lines: beams.map(|b| seen(&axis, &b, 0.0)),
                }
            })
            .collect();
        assert!(matches!(
            beam_dirs_from_tilted_loops(&Vec3::z(), &flat, &along),
            Err(UshapeError::TiltAlongBeam { .. })
        ));
        let mut bad = views.clone();
        bad[2].lines[1].x = f64::NAN;
        assert!(matches!(
            beam_dirs_from_tilted_loops(&Vec3::z(), &flat, &bad),
            Err(UshapeError::NotFinite { .. })
        ));
    }

    #[test]
    fn tip_by_equation_13() {
        let flange = Pose::new(
            Vec3::new(500.0, 20.0, 600.0),
            rot_from_euler_zyx_deg(10.0, 175.0, -3.0),
        );
        let tip_e = Vec3::new(1.0, -2.0, 180.0);
        let crossing = flange.transform_point(&tip_e);
        assert!((tip_eq13(&flange, &crossing) - tip_e).norm() < 1e-9);
    }

    proptest! {
        #[test]
        fn no_panic_on_finite_input(v in proptest::collection::vec(-1e4..1e4f64, 24), bits in any::<u16>()) {
            let edges: Vec<LoopEdge> = v.chunks_exact(3).enumerate().map(|(i, c)| LoopEdge {
                beam: ((bits >> i) & 1) as u8,
                blocked: (bits >> (i + 8)) & 1 == 1,
                flange: Vec3::new(c[0], c[1], c[2]),
            }).collect();
            if let Ok(r) = solve_loop(&edges) {
                prop_assert!(r.crossing_flange.iter().all(|x| x.is_finite()));
            }
            let _ = recovery_exact(&Vec3::new(v[0], v[1], v[2]), &Vec3::new(v[3], v[4], v[5]), v[6]);
            let vec = |i: usize| Vec3::new(v[i], v[i + 1], v[i + 2]);
            let views = [
                TiltedView { axis: vec(6), lines: [vec(9), vec(12)] },
                TiltedView { axis: vec(15), lines: [vec(18), vec(21)] },
            ];
            if let Ok((dirs, turns)) = beam_dirs_from_tilted_loops(&vec(0), &[vec(3), vec(9)], &views) {
                prop_assert!(dirs.iter().all(|d| (d.norm() - 1.0).abs() < 1e-9));
                prop_assert!(turns.iter().all(|t| t.is_finite()));
            }
        }

        #[test]
        fn nan_is_an_error(i in 0usize..8, axis in 0usize..3) {
            let mut edges = simulate_loop(Vec3::zeros(), Vec3::zeros(), 15.0, Vec3::zeros(), 0.0, 0, 10.0);
            edges[i].flange[axis] = f64::NAN;
            let refused = matches!(solve_loop(&edges), Err(UshapeError::NotFinite { .. }));
            prop_assert!(refused);
        }
    }
}
