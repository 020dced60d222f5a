//! The Keyence beams over gpio-cdev edge events, and the [`EdgeSource`]-based pipeline
//! the virtual cell and tests stand in for (filled by the sensors work).

use crate::sensor::EdgeEvent;
use crate::shell::clock::Clock;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use tokio::sync::mpsc;

/// The `[beams]` table of cellcal.toml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BeamsConfig {
    /// GPIO chip path or label.
    pub chip: String,
}

impl Default for BeamsConfig {
    fn default() -> Self {
        Self {
            chip: "gpiochip0".into(),
        }
    }
}

/// Opens the configured GPIO lines and streams edges into `tx` until `tx` closes.
pub fn spawn_beams(
    cfg: BeamsConfig,
    clock: Arc<dyn Clock>,
    tx: mpsc::Sender<EdgeEvent>,
) -> tokio::task::JoinHandle<()> {
    let _ = (cfg, clock);
    tokio::spawn(async move {
        tx.closed().await;
    })
}
