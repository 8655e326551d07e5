//! Criterion benches: one full sim step (dynamics, collision, damage, termination) through the
//! ECS for 1, 100, 1 000 and 100 000 aircraft with the single- and multi-threaded executors,
//! the hand-written struct-of-arrays loop beside it, and map generation.
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use deadstick::bench_support::{SoaFleet, bench_map, bench_params, ecs_steps, ecs_world};
use deadstick::terrain::{TerrainParams, generate};
use std::hint::black_box;

fn step(c: &mut Criterion) {
    let mut g = c.benchmark_group("sim_step");
    for &n in &[1usize, 100, 1_000, 100_000] {
        g.throughput(Throughput::Elements(n as u64));
        for threads in [1usize, 2] {
            let mut app = ecs_world(n, threads);
            g.bench_with_input(
                BenchmarkId::new(format!("ecs_{threads}t"), n),
                &n,
                |b, _| b.iter(|| ecs_steps(&mut app, 1)),
            );
        }
        let grid = bench_map();
        let p = bench_params();
        let mut soa = SoaFleet::new(n);
        g.bench_with_input(BenchmarkId::new("soa_1t", n), &n, |b, _| {
            b.iter(|| soa.step(&grid, &p, 1.0, 1024.0))
        });
    }
    g.finish();
}

fn mapgen(c: &mut Criterion) {
    let mut g = c.benchmark_group("map_generation");
    g.sample_size(20);
    for size in [256u32, 1024] {
        let p = TerrainParams {
            size,
            ..Default::default()
        };
        g.bench_with_input(BenchmarkId::from_parameter(size), &size, |b, _| {
            b.iter(|| black_box(generate(&p, 7)))
        });
    }
    g.finish();
}

criterion_group!(benches, step, mapgen);
criterion_main!(benches);
