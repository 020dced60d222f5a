//! The OPTEX laser over tokio-serial: polled and continuous modes, resync, reopen with
//! back-off (filled by the sensors work).

use crate::sensor::LaserReading;
use crate::shell::clock::Clock;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use tokio::sync::mpsc;

/// The `[laser]` table of cellcal.toml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LaserConfig {
    /// Serial device path.
    pub port: String,
    /// Baud rate.
    pub baud: u32,
}

impl Default for LaserConfig {
    fn default() -> Self {
        Self {
            port: "/dev/ttyUSB0".into(),
            baud: 115_200,
        }
    }
}

/// Opens the configured port and streams stamped readings into `tx` until `tx` closes.
pub fn spawn_laser(
    cfg: LaserConfig,
    clock: Arc<dyn Clock>,
    tx: mpsc::Sender<LaserReading>,
) -> tokio::task::JoinHandle<()> {
    let _ = (cfg, clock);
    tokio::spawn(async move {
        tx.closed().await;
    })
}
