//! Shared helpers for the integration tests: a real headless App, hand-made maps, and a
//! scratch folder per test, removed when the test passes and kept when it fails, so that
//! what the run wrote can be read (the golden test prints where its produced file lies).
#![allow(dead_code)]

use deadstick::aircraft::{AircraftId, AircraftSpawn, AircraftTable, spawn_aircraft};
use deadstick::app::DeadstickPlugins;
use deadstick::health::Health;
use deadstick::prelude::*;
use deadstick::scenario::ControllerSpec;
use deadstick::terrain::{MapData, ObstacleData, TerrainParams, spawn_map};
use std::ffi::OsStr;
use std::ops::Deref;
use std::path::{Path, PathBuf};

/// forest_oob's forest_b map as a scenario's `MapSpec` (RON): a forest-heavy map whose goal
/// field's every approach that starts on the map crosses trees, so its strips have displaced
/// thresholds.
pub const FOREST_B: &str = "MapSpec(name: \"forest_b\", seed: 2002, terrain: TerrainParams(
        prior: FieldPrior(grass: 0.2, orchard: 0.15, crops: 0.15, forest: 0.5),
        water_threshold: -0.3))";

/// A headless engine app (single thread) with a step limit.
pub fn test_app(max_steps: u64) -> App {
    let mut app = App::new();
    app.add_plugins(DeadstickPlugins {
        sim: SimConfig {
            max_steps,
            steps_per_update: 1,
            threads: 1,
            ..Default::default()
        },
    });
    app.finish();
    app.cleanup();
    app
}

/// Runs `n` updates (one sim step each).
pub fn step(app: &mut App, n: usize) {
    for _ in 0..n {
        app.update();
    }
}

/// A `size`² map of 16 m tiles, all `fill`, one field, with the given obstacles.
pub fn flat_map(
    size: u32,
    fill: TerrainKind,
    obstacles: &[(u32, u32, ObstacleKind, f32)],
) -> MapGrid {
    let n = (size * size) as usize;
    let mut data = MapData {
        size,
        kinds: vec![fill as u8; n],
        fields: vec![0; n],
        cell_obstacle: vec![u32::MAX; n],
        obstacles: Vec::new(),
        max_obstacle_height: 0.0,
    };
    for &(x, y, kind, h) in obstacles {
        let cell = y * size + x;
        data.cell_obstacle[cell as usize] = data.obstacles.len() as u32;
        data.obstacles.push(ObstacleData {
            cell,
            kind,
            height: h,
        });
        data.max_obstacle_height = data.max_obstacle_height.max(h);
    }
    let params = TerrainParams {
        size,
        ..Default::default()
    };
    MapGrid::new("test", 0, &params, data)
}

/// Spawns `grid` as map 0 and returns its entity.
pub fn add_map(app: &mut App, grid: MapGrid) -> Entity {
    spawn_map(app.world_mut(), MapId(0), grid, false)
}

/// Spawns one aircraft with default glide parameters on map 0.
pub fn add_aircraft(
    app: &mut App,
    state: GliderState,
    controller: ControllerSpec,
    health: i32,
    index: u32,
) -> Entity {
    add_aircraft_with(
        app,
        state,
        controller,
        health,
        index,
        GlideParams::default(),
    )
}

/// Spawns one aircraft with the given glide parameters on map 0.
pub fn add_aircraft_with(
    app: &mut App,
    state: GliderState,
    controller: ControllerSpec,
    health: i32,
    index: u32,
    params: GlideParams,
) -> Entity {
    let w = app.world_mut();
    let ty = {
        let mut t = w.resource_mut::<AircraftTable>();
        t.0.push(params);
        AircraftType((t.0.len() - 1) as u16)
    };
    let e = spawn_aircraft(
        w,
        AircraftSpawn {
            state,
            ty,
            map: MapId(0),
            goal: Goal {
                pos: Vec2::new(0.0, 0.0),
                field: 0,
            },
            id: AircraftId { group: 0, index },
            rng_seed: index as u64,
            surface: 0,
        },
        Health::new(health),
    );
    controller.attach(&mut w.entity_mut(e));
    e
}

/// The outcome of an aircraft, panicking with a clear message if it has none yet.
pub fn outcome(app: &App, e: Entity) -> OutcomeRecord {
    *app.world()
        .get::<OutcomeRecord>(e)
        .expect("aircraft should have ended")
}

/// The kernel state of an aircraft, assembled from its columns.
pub fn state_of(app: &mut App, e: Entity) -> GliderState {
    let w = app.world_mut();
    let mut q = w.query::<deadstick::aircraft::KinematicsQuery>();
    deadstick::aircraft::glider_state(q.get(w, e).expect("aircraft"))
}

/// A scratch folder, `deadstick-KIND-PID-NAME` under the system's temporary folder. It is
/// removed on drop unless the thread is panicking (a failing test keeps it).
pub struct Scratch(PathBuf);

/// A fresh scratch folder for test `name` of the file `kind`: emptied, then created when
/// `create` (left absent otherwise, for the commands that must create it themselves).
pub fn scratch(kind: &str, name: &str, create: bool) -> Scratch {
    let d = std::env::temp_dir().join(format!("deadstick-{kind}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    if create {
        std::fs::create_dir_all(&d).expect("scratch folder");
    }
    Scratch(d)
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

impl Deref for Scratch {
    type Target = PathBuf;
    fn deref(&self) -> &PathBuf {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<OsStr> for Scratch {
    fn as_ref(&self) -> &OsStr {
        self.0.as_os_str()
    }
}
