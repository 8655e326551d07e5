//! Spawning a validated scenario into a world: maps first (generated in parallel), then goals
//! (resolved per map, PoI or given), then every aircraft group.
//!
//! Starts are drawn from a random stream keyed by (scenario seed, index within the group), not
//! by the group, so two groups with the same start distribution fly the very same starts: the
//! controllers of a comparison see identical trials.

use super::{GoalSpec, HeadingSpec, Scenario, ScenarioError};
use crate::aircraft::dynamics::GliderState;
use crate::aircraft::{AircraftId, AircraftSpawn, AircraftTable, AircraftType, Goal};
use crate::health::{Health, SharedDestruction};
use crate::seed::mix;
use crate::sim::GroupNames;
use crate::terrain::{MapGrid, MapId, TerrainKind, generate, poi, spawn_map};
use bevy_ecs::prelude::*;
use glam::{Vec2, Vec3};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;

/// Resolves a goal on a map; the error says why it cannot be used.
pub fn resolve_goal(grid: &MapGrid, spec: &GoalSpec) -> Result<Goal, String> {
    let pos = match spec {
        GoalSpec::Poi | GoalSpec::PoiAnyGrass => {
            let mask = grid.grass_mask();
            let n = grid.size as usize;
            let labels = (*spec == GoalSpec::Poi).then_some(&grid.data.fields[..]);
            let p = poi::pole_of_inaccessibility(&mask, labels, n, n)
                .ok_or_else(|| format!("map `{}` has no grass for a PoI goal", grid.name))?;
            let (cx, cy) = p.centre_tiles();
            Vec2::new(cx * grid.tile_m, cy * grid.tile_m)
        }
        GoalSpec::Tile(x, y) => grid.tile_centre(*x, *y),
        GoalSpec::Metres(x, y) => Vec2::new(*x, *y),
    };
    if !grid.contains(pos.x, pos.y) {
        return Err(format!(
            "goal ({}, {}) m is outside map `{}`",
            pos.x, pos.y, grid.name
        ));
    }
    let kind = grid.kind_at(pos.x, pos.y);
    if kind == TerrainKind::Water {
        return Err(format!(
            "goal ({:.0}, {:.0}) m is in water on map `{}`: nowhere to land",
            pos.x, pos.y, grid.name
        ));
    }
    Ok(Goal {
        pos,
        field: grid.field_at(pos.x, pos.y),
    })
}

const SALT_START: u64 = 0x5354_4152_5400_0001;
const SALT_AIRCRAFT: u64 = 0x4149_5243_5246_0002;

/// The start state of aircraft `index` of a group with this start distribution.
pub fn sample_start(s: &Scenario, group: usize, index: u32, tile_m: f32) -> GliderState {
    let g = &s.groups[group];
    sample_start_in(
        &g.start,
        g.start_seed.unwrap_or(s.seed),
        index as u64,
        tile_m,
    )
}

/// Start `index` of the stream `base` from the start distribution `st`: the draws of
/// [`sample_start`], for callers that keep their own streams (the vector environment keys one
/// per environment).
pub fn sample_start_in(st: &super::StartSpec, base: u64, index: u64, tile_m: f32) -> GliderState {
    let mut r = Pcg64Mcg::seed_from_u64(mix(base ^ SALT_START, index));
    let (cx, cy, cz) = st.centre_tiles;
    let (hx, hy) = st.half_xy_tiles;
    let x = (cx + hx * (2.0 * r.random::<f32>() - 1.0)) * tile_m;
    let y = (cy + hy * (2.0 * r.random::<f32>() - 1.0)) * tile_m;
    let z = (cz - st.depth_tiles * r.random::<f32>()) * tile_m;
    let u = r.random::<f32>();
    let heading = match st.heading_deg {
        HeadingSpec::Fixed(h) => h,
        HeadingSpec::Uniform(a, b) => a + (b - a) * u,
    };
    GliderState::new(Vec3::new(x, y, z), heading.to_radians())
}

/// What spawning produced.
#[derive(Clone, Debug)]
pub struct Spawned {
    /// Map entities in scenario order.
    pub maps: Vec<Entity>,
    /// Resolved goal per group.
    pub goals: Vec<Goal>,
    /// Aircraft spawned.
    pub aircraft: usize,
}

