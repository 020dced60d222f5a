//! systemd's `sd_notify` protocol, done by hand: one datagram per state change to the
//! unix socket named by `NOTIFY_SOCKET` (a path, or `@name` for the abstract namespace).
//! `READY=1` once the link is up, `WATCHDOG=1` at half of `WATCHDOG_USEC`, `STOPPING=1`
//! on shutdown, `STATUS=…` in plain words.
//!
//! Without `NOTIFY_SOCKET` (not under systemd, the virtual cell, tests) every call is a
//! no-op. Sending never blocks and a failure is logged, never fatal: it must not take
//! the daemon down.

use std::ffi::OsString;
use std::io;
use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::time::Duration;

/// Where notifications go.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Target {
    /// A filesystem socket path.
    Path(PathBuf),
    /// An abstract-namespace name (without the leading `@`).
    Abstract(Vec<u8>),
}

/// A handle on the service manager's notification socket.
#[derive(Debug)]
pub struct Notifier {
    target: Option<(Target, UnixDatagram)>,
}

impl Notifier {
    /// From the environment (`NOTIFY_SOCKET`); a no-op notifier when unset or unusable.
    pub fn from_env() -> Notifier {
        Self::from_socket_var(std::env::var_os("NOTIFY_SOCKET"))
    }

    /// From a `NOTIFY_SOCKET` value.
    pub fn from_socket_var(value: Option<OsString>) -> Notifier {
        let target = value.and_then(parse_target);
        let target = target.and_then(|t| match UnixDatagram::unbound() {
            Ok(sock) => {
                let _ = sock.set_nonblocking(true);
                Some((t, sock))
            }
            Err(e) => {
                tracing::warn!(error = %e, "cannot open a datagram socket for sd_notify");
                None
            }
        });
        Notifier { target }
    }

    /// Whether notifications go anywhere.
    pub fn is_enabled(&self) -> bool {
        self.target.is_some()
    }

    /// Sends one state string, e.g. `READY=1`.
    pub fn notify(&self, state: &str) -> io::Result<()> {
        let Some((target, sock)) = &self.target else {
            return Ok(());
        };
        match target {
            Target::Path(p) => sock.send_to(state.as_bytes(), p).map(|_| ()),
            Target::Abstract(name) => send_abstract(sock, name, state.as_bytes()),
        }
    }

    fn notify_logged(&self, state: &str) {
        if let Err(e) = self.notify(state) {
            tracing::warn!(state, error = %e, "sd_notify failed");
        }
    }

    /// `READY=1` with a status line.
    pub fn ready(&self, status: &str) {
        self.notify_logged(&format!("READY=1\nSTATUS={status}"));
    }

    /// `WATCHDOG=1`.
    pub fn watchdog(&self) {
        self.notify_logged("WATCHDOG=1");
    }

    /// `STOPPING=1`.
    pub fn stopping(&self) {
        self.notify_logged("STOPPING=1");
    }

    /// `STATUS=…`.
    pub fn status(&self, status: &str) {
        self.notify_logged(&format!("STATUS={status}"));
    }
}

fn parse_target(value: OsString) -> Option<Target> {
    use std::os::unix::ffi::OsStringExt;
    let bytes = value.into_vec();
    match bytes.split_first() {
        None => None,
        Some((b'@', rest)) => Some(Target::Abstract(rest.to_vec())),
        Some((b'/', _)) => Some(Target::Path(PathBuf::from(OsString::from_vec(bytes)))),
        Some(_) => None,
    }
}

#[cfg(target_os = "linux")]
fn send_abstract(sock: &UnixDatagram, name: &[u8], msg: &[u8]) -> io::Result<()> {
    use std::os::linux::net::SocketAddrExt;
    let addr = std::os::unix::net::SocketAddr::from_abstract_name(name)?;
    sock.send_to_addr(msg, &addr).map(|_| ())
}

#[cfg(not(target_os = "linux"))]
fn send_abstract(_: &UnixDatagram, _: &[u8], _: &[u8]) -> io::Result<()> {
    Err(io::Error::new(
        io::ErrorKind::Unsupported,
        "abstract sockets",
    ))
}

/// How often to send `WATCHDOG=1`: half of `WATCHDOG_USEC`, if the watchdog is on and
/// meant for this process (`WATCHDOG_PID` unset or equal to `own_pid`).
pub fn watchdog_interval(usec: Option<&str>, pid: Option<&str>, own_pid: u32) -> Option<Duration> {
    if let Some(p) = pid {
        if p.trim().parse::<u32>().ok()? != own_pid {
            return None;
        }
    }
    let us: u64 = usec?.trim().parse().ok()?;
    (us > 0).then(|| Duration::from_micros(us / 2))
}

/// [`watchdog_interval`] from the environment.
pub fn watchdog_interval_from_env() -> Option<Duration> {
    let usec = std::env::var("WATCHDOG_USEC").ok();
    let pid = std::env::var("WATCHDOG_PID").ok();
    watchdog_interval(usec.as_deref(), pid.as_deref(), std::process::id())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sends_datagrams_to_a_path_socket() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify.sock");
        let server = UnixDatagram::bind(&path).unwrap();
        server
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let n = Notifier::from_socket_var(Some(path.clone().into_os_string()));
        assert!(n.is_enabled());
        n.ready("listening on 127.0.0.1:1025");
        n.watchdog();
        let mut buf = [0u8; 256];
        let len = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"READY=1\nSTATUS=listening on 127.0.0.1:1025");
        let len = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"WATCHDOG=1");
    }

    #[test]
    fn sends_to_an_abstract_socket() {
        use std::os::linux::net::SocketAddrExt;
        let name = format!("cellcal-test-{}", std::process::id());
        let addr = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let server = UnixDatagram::bind_addr(&addr).unwrap();
        server
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let n = Notifier::from_socket_var(Some(format!("@{name}").into()));
        n.stopping();
        let mut buf = [0u8; 64];
        let len = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..len], b"STOPPING=1");
    }

    #[test]
    fn unset_or_relative_socket_is_a_no_op() {
        assert!(!Notifier::from_socket_var(None).is_enabled());
        assert!(!Notifier::from_socket_var(Some("relative".into())).is_enabled());
        assert!(Notifier::from_socket_var(None).notify("READY=1").is_ok());
    }

    #[test]
    fn watchdog_is_half_the_period_and_only_for_us() {
        assert_eq!(
            watchdog_interval(Some("10000000"), None, 7),
            Some(Duration::from_secs(5))
        );
        assert_eq!(watchdog_interval(Some("10000000"), Some("8"), 7), None);
        assert_eq!(
            watchdog_interval(Some("2000"), Some("7"), 7),
            Some(Duration::from_millis(1))
        );
        assert_eq!(watchdog_interval(None, None, 7), None);
        assert_eq!(watchdog_interval(Some("x"), None, 7), None);
        assert_eq!(watchdog_interval(Some("0"), None, 7), None);
    }
}
