//! Four-point Monte Carlo study speed: one noise level × 500 sample sets × 4 methods.
//! The full `cellcal evaluate four-point` (6 levels × 5000) is timed with `time` in
//! docs/parts/perf-fourpoint.md. Run:
//! `cargo bench --bench evaluate -- --warm-up-time 1 --measurement-time 3`.

use cellcal::eval::fourpoint::{run, NoiseLevel, PoseSet, Study};
use criterion::{black_box, criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let study = Study {
        samples: 500,
        seed: 1,
        levels: vec![NoiseLevel::new(0.02, 0.05)],
        pose_set: PoseSet::Table5,
    };
    let mut group = c.benchmark_group("evaluate");
    group.sample_size(10);
    group.bench_function("fourpoint/1-level-500-samples", |b| {
        b.iter(|| run(black_box(&study)))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
