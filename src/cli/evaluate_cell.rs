//! `cellcal evaluate laser-tool|three-plane|blisk|ushape-tool|ushape-object`: the
//! virtual-cell studies. Runs `cellcal simulate` for a procedure over seeds and speeds,
//! with or without latency compensation, and prints each run and the summary (mean and
//! largest error) per speed.

use super::simulate::{simulate, SimulateArgs};
use super::CliError;
use crate::eval::figures::{precision_vs_speed_svg, SpeedRow};
use crate::sim::cell::ProcedureReport;

/// Arguments of the virtual-cell studies.
#[derive(Debug, clap::Args)]
pub struct EvalCellArgs {
    /// First seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of seeds (seed, seed+1, …).
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// U-tool loop speeds, mm/s, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "50,500")]
    pub speeds: Vec<f64>,
    /// Do not tell the daemon the sensor latencies and the link delay.
    #[arg(long)]
    pub no_latency_compensation: bool,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Also run the study with and without latency compensation and write
    /// `<procedure>_precision_vs_speed.svg` into this folder.
    #[arg(long)]
    pub plot: Option<std::path::PathBuf>,
}

type Row = (u64, f64, ProcedureReport);

fn summary(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let max = values.iter().copied().fold(f64::MIN, f64::max);
    (mean, max)
}

/// Runs `procedure` for every seed and speed of `args`.
fn collect_rows(
    procedure: &str,
    args: &EvalCellArgs,
    compensated: bool,
) -> Result<Vec<Row>, CliError> {
    let mut rows = Vec::new();
    for &speed in &args.speeds {
        for seed in args.seed..args.seed + args.seeds {
            let sim = SimulateArgs {
                procedure: procedure.into(),
                seed,
                speed: Some(speed),
                json: true,
                realtime: false,
                no_latency_compensation: !compensated,
            };
            let reports = simulate(&sim, &mut |_| {})?;
            let last = reports
                .into_iter()
                .rev()
                .find(|r| r.name == procedure)
                .ok_or_else(|| CliError::Runtime(format!("{procedure} did not run")))?;
            rows.push((seed, speed, last));
        }
    }
    Ok(rows)
}

/// The error that timing affects: the crossing for the U-tool (its loops), otherwise the
/// calibrated point.
fn timing_error(r: &ProcedureReport) -> Option<f64> {
    r.crossing_error_mm.or(r.position_error_mm)
}

/// One row of the precision-vs-speed plot per speed.
fn speed_rows(speeds: &[f64], rows: &[Row], compensated: bool) -> Vec<SpeedRow> {
    speeds
        .iter()
        .filter_map(|&speed| {
            let errors: Vec<f64> = rows
                .iter()
                .filter(|(_, s, _)| *s == speed)
                .filter_map(|(_, _, r)| timing_error(r))
                .collect();
            let (mean_mm, max_mm) = summary(&errors);
            let min_mm = errors.iter().copied().fold(f64::INFINITY, f64::min);
            (!errors.is_empty()).then_some(SpeedRow {
                speed_mm_s: speed,
                mean_mm,
                min_mm,
                max_mm,
                compensated,
            })
        })
        .collect()
}

