//! `cellcal run`: loads the configuration, sets up logging, and runs the daemon until
//! SIGTERM or SIGINT, which end it cleanly (exit 0): stop accepting, abort any running
//! procedure without applying it, close the session.
//!
//! Only wiring: the daemon itself is [`crate::shell::daemon`].

use super::CliError;
use crate::config::{Config, DEFAULT_CONFIG_PATH, DEFAULT_DATA_DIR};
use crate::shell::clock::MonotonicClock;
use crate::shell::daemon::{Daemon, DaemonError, DaemonIo};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use tokio::signal::unix::{signal, SignalKind};

/// Arguments of `cellcal run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The configuration file.
    #[arg(long, default_value = DEFAULT_CONFIG_PATH)]
    pub config: PathBuf,
    /// Serve on this address (forces the server role), e.g. 127.0.0.1:0.
    #[arg(long, value_name = "ADDR:PORT")]
    pub listen: Option<SocketAddr>,
    /// Where results and history are written.
    #[arg(long, default_value = DEFAULT_DATA_DIR)]
    pub data_dir: PathBuf,
}

/// Runs the daemon in the foreground.
pub fn run(args: &RunArgs) -> Result<(), CliError> {
    let mut config = Config::load(&args.config).map_err(|e| CliError::Config(e.to_string()))?;
    if let Some(addr) = args.listen {
        config = config
            .with_listen(addr)
            .map_err(|e| CliError::Config(format!("--listen: {e}")))?;
    }
    crate::shell::logging::init(&config.log.level);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Runtime(format!("cannot start the runtime: {e}")))?;
    runtime.block_on(serve(config, args.data_dir.clone()))
}

async fn serve(config: Config, data_dir: PathBuf) -> Result<(), CliError> {
    let mut term = signal(SignalKind::terminate())
        .map_err(|e| CliError::Runtime(format!("cannot watch SIGTERM: {e}")))?;
    let mut int = signal(SignalKind::interrupt())
        .map_err(|e| CliError::Runtime(format!("cannot watch SIGINT: {e}")))?;
    tracing::info!(
        version = env!("CARGO_PKG_VERSION"),
        data_dir = %data_dir.display(),
        "cellcal starting"
    );
    let io = DaemonIo {
        clock: Arc::new(MonotonicClock),
        laser: None,
        edges: None,
    };
    let daemon = Daemon::bind(config, data_dir, io).await.map_err(to_cli)?;
    let shutdown = async move {
        tokio::select! {
            _ = term.recv() => tracing::info!("SIGTERM received"),
            _ = int.recv() => tracing::info!("SIGINT received"),
        }
    };
    daemon.run(shutdown).await.map_err(to_cli)
}

fn to_cli(e: DaemonError) -> CliError {
    match e {
        DaemonError::Config(c) => CliError::Config(c.to_string()),
        other => CliError::Runtime(other.to_string()),
    }
}
