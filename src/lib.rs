//! cellcal: a headless calibration daemon for ABB robot cells.
//!
//! The crate is split into a **pure core** and a **thin shell**:
//!
//! | layer | modules | may touch |
//! |---|---|---|
//! | core | [`geometry`], [`time`], [`rapid`], [`solve`], [`align`], [`sensor`] (types and codecs), [`protocol`], [`procedure`], [`sequence`], [`record`], [`eval`] | nothing but [`tracing`] events: data and time come in as arguments, and the shell's subscriber decides where the events go |
//! | shell | [`shell`] (controller link, serial, GPIO, storage, clock, signals), [`config`] (file loading), [`sim`] (the virtual cell), [`cli`] | sockets, files, tokio, the clock |
//!
//! `tests/architecture.rs` fails if a core module names a socket, a file, a process, a thread,
//! tokio's runtime or the clock, or uses the shell. Clippy's `disallowed-methods`
//! (`clippy.toml`) bans `Instant::now` and `SystemTime::now` outside `shell::clock`.
//!
//! Frames are named as in the report: **B** robot base, **E** flange, **T** tool.
//! Units are millimetres and degrees; quaternions are ABB order `[w, x, y, z]`.
#![forbid(unsafe_op_in_unsafe_fn)]

pub mod align;
pub mod cli;
pub mod config;
pub mod eval;
pub mod geometry;
pub mod procedure;
pub mod protocol;
pub mod rapid;
pub mod record;
pub mod sensor;
pub mod sequence;
pub mod shell;
pub mod sim;
pub mod solve;
pub mod time;
