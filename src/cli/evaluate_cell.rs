//! `cellcal evaluate laser-tool|three-plane|blisk|ushape-tool|ushape-object`: the
//! virtual-cell studies. Runs `cellcal simulate` for a procedure over seeds and speeds,
//! with or without latency compensation, and prints each run and the summary (mean and
//! largest error) per speed.

use super::simulate::{simulate, SimulateArgs};
use super::CliError;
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
}

fn summary(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let max = values.iter().copied().fold(f64::MIN, f64::max);
    (mean, max)
}

/// Runs the study of one procedure.
pub fn run(procedure: &str, args: &EvalCellArgs) -> Result<(), CliError> {
    if args.seeds == 0 || args.speeds.is_empty() {
        return Err(CliError::Usage(
            "--seeds and --speeds must not be empty".into(),
        ));
    }
    let mut rows: Vec<(u64, f64, ProcedureReport)> = Vec::new();
    for &speed in &args.speeds {
        for seed in args.seed..args.seed + args.seeds {
            let sim = SimulateArgs {
                procedure: procedure.into(),
                seed,
                speed: Some(speed),
                json: true,
                realtime: false,
                no_latency_compensation: args.no_latency_compensation,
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

    #[test]
    fn summary_of_values() {
        assert_eq!(summary(&[1.0, 3.0]), (2.0, 3.0));
        assert!(summary(&[]).0.is_nan());
    }
}
