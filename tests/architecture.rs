//! The pure core stays pure: no core module may name a socket, a file, a process, a thread,
//! tokio's runtime or the clock, nor use the shell, the CLI or the config loader.
//!
//! The core modules are the ones `src/lib.rs` lists as core. `tokio_util::codec`'s
//! `Decoder`/`Encoder` traits are allowed: they are pure byte-to-frame functions.

use std::fs;
use std::path::{Path, PathBuf};

const CORE: &[&str] = &[
    "geometry.rs",
    "time.rs",
    "record.rs",
    "rapid",
    "solve",
    "align",
    "sensor",
    "protocol",
    "procedure",
    "sequence",
    "eval",
];

const FORBIDDEN: &[&str] = &[
    "std::fs",
    "std::net",
    "std::process",
    "std::thread",
    "std::env",
    "File::",
    "TcpStream",
    "UdpSocket",
    "Instant::now",
    "SystemTime",
    "tokio::",
    "tokio_serial",
    "gpio_cdev",
    "crate::shell",
    "crate::cli",
    "crate::config",
];

fn rust_files(path: &Path, out: &mut Vec<PathBuf>) {
    if path.is_dir() {
        let mut entries: Vec<_> = fs::read_dir(path)
            .expect("src directory is readable")
            .map(|e| e.expect("directory entry").path())
            .collect();
        entries.sort();
        for entry in entries {
            rust_files(&entry, out);
        }
    } else if path.extension().is_some_and(|e| e == "rs") {
        out.push(path.to_path_buf());
    }
}

/// The forbidden names a line of code uses; doc and line comments are skipped.
fn violations(line: &str) -> Vec<&'static str> {
    let code = line.trim_start();
    if code.starts_with("//") {
        return Vec::new();
    }
    FORBIDDEN
        .iter()
        .copied()
        .filter(|name| code.contains(name))
        .collect()
}

fn core_violations() -> Vec<String> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    for module in CORE {
        rust_files(&src.join(module), &mut files);
    }
    assert!(files.len() > 30, "found only {} core files", files.len());
    let mut found = Vec::new();
    for file in files {
        let text = fs::read_to_string(&file).expect("source is UTF-8");
        for (n, line) in text.lines().enumerate() {
            for name in violations(line) {
                found.push(format!("{}:{}: {name}", file.display(), n + 1));
            }
        }
    }
    found
}

#[test]
fn no_core_module_touches_io_the_clock_or_the_shell() {
    let found = core_violations();
    assert!(
        found.is_empty(),
        "core modules doing I/O:\n{}",
        found.join("\n")
    );
}

#[test]
fn the_check_sees_what_it_forbids() {
    assert_eq!(violations("    let f = std::fs::read(p);"), vec!["std::fs"]);
    assert_eq!(
        violations("use tokio::net::TcpStream;"),
        vec!["TcpStream", "tokio::"]
    );
    assert!(violations("/// reads std::fs in the shell").is_empty());
    assert!(violations("use tokio_util::codec::Decoder;").is_empty());
}