/// Runs the other half of the study (compensation flipped) and writes the SVG.
fn write_speed_plot(
    procedure: &str,
    args: &EvalCellArgs,
    rows: &[Row],
    dir: &std::path::Path,
) -> Result<(), CliError> {
    let compensated = !args.no_latency_compensation;
    let other = collect_rows(procedure, args, !compensated)?;
    let mut plot_rows = speed_rows(&args.speeds, rows, compensated);
    plot_rows.extend(speed_rows(&args.speeds, &other, !compensated));
    let svg = precision_vs_speed_svg(&plot_rows)
        .map_err(|e| CliError::Data(format!("precision-vs-speed plot: {e}")))?;
    let path = dir.join(format!("{procedure}_precision_vs_speed.svg"));
    std::fs::create_dir_all(dir)
        .and_then(|()| std::fs::write(&path, svg))
        .map_err(|source| CliError::Io {
            path: path.display().to_string(),
            source,
        })?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

/// Runs the study of one procedure.
pub fn run(procedure: &str, args: &EvalCellArgs) -> Result<(), CliError> {
    if args.seeds == 0 || args.speeds.is_empty() {
        return Err(CliError::Usage(
            "--seeds and --speeds must not be empty".into(),
        ));
    }
    let rows = collect_rows(procedure, args, !args.no_latency_compensation)?;
    if let Some(dir) = &args.plot {
        write_speed_plot(procedure, args, &rows, dir)?;
    }
    if args.json {
        let runs: Vec<_> = rows
            .iter()
            .map(|(seed, speed, r)| serde_json::json!({"seed": seed, "speed_mm_s": speed, "report": r}))
            .collect();
        println!(
            "{}",
            serde_json::json!({"procedure": procedure, "latency_compensation": !args.no_latency_compensation, "runs": runs})
        );
        return Ok(());
    }
    println!(
        "{procedure}, latency compensation {}",
        if args.no_latency_compensation {
            "off"
        } else {
            "on"
        }
    );
    println!("seed  speed mm/s  ok   position mm  angle deg  crossing mm  duration s");
    let opt = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |x| format!("{x:.4}"));
    for (seed, speed, r) in &rows {
        println!(
            "{seed:>4}  {speed:>10.0}  {:<4} {:>11}  {:>9}  {:>11}  {:>10.2}",
            if r.ok { "yes" } else { "NO" },
            opt(r.position_error_mm),
            opt(r.angle_error_deg),
            opt(r.crossing_error_mm),
            r.duration_s
        );
    }
    for &speed in &args.speeds {
        let of = |f: &dyn Fn(&ProcedureReport) -> Option<f64>| -> Vec<f64> {
            rows.iter()
                .filter(|(_, s, _)| *s == speed)
                .filter_map(|(_, _, r)| f(r))
                .collect()
        };
        let (pm, px) = summary(&of(&|r| r.position_error_mm));
        let crossings = of(&|r| r.crossing_error_mm);
        let crossing = if crossings.is_empty() {
            String::new()
        } else {
            let (cm, cx) = summary(&crossings);
            format!("; crossing mean {cm:.4} max {cx:.4} mm")
        };
        println!("speed {speed:.0} mm/s: position mean {pm:.4} max {px:.4} mm{crossing}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(crossing: Option<f64>, position: Option<f64>) -> ProcedureReport {
        ProcedureReport {
            name: "ushape-tool".into(),
            ok: true,
            position_error_mm: position,
            angle_error_deg: None,
            duration_s: 1.0,
            reply: "OK DONE 1".into(),
            quality: None,
            crossing_error_mm: crossing,
            position_error_vec_mm: None,
            loop_speed_mm_s: 50.0,
        }
    }

    #[test]
    fn speed_rows_summarise_each_speed() {
        let rows = vec![
            (1, 50.0, report(Some(0.1), Some(9.0))),
            (2, 50.0, report(Some(0.3), Some(9.0))),
            (1, 500.0, report(None, Some(0.2))),
        ];
        let out = speed_rows(&[50.0, 500.0, 900.0], &rows, true);
        assert_eq!(out.len(), 2);
        assert!((out[0].mean_mm - 0.2).abs() < 1e-12);
        assert_eq!((out[0].min_mm, out[0].max_mm), (0.1, 0.3));
        assert_eq!(out[1].mean_mm, 0.2);
        assert!(out.iter().all(|r| r.compensated));
    }

    #[test]
    fn summary_of_values() {
        assert_eq!(summary(&[1.0, 3.0]), (2.0, 3.0));
        assert!(summary(&[]).0.is_nan());
    }
}
