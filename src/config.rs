//! cellcal.toml: the daemon's configuration, parsed with serde (`deny_unknown_fields`,
//! units in the key names) and then validated, so that every error names its key
//! (`controller.idle_timeout_s: must be > 0`).
//!
//! Sections: `[controller]`, `[storage]`, `[log]`, optional `[laser]` and `[beams]`
//! (owned by the sensor adapters), `[align]` and `[procedures]` (owned by the core).
//! This module only reads the file it is given; it opens no socket and starts nothing.

use crate::align::AlignConfig;
use crate::procedure::config::ProcedureConfig;
use crate::shell::gpio::BeamsConfig;
use crate::shell::serial::LaserConfig;
use serde::{Deserialize, Serialize};
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};

/// The default configuration file of the service.
pub const DEFAULT_CONFIG_PATH: &str = "/etc/cellcal/cellcal.toml";
/// The default data directory (systemd `StateDirectory=cellcal`).
pub const DEFAULT_DATA_DIR: &str = "/var/lib/cellcal";
/// The controller port by default.
pub const DEFAULT_PORT: u16 = 1025;

/// Why a configuration was not accepted.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or has an unknown or mistyped key; toml's message
    /// names the key and the line.
    #[error("{path}: {message}")]
    Parse {
        /// The file (or `<string>`).
        path: String,
        /// toml's message.
        message: String,
    },
    /// A value parsed but is out of range or inconsistent.
    #[error("{key}: {reason}")]
    Invalid {
        /// The dotted key, e.g. `controller.idle_timeout_s`.
        key: &'static str,
        /// Why, in plain words.
        reason: String,
    },
}

/// Who opens the TCP connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// cellcal listens; RAPID connects as client (`SocketConnect`).
    #[default]
    Server,
    /// RAPID listens (`SocketListen`); cellcal connects and reconnects.
    Client,
}

/// `[controller]`: the link to the robot controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Who opens the connection.
    pub role: Role,
    /// Server role: the controller-facing address to bind (never 0.0.0.0 unless
    /// `allow_any_address`).
    pub listen: SocketAddr,
    /// Client role: the controller's listening address.
    pub connect: Option<SocketAddr>,
    /// Peer addresses allowed to connect (server role); empty allows any peer.
    pub allow: Vec<IpAddr>,
    /// A session with no request for this long is closed and its run aborted, s.
    pub idle_timeout_s: f64,
    /// TCP keepalive idle time (and probe interval), s.
    pub keepalive_s: f64,
    /// Requests per second per connection (token bucket, burst of one second's worth).
    pub rate_limit_per_s: f64,
    /// Client role: the longest wait between two connection attempts, s.
    pub reconnect_max_s: f64,
    /// Permit binding the unspecified address (0.0.0.0 / ::).
    pub allow_any_address: bool,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            role: Role::Server,
            listen: SocketAddr::from(([127, 0, 0, 1], DEFAULT_PORT)),
            connect: None,
            allow: Vec::new(),
            idle_timeout_s: 300.0,
            keepalive_s: 30.0,
            rate_limit_per_s: 500.0,
            reconnect_max_s: 10.0,
            allow_any_address: false,
        }
    }
}

/// `[storage]`: results and history under the data directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StorageConfig {
    /// A new result farther than this from the previous one of the same object is
    /// flagged, mm.
    pub drift_limit_mm: f64,
    /// How many results are kept per object; older ones are deleted. 0 keeps all.
    pub keep_history: usize,
}

impl Default for StorageConfig {
    fn default() -> Self {
        Self {
            drift_limit_mm: 0.5,
            keep_history: 0,
        }
    }
}

/// `[log]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogConfig {
    /// `error`, `warn`, `info`, `debug` or `trace`; `RUST_LOG` overrides it.
    pub level: String,
}

impl Default for LogConfig {
    fn default() -> Self {
        Self {
            level: "info".into(),
        }
    }
}

/// The whole of cellcal.toml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// `[controller]`.
    #[serde(default)]
    pub controller: ControllerConfig,
    /// `[storage]`.
    #[serde(default)]
    pub storage: StorageConfig,
    /// `[log]`.
    #[serde(default)]
    pub log: LogConfig,
    /// `[laser]`: present when an OPTEX laser is wired to a serial port.
    #[serde(default)]
    pub laser: Option<LaserConfig>,
    /// `[beams]`: present when the U-tool's beams are wired to GPIO.
    #[serde(default)]
    pub beams: Option<BeamsConfig>,
    /// `[align]`.
    #[serde(default)]
    pub align: AlignConfig,
    /// `[procedures]`.
    #[serde(default)]
    pub procedures: ProcedureConfig,
}

const LEVELS: [&str; 5] = ["error", "warn", "info", "debug", "trace"];

fn invalid(key: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key,
        reason: reason.into(),
    }
}

fn positive(key: &'static str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("must be > 0 and finite, found {v}")))
    }
}

