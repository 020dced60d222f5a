//! The residual constant delay between sensor stamps and the pose stream, from passes in
//! opposite directions: a feature seen at `p₀ + v·δ` going forward and `p₀ − v·δ` going
//! back gives `δ`. Pure.

use crate::align::AlignError;
use crate::geometry::Vec3;
use serde::{Deserialize, Serialize};

/// One sighting of a physical feature during a pass: where the interpolated flange (or
/// tool point) was at the sensor's stamp, and how fast it was moving then.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassObservation {
    /// Position at the event's stamp, mm.
    pub position: Vec3,
    /// Velocity at that instant, mm/s.
    pub velocity: Vec3,
}

/// A residual delay estimate with its quality.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DelayEstimate {
    /// Sensor stamps are late by this much relative to the poses, ns (positive: the
    /// reconstructed positions lie ahead along the motion).
    pub delay_ns: i64,
    /// One-sigma uncertainty, ns (from the residual scatter; infinite with one pair).
    pub sigma_ns: f64,
    /// RMS of the pair residuals after removing the delay, mm.
    pub rms_residual_mm: f64,
    /// Pairs used.
    pub pairs: usize,
}

/// Smallest `Σ|v_f − v_b|²` (mm²/s²) that can determine a delay: 1 mm/s of opposing
/// speed.
const MIN_SPEED_CONTRAST: f64 = 1.0;

/// Estimates the delay `δ` from paired sightings: `forward[i]` and `backward[i]` are the
/// same feature. Least squares on `p_f − p_b = (v_f − v_b)·δ`.
pub fn estimate_residual_delay(
    forward: &[PassObservation],
    backward: &[PassObservation],
) -> Result<DelayEstimate, AlignError> {
    if forward.len() != backward.len() {
        return Err(AlignError::PassMismatch {
            forward: forward.len(),
            backward: backward.len(),
        });
    }
    if forward.is_empty() {
        return Err(AlignError::NoPairs);
    }
    let mut num = 0.0;
    let mut den = 0.0;
    for (i, (f, b)) in forward.iter().zip(backward).enumerate() {
        let finite = [f.position, f.velocity, b.position, b.velocity]
            .iter()
            .all(|v| v.iter().all(|c| c.is_finite()));
        if !finite {
            return Err(AlignError::NotFinite {
                what: "pass observation",
                index: i,
            });
        }
        let dv = f.velocity - b.velocity;
        num += dv.dot(&(f.position - b.position));
        den += dv.norm_squared();
    }
    if den < MIN_SPEED_CONTRAST * forward.len() as f64 {
        return Err(AlignError::DelayUnobservable {
            speed_contrast_mm_s: (den / forward.len() as f64).sqrt(),
        });
    }
    let delta_s = num / den;
    let sse: f64 = forward
        .iter()
        .zip(backward)
        .map(|(f, b)| {
            ((f.position - b.position) - (f.velocity - b.velocity) * delta_s).norm_squared()
        })
        .sum();
    let n = forward.len();
    let dof = (3 * n).saturating_sub(1);
    let sigma_s = if dof > 0 && n > 1 {
        (sse / dof as f64).sqrt() / den.sqrt()
    } else {
        f64::INFINITY
    };
    Ok(DelayEstimate {
        delay_ns: (delta_s * 1e9).round() as i64,
        sigma_ns: sigma_s * 1e9,
        rms_residual_mm: (sse / n as f64).sqrt(),
        pairs: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// A circle of beam crossings run clockwise then counter-clockwise at `speed`, seen
    /// `delay_s` late with `noise_mm` position noise.
    fn passes(
        delay_s: f64,
        speed: f64,
        noise_mm: f64,
    ) -> (Vec<PassObservation>, Vec<PassObservation>) {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let noise = Normal::new(0.0, noise_mm).unwrap();
        let r = 20.0;
        let mut f = Vec::new();
        let mut b = Vec::new();
        for k in 0..8 {
            let phi = k as f64 * std::f64::consts::FRAC_PI_4;
            let p0 = Vec3::new(r * phi.cos(), r * phi.sin(), 0.0);
            let tangent = Vec3::new(-phi.sin(), phi.cos(), 0.0);
            for (dir, out) in [(1.0, &mut f), (-1.0, &mut b)] {
                let v = tangent * (dir * speed);
                // Seen late: the position has moved on by v·δ (along the chord, to first order).
                let jitter = Vec3::new(noise.sample(&mut rng), noise.sample(&mut rng), 0.0);
                out.push(PassObservation {
                    position: p0 + v * delay_s + jitter,
                    velocity: v,
                });
            }
        }
        (f, b)
    }

    #[test]
    fn recovers_a_known_delay_with_uncertainty() {
        let (f, b) = passes(0.002, 400.0, 0.01);
        let e = estimate_residual_delay(&f, &b).unwrap();
        // σ ≈ 10 µm / (√2·2·400 mm/s·√8) ≈ 3 µs.
        assert!((e.delay_ns - 2_000_000).abs() < 15_000, "{e:?}");
        assert!(e.sigma_ns > 500.0 && e.sigma_ns < 10_000.0, "{e:?}");
        assert!((e.delay_ns as f64 - 2e6).abs() < 5.0 * e.sigma_ns);
        assert_eq!(e.pairs, 8);
    }

    #[test]
    fn same_direction_passes_are_refused() {
        let (f, _) = passes(0.002, 400.0, 0.0);
        let err = estimate_residual_delay(&f, &f).unwrap_err();
        assert!(matches!(err, AlignError::DelayUnobservable { .. }), "{err}");
    }

    #[test]
    fn bad_input_is_refused() {
        let (f, b) = passes(0.0, 100.0, 0.0);
        assert!(matches!(
            estimate_residual_delay(&f, &b[..3]),
            Err(AlignError::PassMismatch { .. })
        ));
        assert!(matches!(
            estimate_residual_delay(&[], &[]),
            Err(AlignError::NoPairs)
        ));
        let mut g = f.clone();
        g[2].position.x = f64::NAN;
        assert!(matches!(
            estimate_residual_delay(&g, &b),
            Err(AlignError::NotFinite { index: 2, .. })
        ));
    }
}
