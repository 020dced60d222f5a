//! `cellcal solve circle|edge|laser-beam|three-plane|blisk|beams`: the geometric solvers
//! on recorded CSV data. Reads the file, calls the pure solver, prints one JSON object
//! on stdout. Bad data is exit 65 with one line naming the line or field; bad usage 64.
//! No solving happens here. The formats are documented in `docs/cli.md`.

use super::{print_json, read_csv, CliError, CsvRow};
use crate::geometry::{abb_from_rot, rot_from_abb, Pose, Rot, Vec3};
use crate::solve::{blisk, circle, edge, laser_beam, three_plane, ushape};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// `cellcal solve circle`.
#[derive(Debug, clap::Args)]
pub struct CircleArgs {
    /// CSV with header `x,y,z` (mm): 3 points for the exact circle, more for least squares.
    #[arg(long)]
    pub input: PathBuf,
}

/// `cellcal solve edge`.
#[derive(Debug, clap::Args)]
pub struct EdgeArgs {
    /// CSV with header `s,reading` (mm); an empty reading or `nan` is no reading.
    #[arg(long)]
    pub input: PathBuf,
    /// Drop readings above this (mm), e.g. 85 for the table beside the blisk.
    #[arg(long)]
    pub threshold: Option<f64>,
}

/// `cellcal solve laser-beam`.
#[derive(Debug, clap::Args)]
pub struct LaserBeamArgs {
    /// CSV with header `station,x,y,z,q1,q2,q3,q4,reading`: one row per edge hit (flange
    /// pose in B and the reading), at least 3 rows per station.
    #[arg(long)]
    pub input: PathBuf,
    /// Nominal stand-off reading (mm) for the tooldata origin.
    #[arg(long, default_value_t = 85.0)]
    pub standoff: f64,
}

/// `cellcal solve three-plane`.
#[derive(Debug, clap::Args)]
pub struct ThreePlaneArgs {
    /// CSV with header `face,nx,ny,nz,mx,my,mz`: face 0, 1 or 2; the nominal (CAD) point
    /// and the measured point, both in B (mm).
    #[arg(long)]
    pub input: PathBuf,
    /// The nominal work-object frame in B: `x,y,z,q1,q2,q3,q4`.
    #[arg(long, allow_hyphen_values = true)]
    pub frame: String,
}

/// `cellcal solve blisk`.
#[derive(Debug, clap::Args)]
pub struct BliskArgs {
    /// CSV with header `x,y,z`: the inner-edge points in B (mm), at least 3.
    #[arg(long)]
    pub input: PathBuf,
    /// The nominal blisk frame in B: `x,y,z,q1,q2,q3,q4`.
    #[arg(long, allow_hyphen_values = true)]
    pub frame: String,
    /// The nominal inner radius (mm), to be checked within 1 mm.
    #[arg(long)]
    pub radius: Option<f64>,
}

/// `cellcal solve beams`.
#[derive(Debug, clap::Args)]
pub struct BeamsArgs {
    /// CSV with header `loop,beam,blocked,x,y,z`: loop 1 (and 2, lifted), beam 0 or 1,
    /// blocked 1 / unblocked 0, flange position in B (mm); 8 edges per loop, time order.
    #[arg(long)]
    pub input: PathBuf,
    /// The rod radius (mm): with two loops, prints the recovery for each beam.
    #[arg(long)]
    pub radius: Option<f64>,
    /// The flange pose when the tip cleared, `x,y,z,q1,q2,q3,q4`: prints the tip in E by
    /// equation 13 (needs `--crossing`).
    #[arg(long, allow_hyphen_values = true, requires = "crossing")]
    pub liftoff: Option<String>,
    /// The beams' crossing in B, `x,y,z` (from the U-tool's calibration).
    #[arg(long, allow_hyphen_values = true, requires = "liftoff")]
    pub crossing: Option<String>,
    /// 1σ per axis of `--crossing`, mm (for `tip_sigma_mm`).
    #[arg(long, default_value_t = 0.0)]
    pub crossing_sigma_mm: f64,
    /// A-priori 1σ per axis of the flange position at each edge and at lift-off, mm.
    #[arg(long, default_value_t = ushape::UshapeConfig::default().edge_sigma_mm)]
    pub edge_sigma_mm: f64,
}