/// Spawns the scenario's maps and aircraft into `world`.
pub fn spawn_scenario(world: &mut World, s: &Scenario) -> Result<Spawned, ScenarioError> {
    super::memory::check(s)?;
    let grids: Vec<MapGrid> = s
        .maps
        .par_iter()
        .map(|m| MapGrid::new(&m.name, m.seed, &m.terrain, generate(&m.terrain, m.seed)))
        .collect();
    let mut goals = Vec::with_capacity(s.groups.len());
    for (gi, g) in s.groups.iter().enumerate() {
        let mi = s
            .map_index(g)
            .ok_or_else(|| s.invalid(&format!("groups[{gi}].map"), "no such map"))?;
        let (spec, field) = match &g.goal {
            Some(goal) => (goal, format!("groups[{gi}].goal")),
            None => (&s.goal, "goal".to_string()),
        };
        goals.push(resolve_goal(&grids[mi], spec).map_err(|m| s.invalid(&field, m))?);
    }
    if s.shared_crop_destruction {
        world.init_resource::<SharedDestruction>();
    }
    let tile_entities: Vec<bool> = s.maps.iter().map(|m| m.terrain.tile_entities).collect();
    let tiles_m: Vec<f32> = grids.iter().map(|g| g.tile_m).collect();
    let kinds: Vec<Vec<u8>> = grids.iter().map(|g| g.data.kinds.clone()).collect();
    let maps: Vec<Entity> = grids
        .into_iter()
        .enumerate()
        .map(|(i, grid)| spawn_map(world, MapId(i as u16), grid, tile_entities[i]))
        .collect();
    let mut total = 0usize;
    for (gi, g) in s.groups.iter().enumerate() {
        let mi = s.map_index(g).unwrap_or(0);
        let ty = {
            let mut table = world.get_resource_or_init::<AircraftTable>();
            table.0.push(g.aircraft.params());
            AircraftType((table.0.len() - 1) as u16)
        };
        let goal = goals[gi];
        let tile_m = tiles_m[mi];
        let size = s.maps[mi].terrain.size as i32;
        let inv = 1.0 / tile_m;
        let kinds = &kinds[mi];
        let group_key = crate::seed::key(&g.name);
        let batch: Vec<_> = (0..g.count)
            .map(|i| {
                let st = sample_start(s, gi, i, tile_m);
                let ix = ((st.pos.x * inv) as i32).clamp(0, size - 1);
                let iy = ((st.pos.y * inv) as i32).clamp(0, size - 1);
                let surface = kinds[(iy * size + ix) as usize];
                let a = AircraftSpawn {
                    state: st,
                    ty,
                    map: MapId(mi as u16),
                    goal,
                    id: AircraftId {
                        group: gi as u16,
                        index: i,
                    },
                    // Keyed by the group's name (for a matrix cell: condition, controller
                    // and seed) and the trial index, so a trial flies the same whatever
                    // other groups the scenario holds or in which order.
                    rng_seed: mix(s.seed ^ SALT_AIRCRAFT, mix(group_key, i as u64)),
                    surface,
                };
                (a.bundle(), Health::new(g.health))
            })
            .collect();
        let spawned = world.spawn_batch(batch).collect::<Vec<Entity>>();
        // Each controller plugin and the camera attach their own components.
        for &e in &spawned {
            g.controller.attach(&mut world.entity_mut(e));
        }
        if let Some(cam) = &g.camera {
            for &e in &spawned {
                world.entity_mut(e).insert((
                    crate::vision::Camera(cam.clone()),
                    crate::vision::CameraImage::default(),
                ));
            }
        }
        total += g.count as usize;
    }
    let camera_maps: Vec<u16> = s
        .groups
        .iter()
        .filter(|g| g.camera.is_some())
        .filter_map(|g| s.map_index(g).map(|m| m as u16))
        .collect();
    if !camera_maps.is_empty() {
        crate::vision::prepare_base_images(world, &camera_maps);
    }
    world.insert_resource(GroupNames(
        s.groups.iter().map(|g| g.name.clone()).collect(),
    ));
    Ok(Spawned {
        maps,
        goals,
        aircraft: total,
    })
}
