//! Logging set-up: `tracing` to stderr, which journald collects under the service.
//! The level comes from `RUST_LOG` when set, else from `[log] level`. Under systemd
//! (`JOURNAL_STREAM` set) timestamps and colours are left out: journald adds its own.
//!
//! Only configures the subscriber; it must not decide what is logged.

use tracing_subscriber::EnvFilter;

/// Installs the global subscriber; a second call (tests, embedding) is a no-op.
pub fn init(level: &str) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(level));
    let under_journald = std::env::var_os("JOURNAL_STREAM").is_some();
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .with_target(false);
    let result = if under_journald {
        builder.without_time().try_init()
    } else {
        builder.try_init()
    };
    // Already installed: keep the first subscriber.
    let _ = result;
}