/// Runs `solve circle`.
pub fn run_circle(args: &CircleArgs) -> Result<(), CliError> {
    let (file, rows) = read(&args.input, &["x", "y", "z"], false)?;
    let points = points_of(&rows, &["x", "y", "z"], &file)?;
    let c = circle::fit_circle(&points).map_err(|e| data(&file, e))?;
    print_json(&circle_json(&c));
    Ok(())
}

/// Runs `solve edge`.
pub fn run_edge(args: &EdgeArgs) -> Result<(), CliError> {
    if args.threshold.is_some_and(|t| !t.is_finite()) {
        return Err(CliError::Usage(
            "--threshold must be a finite number".into(),
        ));
    }
    const H: &[&str] = &["s", "reading"];
    let (file, rows) = read(&args.input, H, true)?;
    let s = rows
        .iter()
        .map(|r| r.require(0, H, &file))
        .collect::<Result<Vec<_>, _>>()?;
    let reading: Vec<Option<f64>> = rows.iter().map(|r| r.cells[1]).collect();
    let cfg = edge::EdgeConfig {
        max_reading_mm: args.threshold,
        ..edge::EdgeConfig::default()
    };
    let e = edge::detect_edge(&s, &reading, &cfg).map_err(|e| edge_error(&file, &rows, e))?;
    let line = |i: usize| rows.get(i).map(|r| r.line);
    print_json(&json!({
        "edge_s": e.edge_s,
        "edge_reading": e.edge_reading,
        "sigma_s": e.sigma_s,
        "slopes": e.slopes,
        "rms_mm": e.rms_mm,
        "n_fit": e.n_fit,
        "run_lines": [line(e.run.0), line(e.run.1)],
        "n_valid": e.n_valid,
    }));
    Ok(())
}

/// Runs `solve laser-beam`.
pub fn run_laser_beam(args: &LaserBeamArgs) -> Result<(), CliError> {
    const H: &[&str] = &["station", "x", "y", "z", "q1", "q2", "q3", "q4", "reading"];
    let (file, rows) = read(&args.input, H, false)?;
    let mut by_station: BTreeMap<i64, Vec<&CsvRow>> = BTreeMap::new();
    for row in &rows {
        let id = row.require(0, H, &file)?;
        if id.fract() != 0.0 {
            return Err(CliError::Data(format!(
                "{file}:{}: column 'station' must be an integer, found {id}",
                row.line
            )));
        }
        by_station.entry(id as i64).or_default().push(row);
    }
    let mut stations = Vec::new();
    let mut circles = Vec::new();
    for (id, group) in &by_station {
        let (station, c) = station_from_rows(*id, group, &file)?;
        stations.push(station);
        circles.push(
            json!({"station": id, "rms_mm": c.rms_mm, "radius": c.radius, "n_points": c.n_points}),
        );
    }
    let cfg = laser_beam::LaserBeamConfig {
        standoff_mm: args.standoff,
        ..laser_beam::LaserBeamConfig::default()
    };
    let tool = laser_beam::solve_laser_tool(&stations, &cfg).map_err(|e| data(&file, e))?;
    let tframe = tool.tooldata_pose(args.standoff);
    print_json(&json!({
        "origin_e": v3(&tool.origin_e),
        "dir_e": v3(&tool.dir_e),
        "standoff_mm": tool.standoff_mm,
        "tframe": pose_json(&tframe),
        "origin_sigma_mm": tool.origin_sigma_mm,
        "dir_sigma_deg": tool.dir_sigma_deg,
        "scale_error": tool.scale_error,
        "centre_b": v3(&tool.centre_b),
        "station_error_mm": tool.station_error_mm,
        "mean_error_mm": tool.mean_error_mm,
        "max_error_mm": tool.max_error_mm,
        "station_circles": circles,
    }));
    Ok(())
}

