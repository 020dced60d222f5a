//! Request→reply latency of the real `cellcal` binary on loopback, and its resident
//! memory. Spawns `cellcal run --listen 127.0.0.1:0`, sends 10 000 `PING` requests one at a
//! time and prints p50, p99 and max, then VmRSS from /proc/PID/status; then a criterion
//! run of the same round trip.
//!
//! Run: `cargo bench --bench latency -- --warm-up-time 1 --measurement-time 3`.

use cellcal::shell::clock::monotonic_now;
use criterion::Criterion;
use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};

const REQUESTS: usize = 10_000;

struct Link {
    stream: TcpStream,
    reader: BufReader<TcpStream>,
    line: String,
}

impl Link {
    fn request(&mut self, req: &[u8]) -> usize {
        self.stream.write_all(req).expect("send");
        self.line.clear();
        self.reader.read_line(&mut self.line).expect("reply")
    }
}

fn spawn_daemon(data: &Path) -> (Child, String) {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/test-loopback.toml");
    let mut child = Command::new(env!("CARGO_BIN_EXE_cellcal"))
        .args(["run", "--listen", "127.0.0.1:0", "--config"])
        .arg(config)
        .arg("--data-dir")
        .arg(data)
        .env("RUST_LOG", "warn,cellcal=info")
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .expect("spawn cellcal");
    let stderr = child.stderr.take().expect("stderr");
    let mut lines = BufReader::new(stderr).lines();
    let addr = loop {
        let line = lines.next().expect("daemon exited").expect("stderr");
        if let Some(rest) = line
            .rsplit("listening on ")
            .next()
            .filter(|_| line.contains("listening on "))
        {
            break rest.split_whitespace().next().unwrap_or("").to_string();
        }
    };
    // Keep draining the daemon's log so it never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    (child, addr)
}

fn vm_rss_kb(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

fn percentile(sorted: &[i64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted.get(i).copied().unwrap_or(0) as f64 / 1e3
}

fn main() {
    let dir = std::env::temp_dir().join(format!("cellcal-bench-{}", std::process::id()));
    let (mut child, addr) = spawn_daemon(&dir);
    let stream = TcpStream::connect(&addr).expect("connect");
    stream.set_nodelay(true).expect("nodelay");
    let mut link = Link {
        reader: BufReader::new(stream.try_clone().expect("clone")),
        stream,
        line: String::new(),
    };
    link.request(b"HELLO 1\n");
    assert!(
        link.line.starts_with("OK HELLO"),
        "handshake: {:?}",
        link.line
    );
    link.request(b"PING\n");
    println!("reply to PING: {:?}", link.line.trim_end());
    assert_eq!(link.line.trim_end(), "OK PONG", "the engine answers PING");
    for _ in 0..500 {
        link.request(b"PING\n");
    }
    let mut rtt: Vec<i64> = (0..REQUESTS)
        .map(|_| {
            let t0 = monotonic_now();
            link.request(b"PING\n");
            monotonic_now() - t0
        })
        .collect();
    rtt.sort_unstable();
    let (p50, p99, max) = (
        percentile(&rtt, 0.50),
        percentile(&rtt, 0.99),
        percentile(&rtt, 1.0),
    );
    println!(
        "PING round trip over {REQUESTS}: p50 {p50:.1} µs, p99 {p99:.1} µs, max {max:.1} µs, p99-p50 {:.1} µs",
        p99 - p50
    );
    match vm_rss_kb(child.id()) {
        Some(kb) => println!("daemon VmRSS after {REQUESTS} requests: {kb} kB"),
        None => println!("daemon VmRSS: not readable"),
    }
    let mut c = Criterion::default().configure_from_args();
    c.bench_function("ping_round_trip_loopback", |b| {
        b.iter(|| link.request(b"PING\n"))
    });
    c.final_summary();
    let _ = child.kill();
    let _ = child.wait();
    let _ = std::fs::remove_dir_all(&dir);
}
