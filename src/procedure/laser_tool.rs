//! `laser-tool` (4.3.1): the laser beam in the flange frame, from scans across the inner
//! edge of a bevelled cylinder.
//!
//! Each `END SCAN` finds the inner edge in the scan's profile by the two-line least
//! squares of 4.3.1.3 ([`crate::solve::edge`]) and answers the flange position there;
//! `END STATION` fits the circle through its three edge positions
//! ([`crate::solve::circle`]); `FINISH` hands the stations to
//! [`crate::solve::laser_beam::solve_laser_tool`]: the beam direction from the stations of
//! one orientation at two heights (`c₁ − c₂ = −(L₁ − L₂) R d`, with its scale check) and
//! the tool point from the four-point solve over all stations, each centre moved to the
//! stand-off reading.
//!
//! Pure state machine: the data arrive in each call's [`Ctx`].

use super::common::{jv, not_enough, out_of_order, refused, scan_edge, Ctx, Outcome, Procedure};
use super::config::ProcedureConfig;
use crate::geometry::{angle_between_deg, rot_with_z_along, Pose, Rot, Vec3};
use crate::protocol::reply::{figure, ErrorReply};
use crate::protocol::request::{Nominal, Step};
use crate::rapid::literal::{format_orient, format_pos};
use crate::record::Quality;
use crate::solve::circle::{fit_circle, Circle3};
use crate::solve::laser_beam::{self, LaserBeamConfig};
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// Fewest scans per station (three edge points fix a circle).
pub const MIN_SCANS_PER_STATION: usize = 3;
/// Most scans per station.
pub const MAX_SCANS_PER_STATION: usize = 12;
/// Fewest stations for `FINISH`.
pub const MIN_STATIONS: usize = 5;

#[derive(Debug, Clone)]
struct ScanFix {
    flange: Pose,
    reading: f64,
    rms: [f64; 2],
    slopes: [f64; 2],
    counts: [usize; 2],
    sigma_s: f64,
    invalid: usize,
}

#[derive(Debug, Clone)]
struct Station {
    scans: Vec<ScanFix>,
    circle: Option<Circle3>,
}

impl Station {
    fn rot(&self) -> Option<Rot> {
        self.scans.first().map(|s| s.flange.rot)
    }

    fn reading(&self) -> f64 {
        self.scans.iter().map(|s| s.reading).sum::<f64>() / self.scans.len().max(1) as f64
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Between,
    Station,
    Scan,
}

/// The laser-tool state machine.
#[derive(Debug, Clone)]
pub struct LaserToolRun {
    standoff_mm: f64,
    phase: Phase,
    stations: Vec<Station>,
}

impl LaserToolRun {
    /// A new run with the configured default standoff.
    pub fn new(config: &ProcedureConfig) -> Self {
        Self {
            standoff_mm: config.standoff_mm,
            phase: Phase::Between,
            stations: Vec::new(),
        }
    }

    fn current(&mut self) -> Result<&mut Station, ErrorReply> {
        self.stations
            .last_mut()
            .ok_or_else(|| out_of_order("no station begun"))
    }

    fn end_scan(&mut self, ctx: &Ctx) -> Result<String, ErrorReply> {
        let found = scan_edge(ctx, None)?;
        let (edge, flange) = (found.edge, found.flange);
        let max_tilt = ctx.config.max_station_tilt_deg;
        let station = self.current()?;
        if let Some(rot) = station.rot() {
            let tilt = angle_between_deg(&rot, &flange.rot);
            if tilt > max_tilt {
                return Err(refused(format!(
                    "scan orientation differs from the station's by {tilt:.3} deg"
                )));
            }
        }
        tracing::info!(
            step = "scan",
            s_mm = edge.edge_s,
            sigma_s_mm = edge.sigma_s,
            reading_mm = edge.edge_reading,
            rms_mm = ?edge.rms_mm,
            slopes = ?edge.slopes,
            readings = edge.n_valid,
            "inner edge found"
        );
        station.scans.push(ScanFix {
            flange,
            reading: edge.edge_reading,
            rms: edge.rms_mm,
            slopes: edge.slopes,
            counts: edge.n_fit,
            sigma_s: edge.sigma_s,
            invalid: found.invalid,
        });
        self.phase = Phase::Station;
        Ok(format_pos(&flange.trans))
    }

