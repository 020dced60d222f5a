//! The daemon: binds the controller link, runs the sensor adapters, and feeds one
//! [`crate::procedure::engine::Engine`] per controller session (filled by the daemon work).
//!
//! Interface contract used by `cellcal run` and by the virtual cell:
//! `Daemon::bind(config, listen, data_dir, io)`, `local_addr()`, `metrics()`, `run(shutdown)`.