/// Runs `solve three-plane`.
pub fn run_three_plane(args: &ThreePlaneArgs) -> Result<(), CliError> {
    const H: &[&str] = &["face", "nx", "ny", "nz", "mx", "my", "mz"];
    let nominal_frame = parse_pose(&args.frame, "--frame")?;
    let (file, rows) = read(&args.input, H, false)?;
    let mut measured: [Vec<Vec3>; 3] = Default::default();
    let mut nominal: [Vec<Vec3>; 3] = Default::default();
    for row in &rows {
        let face = row.require(0, H, &file)?;
        let idx = integer_in(face, &[0, 1, 2], "face", row.line, &file)? as usize;
        let c = |i: usize| row.require(i, H, &file);
        nominal[idx].push(Vec3::new(c(1)?, c(2)?, c(3)?));
        measured[idx].push(Vec3::new(c(4)?, c(5)?, c(6)?));
    }
    let input = three_plane::ThreePlaneInput {
        measured,
        nominal,
        nominal_frame,
    };
    let r = three_plane::solve(&input, &three_plane::ThreePlaneConfig::default())
        .map_err(|e| data(&file, e))?;
    print_json(&json!({
        "frame": pose_json(&r.frame),
        "correction": pose_json(&r.correction),
        "corner": v3(&r.corner),
        "nominal_corner": v3(&r.nominal_corner),
        "plane_rms_mm": r.plane_rms_mm,
        "plane_max_mm": r.plane_max_mm,
        "face_angles_deg": r.face_angles_deg,
        "face_angle_errors_deg": r.face_angle_errors_deg,
        "normal_misfit_deg": r.normal_misfit_deg,
        "corner_sigma_mm": r.corner_sigma_mm,
        "origin_sigma_mm": r.origin_sigma_mm,
        "angle_sigma_deg": r.angle_sigma_deg,
    }));
    Ok(())
}

/// Runs `solve blisk`.
pub fn run_blisk(args: &BliskArgs) -> Result<(), CliError> {
    let nominal = parse_pose(&args.frame, "--frame")?;
    if args.radius.is_some_and(|r| !(r.is_finite() && r > 0.0)) {
        return Err(CliError::Usage("--radius must be a positive number".into()));
    }
    let (file, rows) = read(&args.input, &["x", "y", "z"], false)?;
    let points = points_of(&rows, &["x", "y", "z"], &file)?;
    let cfg = blisk::BliskConfig {
        nominal_radius_mm: args.radius,
        ..blisk::BliskConfig::default()
    };
    let r = blisk::solve(&points, &nominal, &cfg).map_err(|e| data(&file, e))?;
    print_json(&json!({
        "frame": pose_json(&r.frame),
        "circle": circle_json(&r.circle),
        "tilt_deg": r.tilt_deg,
        "offset_mm": r.offset_mm,
        "center_sigma_mm": r.center_sigma_mm,
    }));
    Ok(())
}

