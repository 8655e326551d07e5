//! Criterion bench: the landing-site catalogue of a 256² and a 1024² map (computed once per
//! map), and the reachability of every site of the 256² catalogue (the target is under 50 µs
//! per aircraft for 100 sites), in still air and in a 8 m/s wind: from one aircraft 420 m up
//! in the middle of the sites (a hard case: most sites are near, reachable and need the
//! too-high test), and from 64 aircraft drawn in the `anywhere` scenario's start box (118 of
//! the map's 128 tiles either side of its middle, 64–480 m up; divide by 64), with the map's
//! edge kept (as `reach_all` does) and left out. Then path guidance (the scripted
//! controller's decisions, `plugins/scripted/path.rs`): 16 of those aircraft each flown to
//! touchdown on the site `BestReachable(rank: Margin)` chooses for it, decision by decision
//! with the kernel, in still air and in the wind (divide by the decisions printed).
use criterion::{Criterion, criterion_group, criterion_main};
use deadstick::aircraft::dynamics::{GlideParams, GliderState, Phase, step};
use deadstick::plugins::scripted::ScriptedConfig;
use deadstick::plugins::scripted::path::{PathGuide, path_bank};
use deadstick::sites::reach::{Aircraft, reach_from};
use deadstick::sites::{Rank, ReachOptions, SiteOptions, catalogue, choose_or_longest, reach_all};
use deadstick::terrain::{MapGrid, TerrainParams, generate};
use glam::{Vec2, Vec3};
use std::hint::black_box;

fn map(size: u32) -> MapGrid {
    let t = TerrainParams {
        size,
        tile_entities: false,
        ..Default::default()
    };
    MapGrid::new("bench", 7, &t, generate(&t, 7))
}

fn sites(c: &mut Criterion) {
    let p = GlideParams::default();
    let o = SiteOptions::default();
    let mut g = c.benchmark_group("site_catalogue");
    g.sample_size(20);
    for size in [256u32, 1024] {
        let grid = map(size);
        g.bench_function(format!("{size}"), |b| {
            b.iter(|| black_box(catalogue(&grid, &p, &o)))
        });
    }
    g.finish();
    let grid = map(256);
    let cat = catalogue(&grid, &p, &o);
    let s = GliderState::new(Vec3::new(1200.0, 2900.0, 420.0), 0.7);
    let r = ReachOptions::default();
    let mut g = c.benchmark_group(format!("reach_{}_sites", cat.sites.len()));
    g.bench_function("calm", |b| {
        b.iter(|| black_box(reach_all(&cat, &s, &p, &r)))
    });
    let windy = GlideParams {
        wind: Vec2::new(-6.0, 5.3),
        ..p
    };
    g.bench_function("wind_8", |b| {
        b.iter(|| black_box(reach_all(&cat, &s, &windy, &r)))
    });
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    let mut uniform = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 40) as f32 / (1u64 << 24) as f32
    };
    let size = grid.extent;
    let starts: Vec<GliderState> = (0..64)
        .map(|_| {
            // `anywhere.ron`'s box: 118 of the map's 128 tiles either side of the middle.
            let xy = |u: f32| size * (0.5 + (u - 0.5) * 118.0 / 128.0);
            let pos = Vec3::new(xy(uniform()), xy(uniform()), 64.0 + 416.0 * uniform());
            GliderState::new(pos, uniform() * std::f32::consts::TAU)
        })
        .collect();
    g.bench_function("calm_64_starts", |b| {
        b.iter(|| {
            for s in &starts {
                black_box(reach_all(&cat, s, &p, &r));
            }
        })
    });
    g.bench_function("wind_8_64_starts", |b| {
        b.iter(|| {
            for s in &starts {
                black_box(reach_all(&cat, s, &windy, &r));
            }
        })
    });
    // The same verdicts with the map's edge left out (`reach_all` keeps the paths on the
    // map): what the edge check costs, side by side.
    let edgeless = |p: &GlideParams| {
        for s in &starts {
            let a = Aircraft::new(s, p, &r);
            for site in &cat.sites {
                black_box(reach_from(&a, site, p, site.kind.roll_friction(), &r));
            }
        }
    };
    g.bench_function("calm_64_starts_edge_left_out", |b| b.iter(|| edgeless(&p)));
    g.bench_function("wind_8_64_starts_edge_left_out", |b| {
        b.iter(|| edgeless(&windy))
    });
    g.finish();

    // Path guidance: each of 16 starts flown to touchdown on the site chosen for it.
    let cfg = ScriptedConfig::default();
    let mut g = c.benchmark_group("path_guidance_16_flights");
    g.sample_size(10);
    for (name, p) in [("calm", p), ("wind_8", windy)] {
        let flights: Vec<(GliderState, PathGuide)> = starts
            .iter()
            .take(16)
            .map(|s| {
                let (best, _) =
                    choose_or_longest(&cat, s, &p, &r, Rank::Margin).expect("a catalogue");
                let guide = PathGuide {
                    aim_beyond: true,
                    ..PathGuide::new(
                        best.threshold(),
                        best.dir(),
                        best.length_m,
                        best.final_room_m,
                        best.kind.roll_friction(),
                        1.0,
                        grid.extent,
                    )
                };
                (*s, guide)
            })
            .collect();
        let fly = |(mut s, mut guide): (GliderState, PathGuide)| {
            let mut decisions = 0u32;
            while s.phase == Phase::Flying && decisions < 1200 {
                let bank = path_bank(&s, &mut guide, &p, &cfg, 1.0);
                s = step(&s, bank, &p, 1.0, 1.0);
                decisions += 1;
            }
            decisions
        };
        let decisions: u32 = flights.iter().map(|f| fly(*f)).sum();
        println!("path_guidance_16_flights/{name}: {decisions} decisions");
        g.bench_function(name, |b| {
            b.iter(|| {
                for f in &flights {
                    black_box(fly(*f));
                }
            })
        });
    }
    g.finish();
}

criterion_group!(benches, sites);
criterion_main!(benches);
