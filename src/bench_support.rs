//! Worlds for the benchmarks: a fleet of aircraft that stays airborne, stepped either through
//! the ECS schedule or by a hand-written struct-of-arrays loop with the same kernel and the
//! same terrain look-ups. Public so `benches/` and the tests share one definition.

use crate::aircraft::dynamics::{GlideParams, GliderState, clamp_bank, fly};
use crate::aircraft::{
    AircraftId, AircraftSpawn, AircraftTable, AircraftType, Goal, spawn_aircraft,
};
use crate::app::DeadstickPlugins;
use crate::scenario::ControllerSpec;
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
                health: 1,
                controller: ControllerSpec::Constant(bank),
                id: AircraftId {
                    group: 0,
                    index: i as u32,
                },
                rng_seed: i as u64,
                surface: 0,
            },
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

/// The same fleet as plain arrays: the hand-written baseline.
pub struct SoaFleet {
    /// East, m.
    pub x: Vec<f32>,
    /// North, m.
    pub y: Vec<f32>,
    /// Up, m.
    pub z: Vec<f32>,
    /// cos θ.
    pub cx: Vec<f32>,
    /// sin θ.
    pub sy: Vec<f32>,
    /// Bank command, rad.
    pub bank: Vec<f32>,
    /// Terrain under each aircraft.
    pub surface: Vec<u8>,
    /// Still flying (f_constr holds).
    pub alive: Vec<bool>,
    /// Below the tallest obstacle (would need the swept check).
    pub low: Vec<bool>,
}

impl SoaFleet {
    /// The bench fleet of `n` aircraft.
    pub fn new(n: usize) -> Self {
        let f = bench_fleet(n);
        SoaFleet {
            x: f.iter().map(|a| a.0.pos.x).collect(),
            y: f.iter().map(|a| a.0.pos.y).collect(),
            z: f.iter().map(|a| a.0.pos.z).collect(),
            cx: f.iter().map(|a| a.0.dir.x).collect(),
            sy: f.iter().map(|a| a.0.dir.y).collect(),
            bank: f.iter().map(|a| a.1.to_radians()).collect(),
            surface: vec![0; n],
            alive: vec![true; n],
            low: vec![false; n],
        }
    }

    /// One step: clamp, kernel, tile look-up, f_constr — what the ECS step does per aircraft.
    pub fn step(&mut self, grid: &MapGrid, p: &GlideParams, dt: f32, z_max: f32) {
        let n = self.x.len();
        let ext = grid.extent;
        let hmax = grid.data.max_obstacle_height;
        let (x, y, z, cx, sy) = (
            &mut self.x[..n],
            &mut self.y[..n],
            &mut self.z[..n],
            &mut self.cx[..n],
            &mut self.sy[..n],
        );
        let (bank, surface, alive, low) = (
            &self.bank[..n],
            &mut self.surface[..n],
            &mut self.alive[..n],
            &mut self.low[..n],
        );
        for i in 0..n {
            if !alive[i] {
                continue;
            }
            let b = clamp_bank(bank[i], p.bank_limit);
            let (nx, ny, nz, ncx, nsy) = fly(x[i], y[i], z[i], cx[i], sy[i], b, p, dt);
            x[i] = nx;
            y[i] = ny;
            z[i] = nz;
            cx[i] = ncx;
            sy[i] = nsy;
            surface[i] = grid.data.kinds[grid.cell_clamped(nx, ny)];
            low[i] = nz < hmax;
            alive[i] = nx >= 0.0 && nx < ext && ny >= 0.0 && ny < ext && nz > 0.0 && nz <= z_max;
        }
    }
}
