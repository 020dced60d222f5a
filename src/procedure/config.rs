//! Configuration of the procedures (timeouts, quality limits, sensor latencies), the
//! `[procedures]` table of cellcal.toml. Filled by the procedures work.

use serde::{Deserialize, Serialize};

/// The `[procedures]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcedureConfig {
    /// Longest time between two requests of a running procedure, seconds.
    pub step_timeout_s: f64,
}

impl Default for ProcedureConfig {
    fn default() -> Self {
        Self {
            step_timeout_s: 30.0,
        }
    }
}
