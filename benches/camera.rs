//! Criterion bench: one 800 × 800 camera frame cut from the default map's base image at
//! altitudes from 50 m to 1 000 m (one core), and the base image itself (rendered once per map).
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use deadstick::bench_support::bench_map;
use deadstick::vision::{render_base, render_frame};
use glam::Vec2;
use std::hint::black_box;

fn camera(c: &mut Criterion) {
    let grid = bench_map();
    let base = render_base(&grid, 16);
    let mut g = c.benchmark_group("camera_frame_800");
    let mut out = Vec::new();
    for z in [50.0f32, 250.0, 500.0, 1000.0] {
        g.bench_with_input(BenchmarkId::from_parameter(z as u32), &z, |b, &z| {
            b.iter(|| {
                render_frame(
                    &base,
                    &grid,
                    Vec2::new(2048.0, 2048.0),
                    z,
                    30.0,
                    800,
                    800,
                    &[],
                    &mut out,
                );
                black_box(&out);
            })
        });
    }
    g.finish();
    let mut g = c.benchmark_group("base_image");
    g.sample_size(10);
    g.bench_function("4096", |b| b.iter(|| black_box(render_base(&grid, 16))));
    g.finish();
}

criterion_group!(benches, camera);
criterion_main!(benches);
