//! Time alignment of sensor events with the controller's pose stream: clock-offset
//! estimation, pose interpolation at a sensor stamp, latency compensation (filled by the
//! sensors work). Pure: samples and stamps come in as arguments.

use serde::{Deserialize, Serialize};

/// The `[align]` table of cellcal.toml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlignConfig {
    /// Nominal one-way controller link delay, ms (the report measured 7 ms).
    pub link_delay_ms: f64,
}

impl Default for AlignConfig {
    fn default() -> Self {
        Self { link_delay_ms: 7.0 }
    }
}