/// Runs `solve beams`.
pub fn run_beams(args: &BeamsArgs) -> Result<(), CliError> {
    const H: &[&str] = &["loop", "beam", "blocked", "x", "y", "z"];
    if args.radius.is_some_and(|r| !(r.is_finite() && r > 0.0)) {
        return Err(CliError::Usage("--radius must be a positive number".into()));
    }
    for (name, v) in [
        ("--crossing-sigma-mm", args.crossing_sigma_mm),
        ("--edge-sigma-mm", args.edge_sigma_mm),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(CliError::Usage(format!(
                "{name} {v}: must be finite and >= 0"
            )));
        }
    }
    let cfg = ushape::UshapeConfig {
        edge_sigma_mm: args.edge_sigma_mm,
        ..ushape::UshapeConfig::default()
    };
    let tip_inputs = match (&args.liftoff, &args.crossing) {
        (Some(l), Some(c)) => Some((parse_pose(l, "--liftoff")?, parse_vec3(c, "--crossing")?)),
        _ => None,
    };
    let (file, rows) = read(&args.input, H, false)?;
    let mut loops: BTreeMap<i64, Vec<ushape::LoopEdge>> = BTreeMap::new();
    for row in &rows {
        let c = |i: usize| row.require(i, H, &file);
        let id = integer_in(c(0)?, &[1, 2], "loop", row.line, &file)?;
        let beam = integer_in(c(1)?, &[0, 1], "beam", row.line, &file)? as u8;
        let blocked = integer_in(c(2)?, &[0, 1], "blocked", row.line, &file)? == 1;
        loops.entry(id).or_default().push(ushape::LoopEdge {
            beam,
            blocked,
            flange: Vec3::new(c(3)?, c(4)?, c(5)?),
        });
    }
    let mut results = Vec::new();
    for (id, edges) in &loops {
        let r = ushape::solve_loop_with(edges, &cfg)
            .map_err(|e| CliError::Data(format!("{file}: loop {id}: {e}")))?;
        results.push((*id, r));
    }
    if results.is_empty() {
        return Err(CliError::Data(format!("{file}: no edges")));
    }
    let mut out = json!({
        "loops": results.iter().map(|(id, r)| json!({
            "loop": id,
            "crossing_flange": v3(&r.crossing_flange),
            "crossing_sigma_mm": v3(&r.crossing_sigma_mm),
            "offset_mm": r.offset_mm,
            "beam_angle_deg": r.beam_angle_deg,
            "beam_dirs": [v3(&r.beam_dirs[0]), v3(&r.beam_dirs[1])],
            "midpoints": r.midpoints.iter().map(|m| [v3(&m[0]), v3(&m[1])]).collect::<Vec<_>>(),
            "chords_mm": r.chords_mm,
        })).collect::<Vec<_>>(),
    });
    if let [(_, first), (_, second)] = results.as_slice() {
        let rod = ushape::rod_axis(first, second, &cfg).map_err(|e| data(&file, e))?;
        let axis = rod.axis;
        out["rod_axis"] = v3(&axis);
        out["rod_axis_sigma_deg"] = json!(rod.sigma_deg);
        if let Some(radius) = args.radius {
            let mut exact = Vec::new();
            let mut eq12 = Vec::new();
            for dir in &first.beam_dirs {
                let s = ushape::recovery_exact(&axis, dir, radius).map_err(|e| data(&file, e))?;
                let phi = crate::geometry::angle_between_vectors_deg(&axis, dir);
                exact.push(s);
                eq12.push(ushape::recovery_eq12(phi, radius).map_err(|e| data(&file, e))?);
            }
            out["recovery_exact_mm"] = json!(exact);
            out["recovery_eq12_mm"] = json!(eq12);
            out["recovery_mm"] = json!(exact.iter().copied().fold(0.0, f64::max));
        }
    }
    if let Some((flange, crossing)) = tip_inputs {
        let crossing_cov = crate::geometry::Mat3::identity() * args.crossing_sigma_mm.powi(2);
        let tip = ushape::tip_eq13_with_sigma(&flange, &crossing, &crossing_cov, &cfg)
            .map_err(|e| data(&file, e))?;
        out["tip_e"] = v3(&tip.tip_e);
        out["tip_sigma_mm"] = v3(&tip.sigma_mm);
    }
    print_json(&out);
    Ok(())
}

fn read(
    path: &std::path::Path,
    header: &[&str],
    allow_missing: bool,
) -> Result<(String, Vec<CsvRow>), CliError> {
    let rows = read_csv(path, header, allow_missing)?;
    Ok((path.display().to_string(), rows))
}

fn data(file: &str, e: impl std::fmt::Display) -> CliError {
    CliError::Data(format!("{file}: {e}"))
}

/// An edge error, with sample indices turned into the file's line numbers.
fn edge_error(file: &str, rows: &[CsvRow], e: edge::EdgeError) -> CliError {
    use edge::EdgeError as E;
    let line = |i: usize| rows.get(i).map_or(0, |r| r.line);
    match e {
        E::NotMonotonic { index } => CliError::Data(format!(
            "{file}:{}: column 's' must be strictly monotonic (travel order)",
            line(index)
        )),
        other => data(file, other),
    }
}

fn points_of(rows: &[CsvRow], header: &[&str], file: &str) -> Result<Vec<Vec3>, CliError> {
    rows.iter()
        .map(|r| {
            Ok(Vec3::new(
                r.require(0, header, file)?,
                r.require(1, header, file)?,
                r.require(2, header, file)?,
            ))
        })
        .collect()
}

