//! Worlds for the benchmarks: a fleet of aircraft that stays airborne, stepped either through
//! the ECS schedule or by a hand-written struct-of-arrays loop with the same kernel and the
//! same terrain look-ups. Public so `benches/` and the tests share one definition.

use crate::aircraft::dynamics::{GlideParams, GliderState, Phase};
use crate::aircraft::lanes::{self, LaneCtx, Lanes};
use crate::aircraft::{
    AircraftId, AircraftSpawn, AircraftTable, AircraftType, ControlInput, GlideAux, Goal,
    StepFlags, Surface, spawn_aircraft,
};
use crate::app::DeadstickPlugins;
use crate::plugins::constant::ConstantConfig;
use crate::sim::{SimConfig, SimSchedule};
use crate::terrain::{MapGrid, MapId, TerrainParams, generate, spawn_map};
use bevy_app::App;
use glam::{Vec2, Vec3};
use rand::{RngExt, SeedableRng};

/// Glide parameters of the bench fleet: the paper's aircraft with a tiny sink, so the fleet
/// stays airborne for any number of steps (the arithmetic per step is the same).
pub fn bench_params() -> GlideParams {
    GlideParams {
        sink_rate: 1e-4,
        ..Default::default()
    }
}

/// Start states and bank commands of `n` aircraft (seeded): circling well inside the map.
pub fn bench_fleet(n: usize) -> Vec<(GliderState, f32)> {
    let mut r = rand_pcg::Pcg64Mcg::seed_from_u64(17);
    (0..n)
        .map(|_| {
            let x = 1200.0 + 1700.0 * r.random::<f32>();
            let y = 1200.0 + 1700.0 * r.random::<f32>();
            let z = 300.0 + 700.0 * r.random::<f32>();
            let th = std::f32::consts::TAU * r.random::<f32>();
            let bank =
                (10.0 + 30.0 * r.random::<f32>()) * if r.random::<bool>() { 1.0 } else { -1.0 };
            (GliderState::new(Vec3::new(x, y, z), th), bank)
        })
        .collect()
}

/// The default 256 × 256 map (seed 7).
pub fn bench_map() -> MapGrid {
    let p = TerrainParams::default();
    MapGrid::new("bench", 7, &p, generate(&p, 7))
}

/// An engine app holding the bench fleet, ready for `world.run_schedule(SimSchedule)`.
pub fn ecs_world(n: usize, threads: usize) -> App {
    let mut app = App::new();
    app.add_plugins(DeadstickPlugins {
        sim: SimConfig {
            max_steps: u64::MAX,
            threads,
            ..Default::default()
        },
    });
    app.finish();
    app.cleanup();
    let w = app.world_mut();
    spawn_map(w, MapId(0), bench_map(), false);
    w.resource_mut::<AircraftTable>().0.push(bench_params());
    for (i, (s, bank)) in bench_fleet(n).into_iter().enumerate() {
        spawn_aircraft(
            w,
            AircraftSpawn {
                state: s,
                ty: AircraftType(0),
                map: MapId(0),
                goal: Goal {
                    pos: Vec2::ZERO,
                    field: 0,
                },
                id: AircraftId {
                    group: 0,
                    index: i as u32,
                },
                rng_seed: i as u64,
                surface: 0,
            },
            ConstantConfig::new(bank),
        );
    }
    app
}

/// Runs `steps` sim steps on an app from [`ecs_world`].
pub fn ecs_steps(app: &mut App, steps: usize) {
    let w = app.world_mut();
    for _ in 0..steps {
        w.run_schedule(SimSchedule);
    }
}

/// The same fleet as plain arrays: the hand-written baseline. It runs the very batch kernel
/// the ECS runs ([`lanes::advance`]: glide step, tile look-up, bounds check), on `Vec`s.
pub struct SoaFleet {
    /// East, m.
    pub x: Vec<f32>,
    /// North, m.
    pub y: Vec<f32>,
    /// Up, m.
    pub z: Vec<f32>,
    /// cos θ.
    pub dx: Vec<f32>,
    /// sin θ.
    pub dy: Vec<f32>,
    /// Phase.
    pub phase: Vec<Phase>,
    /// Scalar-kernel state.
    pub aux: Vec<GlideAux>,
    /// Bank commands, rad.
    pub cmd: Vec<ControlInput>,
    /// Terrain under each aircraft.
    pub surface: Vec<Surface>,
    /// Step flags.
    pub flags: Vec<StepFlags>,
}

impl SoaFleet {
    /// The bench fleet of `n` aircraft.
    pub fn new(n: usize) -> Self {
        let f = bench_fleet(n);
        SoaFleet {
            x: f.iter().map(|a| a.0.pos.x).collect(),
            y: f.iter().map(|a| a.0.pos.y).collect(),
            z: f.iter().map(|a| a.0.pos.z).collect(),
            dx: f.iter().map(|a| a.0.dir.x).collect(),
            dy: f.iter().map(|a| a.0.dir.y).collect(),
            phase: vec![Phase::Flying; n],
            aux: vec![GlideAux::default(); n],
            cmd: f
                .iter()
                .map(|a| ControlInput {
                    bank: a.1.to_radians(),
                })
                .collect(),
            surface: vec![Surface(0); n],
            flags: vec![StepFlags::empty(); n],
        }
    }

    /// One step of the whole fleet.
    pub fn step(&mut self, grid: &MapGrid, p: &GlideParams, dt: f32, z_max: f32) {
        let ctx = LaneCtx::for_map(grid, p, dt, z_max);
        lanes::advance(
            &ctx,
            Lanes {
                x: &mut self.x,
                y: &mut self.y,
                z: &mut self.z,
                dx: &mut self.dx,
                dy: &mut self.dy,
                phase: &mut self.phase,
                aux: &mut self.aux,
                cmd: &self.cmd,
                surface: &mut self.surface,
                flags: &mut self.flags,
            },
        );
    }
}

/// Median of a sample (the benches quote medians: the machines are shared and noisy).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}
