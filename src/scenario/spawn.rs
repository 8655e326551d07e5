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
use crate::sites::{
    Catalogue, Feasibility, LandingSite, Rechoose, Site, SiteCatalogue, catalogue,
    choose_or_longest, goal_feasibility, goal_strips,
};
use crate::terrain::{MapGrid, MapId, TerrainKind, generate, poi, spawn_map};
use bevy_ecs::prelude::*;
use glam::{Vec2, Vec3};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use std::sync::Arc;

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
        GoalSpec::BestReachable { .. } => {
            return Err(format!(
                "`BestReachable` is chosen per aircraft when a scenario is run (`engine run`); \
                 this needs one fixed goal on map `{}` (Poi, Tile or Metres)",
                grid.name
            ));
        }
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
    /// Resolved goal per group (`None` for a goal chosen per aircraft: `BestReachable`).
    pub goals: Vec<Option<Goal>>,
    /// The landing-site catalogue of each group's map and aircraft (what its `BestReachable`
    /// choices and feasibility came from).
    pub catalogues: Vec<Arc<SiteCatalogue>>,
    /// Aircraft spawned.
    pub aircraft: usize,
}

/// One aircraft before it is spawned: its start, goal, feasibility and chosen site.
struct Trial {
    start: GliderState,
    goal: Goal,
    feasibility: Feasibility,
    site: Option<Site>,
}

/// The site catalogues of a scenario, one per (map, aircraft parameters), built on first use.
#[derive(Default)]
struct Catalogues(
    Vec<(
        usize,
        crate::aircraft::dynamics::GlideParams,
        Arc<SiteCatalogue>,
    )>,
);

impl Catalogues {
    fn get(
        &mut self,
        mi: usize,
        grid: &MapGrid,
        p: &crate::aircraft::dynamics::GlideParams,
        o: &crate::sites::SiteOptions,
    ) -> &Arc<SiteCatalogue> {
        let i = match self.0.iter().position(|(m, q, _)| *m == mi && q == p) {
            Some(i) => i,
            None => {
                self.0.push((mi, *p, Arc::new(catalogue(grid, p, o))));
                self.0.len() - 1
            }
        };
        &self.0[i].2
    }
}

/// The trials of group `gi`: starts, goals (fixed, or chosen per aircraft) and feasibility.
fn group_trials(
    s: &Scenario,
    gi: usize,
    grid: &MapGrid,
    cat: &SiteCatalogue,
    fixed: Option<Goal>,
    goal_field: &str,
) -> Result<Vec<Trial>, ScenarioError> {
    let g = &s.groups[gi];
    let p = g.aircraft.params();
    let (so, ro) = (&s.landing.sites, &s.landing.reach);
    let rank = match g.goal.as_ref().unwrap_or(&s.goal) {
        GoalSpec::BestReachable { rank, .. } => Some(*rank),
        _ => None,
    };
    if rank.is_some() && cat.sites.is_empty() {
        return Err(s.invalid(
            goal_field,
            format!(
                "map `{}` has no admissible landing site for `BestReachable` (surfaces {:?}, \
                 strips of at least the {:.0} m ground roll + {} m, clear approaches)",
                grid.name,
                so.surfaces,
                p.roll_distance(),
                so.roll_margin_m
            ),
        ));
    }
    // A fixed goal's own strips, once for the group.
    let own = fixed.map_or_else(Vec::new, |goal| {
        goal_strips(grid, goal.pos, goal.field, &p, so)
    });
    let trials = (0..g.count)
        .into_par_iter()
        .map(|i| {
            let start = sample_start(s, gi, i, grid.tile_m);
            match (rank, fixed) {
                (Some(rank), _) => {
                    // Some site holds the roll in still air; in a wind none may: then the
                    // best effort is the longest strip, recorded as infeasible.
                    let (site, feasibility) = choose_or_longest(cat, &start, &p, ro, rank)
                        .expect("the catalogue is not empty");
                    Trial {
                        start,
                        goal: Goal {
                            pos: site.aim(),
                            field: site.field,
                        },
                        feasibility,
                        site: Some(site),
                    }
                }
                (None, Some(goal)) => Trial {
                    start,
                    goal,
                    feasibility: goal_feasibility(cat, &own, goal.field, &start, &p, ro),
                    site: None,
                },
                (None, None) => unreachable!("a fixed goal is resolved before its trials"),
            }
        })
        .collect();
    Ok(trials)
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
    let mut catalogues = Vec::with_capacity(s.groups.len());
    let mut trials = Vec::with_capacity(s.groups.len());
    let mut cats = Catalogues::default();
    let mut rechoose: Vec<Option<Rechoose>> = Vec::with_capacity(s.groups.len());
    for (gi, g) in s.groups.iter().enumerate() {
        let mi = s
            .map_index(g)
            .ok_or_else(|| s.invalid(&format!("groups[{gi}].map"), "no such map"))?;
        let (spec, field) = match &g.goal {
            Some(goal) => (goal, format!("groups[{gi}].goal")),
            None => (&s.goal, "goal".to_string()),
        };
        let fixed = if spec.per_aircraft() {
            None
        } else {
            Some(resolve_goal(&grids[mi], spec).map_err(|m| s.invalid(&field, m))?)
        };
        let cat = cats.get(mi, &grids[mi], &g.aircraft.params(), &s.landing.sites);
        rechoose.push(match spec {
            GoalSpec::BestReachable {
                rank,
                recheck_s,
                commit_m,
            } if *recheck_s > 0.0 => Some(Rechoose {
                every_steps: ((*recheck_s / s.limits.dt_s).round() as u64).max(1),
                commit_m: *commit_m,
                rank: *rank,
                reach: s.landing.reach,
                catalogue: Arc::clone(cat),
                changes: 0,
            }),
            _ => None,
        });
        trials.push(group_trials(s, gi, &grids[mi], cat, fixed, &field)?);
        goals.push(fixed);
        catalogues.push(Arc::clone(cat));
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
        let tile_m = tiles_m[mi];
        let size = s.maps[mi].terrain.size as i32;
        let inv = 1.0 / tile_m;
        let kinds = &kinds[mi];
        let group_key = crate::seed::key(&g.name);
        let group_trials = &trials[gi];
        let batch: Vec<_> = (0..g.count)
            .map(|i| {
                let t = &group_trials[i as usize];
                let st = t.start;
                let goal = t.goal;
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
                (a.bundle(), Health::new(g.health), t.feasibility)
            })
            .collect();
        let spawned = world.spawn_batch(batch).collect::<Vec<Entity>>();
        for (&e, t) in spawned.iter().zip(group_trials) {
            if let Some(site) = t.site {
                world
                    .entity_mut(e)
                    .insert((LandingSite(site), Catalogue(Arc::clone(&catalogues[gi]))));
                if let Some(r) = &rechoose[gi] {
                    world.entity_mut(e).insert(r.clone());
                }
            }
        }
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
    world.insert_resource(crate::sites::CatalogueOptions(s.landing.sites.clone()));
    world.insert_resource(GroupNames(
        s.groups.iter().map(|g| g.name.clone()).collect(),
    ));
    Ok(Spawned {
        maps,
        goals,
        catalogues,
        aircraft: total,
    })
}