fn integer_in(
    v: f64,
    allowed: &[i64],
    name: &str,
    line: usize,
    file: &str,
) -> Result<i64, CliError> {
    allowed
        .iter()
        .copied()
        .find(|a| *a as f64 == v)
        .ok_or_else(|| {
            CliError::Data(format!(
                "{file}:{line}: column '{name}' must be one of {allowed:?}, found {v}"
            ))
        })
}

/// One station: the circle through its edge-hit flange positions; one orientation and
/// one reading (within the procedure's 0.02 mm) required.
fn station_from_rows(
    id: i64,
    rows: &[&CsvRow],
    file: &str,
) -> Result<(laser_beam::Station, circle::Circle3), CliError> {
    const H: &[&str] = &["station", "x", "y", "z", "q1", "q2", "q3", "q4", "reading"];
    let mut positions = Vec::new();
    let mut readings = Vec::new();
    let mut first_rot: Option<Rot> = None;
    for row in rows {
        let c = |i: usize| row.require(i, H, file);
        positions.push(Vec3::new(c(1)?, c(2)?, c(3)?));
        let rot = rot_from_abb([c(4)?, c(5)?, c(6)?, c(7)?])
            .map_err(|e| CliError::Data(format!("{file}:{}: {e}", row.line)))?;
        match first_rot {
            None => first_rot = Some(rot),
            Some(r0) if crate::geometry::angle_between_deg(&r0, &rot) > 0.05 => {
                return Err(CliError::Data(format!(
                    "{file}:{}: station {id} changes orientation (all its rows must share one)",
                    row.line
                )))
            }
            Some(_) => {}
        }
        readings.push(c(8)?);
    }
    let lo = readings.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = readings.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if hi - lo > 0.1 {
        return Err(CliError::Data(format!(
            "{file}: station {id}: readings spread over {:.3} mm (must agree within 0.1 mm)",
            hi - lo
        )));
    }
    let circle = circle::fit_circle(&positions)
        .map_err(|e| CliError::Data(format!("{file}: station {id}: {e}")))?;
    let station = laser_beam::Station {
        rot: first_rot.unwrap_or_else(Rot::identity),
        centre_flange: circle.center,
        reading_mm: readings.iter().sum::<f64>() / readings.len() as f64,
    };
    Ok((station, circle))
}

fn parse_numbers(text: &str, n: usize, flag: &str) -> Result<Vec<f64>, CliError> {
    let vals: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| {
            CliError::Usage(format!(
                "{flag}: expected {n} comma-separated numbers, got '{text}'"
            ))
        })?;
    if vals.len() != n || !vals.iter().all(|v| v.is_finite()) {
        return Err(CliError::Usage(format!(
            "{flag}: expected {n} comma-separated finite numbers, got '{text}'"
        )));
    }
    Ok(vals)
}

fn parse_pose(text: &str, flag: &str) -> Result<Pose, CliError> {
    let v = parse_numbers(text, 7, flag)?;
    Pose::from_abb([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]])
        .map_err(|e| CliError::Usage(format!("{flag}: {e}")))
}

fn parse_vec3(text: &str, flag: &str) -> Result<Vec3, CliError> {
    let v = parse_numbers(text, 3, flag)?;
    Ok(Vec3::new(v[0], v[1], v[2]))
}

fn v3(v: &Vec3) -> Value {
    json!([v.x, v.y, v.z])
}

fn pose_json(p: &Pose) -> Value {
    json!({"trans": v3(&p.trans), "rot": abb_from_rot(&p.rot)})
}

fn circle_json(c: &circle::Circle3) -> Value {
    json!({
        "center": v3(&c.center),
        "normal": v3(&c.normal),
        "radius": c.radius,
        "rms_mm": c.rms_mm,
        "max_residual_mm": c.max_residual_mm,
        "n_points": c.n_points,
        "center_dilution": c.center_dilution,
        "center_sigma_mm": c.center_sigma_mm,
        "radius_sigma_mm": c.radius_sigma_mm,
        "normal_sigma_deg": c.normal_sigma_deg,
    })
}