    fn end_station(&mut self) -> Result<String, ErrorReply> {
        let station = self.current()?;
        if station.scans.len() < MIN_SCANS_PER_STATION {
            return Err(out_of_order(format!(
                "station has {} scans, at least {MIN_SCANS_PER_STATION} needed",
                station.scans.len()
            )));
        }
        let pts: Vec<Vec3> = station.scans.iter().map(|s| s.flange.trans).collect();
        let circle = fit_circle(&pts).map_err(|e| refused(format!("station: {e}; redo it")))?;
        let spread = reading_spread(station);
        tracing::info!(
            step = "station",
            radius_mm = circle.radius,
            reading_mm = station.reading(),
            reading_spread_mm = spread,
            "station centre"
        );
        station.circle = Some(circle);
        self.phase = Phase::Between;
        Ok(format_pos(&circle.center))
    }

    fn solve(&self, config: &ProcedureConfig) -> Result<Outcome, ErrorReply> {
        if self.stations.len() < MIN_STATIONS {
            return Err(not_enough(format!(
                "{} stations, at least {MIN_STATIONS} needed",
                self.stations.len()
            )));
        }
        let mut stations = Vec::new();
        let mut circles = Vec::new();
        for (k, st) in self.stations.iter().enumerate() {
            let (Some(c), Some(rot)) = (st.circle, st.rot()) else {
                return Err(not_enough(format!("station {} is not complete", k + 1)));
            };
            stations.push(laser_beam::Station {
                rot,
                centre_flange: c.center,
                reading_mm: st.reading(),
            });
            circles.push(c);
        }
        let point_sigma = config.laser_sigma_mm.max(config.robot_sigma_mm);
        let centre_sigma = circles
            .iter()
            .map(|c| {
                c.center_sigma_mm
                    .unwrap_or(0.0)
                    .max(c.center_dilution * point_sigma)
            })
            .fold(0.0, f64::max);
        let cfg = LaserBeamConfig {
            standoff_mm: self.standoff_mm,
            same_orientation_deg: config.max_station_tilt_deg,
            min_reading_change_mm: config.min_station_dz_mm,
            centre_sigma_mm: centre_sigma.max(1e-6),
            ..LaserBeamConfig::default()
        };
        let tool = laser_beam::solve_laser_tool(&stations, &cfg)
            .map_err(|e| refused(format!("laser tool: {e}")))?;
        let rot = rot_with_z_along(&tool.dir_e).map_err(refused)?;
        let tcp = tool.point_in_flange(self.standoff_mm);
        let mut literals = BTreeMap::new();
        literals.insert("tframe_trans".into(), format_pos(&tcp));
        literals.insert("tframe_rot".into(), format_orient(&rot));
        literals.insert("standoff".into(), figure(self.standoff_mm));
        let quality = Quality {
            mean_error_mm: tool.mean_error_mm,
            max_error_mm: tool.max_error_mm,
            sigma_mm: tool.origin_sigma_mm,
            sigma_deg: Some(tool.dir_sigma_deg),
            ok: true,
            reasons: vec![],
        };
        tracing::info!(
            step = "finish",
            tcp = ?tcp,
            mean_mm = tool.mean_error_mm,
            max_mm = tool.max_error_mm,
            scale_error = tool.scale_error,
            sigma_deg = tool.dir_sigma_deg,
            sigma_mm = tool.origin_sigma_mm,
            centre_sigma_mm = centre_sigma,
            "laser tool solved"
        );
        Ok(Outcome {
            literals,
            quality,
            diagnostics: json!({
                "beam_dir_e": jv(&tool.dir_e),
                "beam_origin_e": jv(&tool.origin_e),
                "scale_error": tool.scale_error,
                "calibrator_centre_b": jv(&tool.centre_b),
                "station_error_mm": tool.station_error_mm,
                "centre_sigma_mm": centre_sigma,
            }),
        })
    }
}

fn reading_spread(st: &Station) -> f64 {
    let (lo, hi) = st
        .scans
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
            (lo.min(s.reading), hi.max(s.reading))
        });
    if hi >= lo {
        hi - lo
    } else {
        0.0
    }
}

