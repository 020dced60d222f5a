//! The per-procedure state machines and the [`engine::Engine`] that routes protocol
//! requests and sensor events to them.
//!
//! Pure: every entry point takes the current time as an argument; results leave as
//! [`engine::Effect`]s that the shell carries out (saving a record, logging). No socket,
//! file, tokio or clock here.
pub mod calc;
pub mod common;
pub mod config;
pub mod engine;
pub mod fit;
pub mod laser_tool;
pub mod three_plane;
pub mod track;
pub mod ushape_tool;
