//! The session's flange-pose stream on the daemon clock: `P` samples stamped in the
//! controller's millisecond domain (modulo 10 000 000) are unwrapped, mapped onto
//! [`Nanos`] with an offset tracked from their receipt times, and interpolated at sensor
//! stamps.
//!
//! Pure: receipt times come in as arguments. It keeps a bounded history and never reads a
//! clock. (A thin stand-in for `align::Aligner` with the same calls, `push_sample` and
//! `pose_at`, so the procedures can switch to it without change.)

use crate::geometry::{Pose, Vec3};
use crate::time::{from_ms, Nanos, MS};
use std::collections::VecDeque;
use thiserror::Error;

/// The controller clock wraps at this many milliseconds.
pub const CONTROLLER_WRAP_MS: f64 = 10_000_000.0;

/// Why a pose cannot be given at a stamp.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrackError {
    /// No samples yet.
    #[error("no flange pose samples yet")]
    Empty,
    /// The stamp is before the first or after the last sample kept.
    #[error("stamp {stamp_ms:.1} ms is outside the sampled span {first_ms:.1}..{last_ms:.1} ms")]
    OutOfSpan {
        /// The stamp, ms on the daemon clock.
        stamp_ms: f64,
        /// The first sample, ms.
        first_ms: f64,
        /// The last sample, ms.
        last_ms: f64,
    },
    /// The two samples around the stamp are too far apart to interpolate.
    #[error(
        "pose samples {gap_ms:.1} ms apart around stamp {stamp_ms:.1} ms (limit {limit_ms:.1})"
    )]
    Gap {
        /// The stamp, ms.
        stamp_ms: f64,
        /// The gap, ms.
        gap_ms: f64,
        /// The configured limit, ms.
        limit_ms: f64,
    },
}

/// One sample on the daemon clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Controller time, unwrapped, ns of the controller domain.
    pub ctrl: Nanos,
    /// When it was received, daemon ns.
    pub recv: Nanos,
    /// The flange pose in B.
    pub pose: Pose,
}

/// The pose stream of one session.
#[derive(Debug, Clone)]
pub struct PoseTrack {
    samples: VecDeque<Sample>,
    capacity: usize,
    link_delay: Nanos,
    max_gap: Nanos,
    /// Smallest `recv − ctrl` seen: the offset plus the smallest link delay.
    min_lag: Option<Nanos>,
    wraps: i64,
    last_raw_ms: Option<f64>,
}

impl PoseTrack {
    /// A track keeping at most `capacity` samples, assuming a one-way link delay of
    /// `link_delay_ms` and refusing to interpolate across gaps over `max_gap_ms`.
    pub fn new(capacity: usize, link_delay_ms: f64, max_gap_ms: f64) -> Self {
        Self {
            samples: VecDeque::new(),
            capacity: capacity.max(2),
            link_delay: from_ms(link_delay_ms),
            max_gap: from_ms(max_gap_ms),
            min_lag: None,
            wraps: 0,
            last_raw_ms: None,
        }
    }

    /// Adds a sample: controller time `ctrl_ms` (wrapping), received at `recv`.
    pub fn push_sample(&mut self, ctrl_ms: f64, recv: Nanos, pose: Pose) {
        if let Some(last) = self.last_raw_ms {
            // A jump back by more than half the wrap is the counter wrapping.
            if ctrl_ms + CONTROLLER_WRAP_MS / 2.0 < last {
                self.wraps += 1;
            }
        }
        self.last_raw_ms = Some(ctrl_ms);
        let ctrl = from_ms(ctrl_ms + self.wraps as f64 * CONTROLLER_WRAP_MS);
        if let Some(prev) = self.samples.back() {
            if ctrl <= prev.ctrl {
                return; // a repeated or reordered sample adds nothing
            }
        }
        let lag = recv - ctrl;
        self.min_lag = Some(self.min_lag.map_or(lag, |m| m.min(lag)));
        self.samples.push_back(Sample { ctrl, recv, pose });
        while self.samples.len() > self.capacity {
            self.samples.pop_front();
        }
    }

    /// Controller ns → daemon ns.
    fn to_daemon(&self, ctrl: Nanos) -> Nanos {
        ctrl + self.min_lag.unwrap_or(0) - self.link_delay
    }