impl Procedure for LaserToolRun {
    fn step_name(&self) -> &'static str {
        match self.phase {
            Phase::Scan => "SCAN",
            Phase::Station => "STATION",
            Phase::Between if self.stations.len() >= MIN_STATIONS => "READY",
            Phase::Between if self.stations.is_empty() => "SETUP",
            Phase::Between => "STATION",
        }
    }

    fn nom(&mut self, nominal: &Nominal) -> Result<(), ErrorReply> {
        match nominal {
            Nominal::Standoff(mm) if self.stations.is_empty() => {
                if mm.is_nan() || *mm <= 0.0 {
                    return Err(ErrorReply::new(405, "standoff must be positive"));
                }
                self.standoff_mm = *mm;
                Ok(())
            }
            Nominal::Standoff(_) => Err(out_of_order("NOM STANDOFF only before station 1")),
            _ => Err(out_of_order("laser-tool takes NOM STANDOFF only")),
        }
    }

    fn begin(&mut self, step: Step, n: Option<u32>) -> Result<(), ErrorReply> {
        match (step, self.phase) {
            (Step::Station, Phase::Between) => {
                let next = self.stations.len() as u32 + 1;
                if n.is_some_and(|k| k != next) {
                    return Err(out_of_order(format!("station {next} is next")));
                }
                self.stations.push(Station {
                    scans: vec![],
                    circle: None,
                });
                self.phase = Phase::Station;
                Ok(())
            }
            (Step::Scan, Phase::Station) => {
                let done = self.stations.last().map_or(0, |s| s.scans.len());
                if done >= MAX_SCANS_PER_STATION {
                    return Err(out_of_order(format!(
                        "station already has {MAX_SCANS_PER_STATION} scans: END STATION"
                    )));
                }
                self.phase = Phase::Scan;
                Ok(())
            }
            (s, p) => Err(out_of_order(format!(
                "BEGIN {} does not fit {}",
                s.name(),
                phase_word(p)
            ))),
        }
    }

    fn end(&mut self, step: Step, ctx: &Ctx) -> Result<String, ErrorReply> {
        match (step, self.phase) {
            (Step::Scan, Phase::Scan) => {
                let r = self.end_scan(ctx);
                if r.is_err() {
                    // The scan is discarded; the station waits for it again.
                    self.phase = Phase::Station;
                }
                r
            }
            (Step::Station, Phase::Station) => self.end_station(),
            (s, p) => Err(out_of_order(format!(
                "END {} does not fit {}",
                s.name(),
                phase_word(p)
            ))),
        }
    }

    fn finish(&mut self, config: &ProcedureConfig) -> Result<Outcome, ErrorReply> {
        if self.phase != Phase::Between {
            return Err(out_of_order("FINISH inside a station"));
        }
        self.solve(config)
    }

    fn diagnostics(&self) -> Value {
        let stations: Vec<Value> = self
            .stations
            .iter()
            .map(|st| {
                json!({
                    "centre": st.circle.map(|c| jv(&c.center)),
                    "radius_mm": st.circle.map(|c| c.radius),
                    "circle_rms_mm": st.circle.map(|c| c.rms_mm),
                    "reading_mm": st.reading(),
                    "reading_spread_mm": reading_spread(st),
                    "scans": st.scans.iter().map(|s| json!({
                        "flange": jv(&s.flange.trans),
                        "reading_mm": s.reading,
                        "edge_rms_mm": s.rms,
                        "slopes": s.slopes,
                        "sigma_s_mm": s.sigma_s,
                        "segments": s.counts,
                        "invalid_readings": s.invalid,
                    })).collect::<Vec<_>>(),
                })
            })
            .collect();
        json!({ "standoff_mm": self.standoff_mm, "stations": stations })
    }
}

fn phase_word(p: Phase) -> &'static str {
    match p {
        Phase::Between => "the wait between stations",
        Phase::Station => "an open station",
        Phase::Scan => "an open scan",
    }
}
