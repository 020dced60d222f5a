//! The engine: one per controller session. It parses each request line, keeps the
//! running procedure's state machine, and answers with exactly one reply line.
//!
//! Interface contract (the shell depends on it; keep it stable):
//! - [`Engine::handle_line`] gets one framed, printable-ASCII line without terminator and
//!   returns the reply (without terminator, at most 79 bytes) and any effects.
//! - [`Engine::on_laser`] / [`Engine::on_edge`] feed sensor events as they arrive.
//! - [`Engine::on_tick`] lets time-outs fire when nothing arrives.
//! - [`Engine::on_disconnect`] aborts a running procedure; nothing partial is saved.

use super::config::ProcedureConfig;
use crate::record::CalibrationRecord;
use crate::sensor::{EdgeEvent, LaserReading};
use crate::time::Nanos;

/// Something the shell must do after a call into the engine.
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    /// Persist a finished calibration (atomically) and make it the latest for its object.
    Save(Box<CalibrationRecord>),
}

/// The engine's answer to one request.
#[derive(Debug, Clone, PartialEq)]
pub struct Response {
    /// The reply line, without terminator.
    pub reply: String,
    /// What the shell must do.
    pub effects: Vec<Effect>,
}

/// Per-session protocol state and the running procedure.
#[derive(Debug)]
pub struct Engine {
    #[allow(dead_code)]
    config: ProcedureConfig,
}

impl Engine {
    /// A new engine for one session, knowing the latest stored calibrations (the laser
    /// tool and U-tool results the object procedures build on).
    pub fn new(config: ProcedureConfig, known: Vec<CalibrationRecord>) -> Self {
        let _ = known;
        Self { config }
    }

    /// Handles one request line.
    pub fn handle_line(&mut self, now: Nanos, line: &str) -> Response {
        let _ = (now, line);
        Response {
            reply: "ERR 500 not implemented".into(),
            effects: vec![],
        }
    }

    /// A laser reading arrived.
    pub fn on_laser(&mut self, reading: LaserReading) {
        let _ = reading;
    }

    /// A beam edge arrived.
    pub fn on_edge(&mut self, edge: EdgeEvent) {
        let _ = edge;
    }

    /// Time passed with nothing arriving; returns effects of time-outs (none saved).
    pub fn on_tick(&mut self, now: Nanos) -> Vec<Effect> {
        let _ = now;
        vec![]
    }

    /// The controller went away: abort any run, discarding it.
    pub fn on_disconnect(&mut self, now: Nanos) {
        let _ = now;
    }
}