    /// A controller time (ms, wrapping) on the daemon clock, unwrapped near the newest
    /// sample.
    pub fn daemon_stamp(&self, ctrl_ms: f64) -> Nanos {
        let mut ms = ctrl_ms + self.wraps as f64 * CONTROLLER_WRAP_MS;
        if let Some(last) = self.last_raw_ms {
            if ctrl_ms + CONTROLLER_WRAP_MS / 2.0 < last {
                ms += CONTROLLER_WRAP_MS;
            } else if ctrl_ms > last + CONTROLLER_WRAP_MS / 2.0 {
                ms -= CONTROLLER_WRAP_MS;
            }
        }
        self.to_daemon(from_ms(ms))
    }

    /// The flange pose at daemon time `stamp`, interpolated (linear position, slerp).
    pub fn pose_at(&self, stamp: Nanos) -> Result<Pose, TrackError> {
        let (Some(first), Some(last)) = (self.samples.front(), self.samples.back()) else {
            return Err(TrackError::Empty);
        };
        let (t0, t1) = (self.to_daemon(first.ctrl), self.to_daemon(last.ctrl));
        if stamp < t0 || stamp > t1 {
            return Err(TrackError::OutOfSpan {
                stamp_ms: stamp as f64 / MS as f64,
                first_ms: t0 as f64 / MS as f64,
                last_ms: t1 as f64 / MS as f64,
            });
        }
        let target = stamp - self.to_daemon(0);
        let i = self.samples.partition_point(|s| s.ctrl < target);
        let Some(b) = self.samples.get(i) else {
            return Ok(last.pose);
        };
        if b.ctrl == target || i == 0 {
            return Ok(b.pose);
        }
        let Some(a) = self.samples.get(i - 1) else {
            return Ok(b.pose);
        };
        let gap = b.ctrl - a.ctrl;
        if gap > self.max_gap {
            return Err(TrackError::Gap {
                stamp_ms: stamp as f64 / MS as f64,
                gap_ms: gap as f64 / MS as f64,
                limit_ms: self.max_gap as f64 / MS as f64,
            });
        }
        let f = (target - a.ctrl) as f64 / gap as f64;
        let trans: Vec3 = a.pose.trans + (b.pose.trans - a.pose.trans) * f;
        let rot = a.pose.rot.slerp(&b.pose.rot, f);
        Ok(Pose::new(trans, rot))
    }

    /// The samples whose daemon time lies in `[from, to]`.
    pub fn samples_between(&self, from: Nanos, to: Nanos) -> Vec<(Nanos, Pose)> {
        self.samples
            .iter()
            .map(|s| (self.to_daemon(s.ctrl), s.pose))
            .filter(|(t, _)| *t >= from && *t <= to)
            .collect()
    }

    /// The newest sample, if any, on the daemon clock.
    pub fn latest(&self) -> Option<(Nanos, Pose)> {
        self.samples
            .back()
            .map(|s| (self.to_daemon(s.ctrl), s.pose))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rot_from_euler_zyx_deg;

    fn pose(x: f64) -> Pose {
        Pose::new(Vec3::new(x, 0.0, 0.0), rot_from_euler_zyx_deg(x, 0.0, 0.0))
    }

    #[test]
    fn interpolates_on_the_daemon_clock() {
        let mut t = PoseTrack::new(100, 7.0, 50.0);
        // Controller clock starts at 5000 ms; the daemon receives each 7 ms later at
        // daemon time 1 s + ctrl.
        for k in 0..10 {
            let ctrl = 5000.0 + 4.0 * k as f64;
            t.push_sample(ctrl, from_ms(1000.0 + 4.0 * k as f64 + 7.0), pose(k as f64));
        }
        let p = t.pose_at(from_ms(1000.0 + 6.0)).unwrap();
        assert!((p.trans.x - 1.5).abs() < 1e-9, "{p:?}");
        assert!(t.pose_at(from_ms(990.0)).is_err());
        assert_eq!(t.daemon_stamp(5002.0), from_ms(1002.0));
    }

    #[test]
    fn unwraps_the_controller_counter() {
        let mut t = PoseTrack::new(100, 0.0, 50.0);
        t.push_sample(9_999_996.0, from_ms(10.0), pose(0.0));
        t.push_sample(0.0, from_ms(14.0), pose(1.0));
        let p = t.pose_at(from_ms(12.0)).unwrap();
        assert!((p.trans.x - 0.5).abs() < 1e-9);
    }

    #[test]
    fn refuses_to_bridge_a_gap() {
        let mut t = PoseTrack::new(100, 0.0, 20.0);
        t.push_sample(0.0, 0, pose(0.0));
        t.push_sample(100.0, from_ms(100.0), pose(1.0));
        assert!(matches!(
            t.pose_at(from_ms(50.0)),
            Err(TrackError::Gap { .. })
        ));
    }
}
