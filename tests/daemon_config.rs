//! `cellcal check-config` on the shipped configurations and on broken ones (exit 78
//! naming the key), and `systemd-analyze verify` on the shipped unit.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn check(path: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cellcal"))
        .arg("check-config")
        .arg(path)
        .output()
        .unwrap()
}

fn check_text(text: &str) -> (Option<i32>, String) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.toml");
    std::fs::write(&path, text).unwrap();
    let out = check(&path);
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn shipped_configs_pass() {
    for name in ["config/cellcal.toml", "config/test-loopback.toml"] {
        let out = check(&root().join(name));
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(stdout.contains(": ok ("), "{stdout}");
    }
}

#[test]
fn errors_exit_78_and_name_the_key() {
    let (code, err) = check_text("[controller]\nidle_timeout_s = 0\n");
    assert_eq!(code, Some(78));
    assert!(
        err.contains("controller.idle_timeout_s: must be > 0"),
        "{err}"
    );
    let (code, err) = check_text("[storage]\ndrift_limit = 1.0\n");
    assert_eq!(code, Some(78));
    assert!(err.contains("unknown field `drift_limit`"), "{err}");
    let (code, err) = check_text("[controller]\nlisten = \"0.0.0.0:1025\"\n");
    assert_eq!(code, Some(78));
    assert!(err.contains("controller.listen"), "{err}");
    let (code, err) = check_text("[controller]\nrole = \"client\"\n");
    assert_eq!(code, Some(78));
    assert!(err.contains("controller.connect"), "{err}");
    let out = check(Path::new("/nonexistent/cellcal.toml"));
    assert_eq!(out.status.code(), Some(78));
}

#[test]
fn systemd_unit_verifies() {
    let analyze = Path::new("/usr/bin/systemd-analyze");
    if !analyze.exists() {
        eprintln!("systemd-analyze not installed; unit not verified");
        return;
    }
    let unit = std::fs::read_to_string(root().join("systemd/cellcal.service")).unwrap();
    assert!(unit.contains("Type=notify") && unit.contains("WatchdogSec="));
    let exec = format!(
        "ExecStart={} run --config /etc/cellcal/cellcal.toml",
        env!("CARGO_BIN_EXE_cellcal")
    );
    let rewritten: String = unit
        .lines()
        .map(|l| {
            if l.starts_with("ExecStart=") {
                exec.as_str()
            } else {
                l
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cellcal.service");
    std::fs::write(&path, rewritten + "\n").unwrap();
    let out = Command::new(analyze)
        .arg("verify")
        .arg(&path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let problems: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("cellcal.service"))
        .collect();
    assert!(
        out.status.success() && problems.is_empty(),
        "systemd-analyze verify: {stderr}"
    );
}