impl Config {
    /// Parses and validates TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Config, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Reads, parses and validates a file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Checks ranges, addresses and consistency; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let c = &self.controller;
        positive("controller.idle_timeout_s", c.idle_timeout_s)?;
        positive("controller.keepalive_s", c.keepalive_s)?;
        if c.keepalive_s < 1.0 {
            return Err(invalid("controller.keepalive_s", "must be ≥ 1"));
        }
        positive("controller.rate_limit_per_s", c.rate_limit_per_s)?;
        positive("controller.reconnect_max_s", c.reconnect_max_s)?;
        if c.listen.ip().is_unspecified() && !c.allow_any_address {
            return Err(invalid(
                "controller.listen",
                format!(
                    "{} binds every interface; name the controller-facing address, \
                     or set controller.allow_any_address = true",
                    c.listen.ip()
                ),
            ));
        }
        if c.role == Role::Client {
            let connect = c.connect.ok_or_else(|| {
                invalid(
                    "controller.connect",
                    "required when controller.role = \"client\"",
                )
            })?;
            if connect.port() == 0 || connect.ip().is_unspecified() {
                return Err(invalid(
                    "controller.connect",
                    format!("{connect} is not a connectable address"),
                ));
            }
        }
        positive("storage.drift_limit_mm", self.storage.drift_limit_mm)?;
        // An infinite or negative limit would pass (or refuse) every result unseen.
        let p = &self.procedures;
        positive("procedures.step_timeout_s", p.step_timeout_s)?;
        positive("procedures.max_mean_mm", p.max_mean_mm)?;
        positive("procedures.max_max_mm", p.max_max_mm)?;
        positive("procedures.max_sigma_mm", p.max_sigma_mm)?;
        positive("procedures.max_sigma_deg", p.max_sigma_deg)?;
        if !LEVELS.contains(&self.log.level.as_str()) {
            return Err(invalid(
                "log.level",
                format!(
                    "must be one of {}, found {:?}",
                    LEVELS.join(", "),
                    self.log.level
                ),
            ));
        }
        Ok(())
    }

    /// Forces the server role on `addr` (`cellcal run --listen`), then re-validates.
    pub fn with_listen(mut self, addr: SocketAddr) -> Result<Config, ConfigError> {
        self.controller.role = Role::Server;
        self.controller.listen = addr;
        self.validate()?;
        Ok(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn err(text: &str) -> String {
        Config::from_toml(text, "t.toml").unwrap_err().to_string()
    }

    #[test]
    fn empty_file_is_the_defaults() {
        let c = Config::from_toml("", "t").unwrap();
        assert_eq!(c, Config::default());
        assert_eq!(c.controller.listen.port(), 1025);
        assert!(c.laser.is_none() && c.beams.is_none());
    }

    #[test]
    fn errors_name_the_key() {
        assert_eq!(
            err("[controller]\nidle_timeout_s = 0\n"),
            "controller.idle_timeout_s: must be > 0 and finite, found 0"
        );
        assert!(err("[controller]\nidle_timeout = 5\n").contains("unknown field `idle_timeout`"));
        assert!(err("[storage]\ndrift_limit_mm = -1\n").starts_with("storage.drift_limit_mm:"));
        assert!(err("[log]\nlevel = \"loud\"\n").starts_with("log.level:"));
        assert!(err("[controller]\nrole = \"client\"\n").starts_with("controller.connect:"));
        assert!(err("[controller]\nlisten = \"1.2.3.4\"\n").contains("t.toml"));
        assert!(err("[nope]\n").contains("unknown field `nope`"));
    }

    #[test]
    fn quality_limits_must_be_positive_and_finite() {
        for key in [
            "max_mean_mm",
            "max_max_mm",
            "max_sigma_mm",
            "max_sigma_deg",
            "step_timeout_s",
        ] {
            for bad in ["-1", "0", "inf", "nan"] {
                let e = err(&format!("[procedures]\n{key} = {bad}\n"));
                assert!(
                    e.starts_with(&format!("procedures.{key}:")),
                    "{key} = {bad}: {e}"
                );
            }
        }
    }

    #[test]
    fn unspecified_address_needs_explicit_permission() {
        assert!(err("[controller]\nlisten = \"0.0.0.0:1025\"\n").starts_with("controller.listen:"));
        assert!(err("[controller]\nlisten = \"[::]:1025\"\n").starts_with("controller.listen:"));
        let ok = "[controller]\nlisten = \"0.0.0.0:1025\"\nallow_any_address = true\n";
        assert!(Config::from_toml(ok, "t").is_ok());
        let forced = Config::default().with_listen("0.0.0.0:0".parse().unwrap());
        assert!(forced.is_err());
    }

    #[test]
    fn client_role_parses() {
        let c = Config::from_toml(
            "[controller]\nrole = \"client\"\nconnect = \"127.0.0.1:1025\"\nallow = [\"127.0.0.1\"]\n",
            "t",
        )
        .unwrap();
        assert_eq!(c.controller.role, Role::Client);
        assert_eq!(c.controller.allow, vec![IpAddr::from([127, 0, 0, 1])]);
    }

    proptest! {
        #[test]
        fn never_panics(text in "\\PC{0,300}") {
            let _ = Config::from_toml(&text, "t");
        }

        #[test]
        fn numeric_keys_validated(v in any::<f64>()) {
            let text = format!("[controller]\nidle_timeout_s = {v:?}\n");
            let r = Config::from_toml(&text, "t");
            prop_assert_eq!(r.is_ok(), v.is_finite() && v > 0.0);
        }
    }
}
