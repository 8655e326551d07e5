//! A vector environment over one engine world: the core of the Python package (`python/`).
//!
//! [`VecEnv`] holds `n` environments. Each is one aircraft of a scenario group, flying in a
//! single bevy world with the group's map, goal, aircraft and health; its controller is
//! [`ControllerSpec::External`], so the bank comes from the caller. [`VecEnv::step`] writes
//! every running environment's bank into its `ControlInput`, runs the simulation schedule once
//! (dynamics, collision, damage, ground roll, termination: the very systems of `engine run`),
//! and writes observations, rewards and the termination and truncation flags into buffers the
//! caller owns. The Python side hands in its numpy arrays, so nothing is copied per step.
//!
//! * **Observation** of the version in [`EnvOptions::observation`]: v1
//!   ([`crate::observation::OBS_DIM`] floats,
//!   [`crate::observation::OBS_LAYOUT`]): x, y, z, θ, the goal-relative dx, dy, sin θ, cos θ
//!   and the previous applied bank (PAPER §3); v2 (80 floats, [`crate::observation::v2`]):
//!   egocentric, goal-relative, with the target field's geometry, the map edges and a terrain
//!   patch; v3 (88 floats, [`crate::observation::v3`]): v2 and the goal's landing strip.
//!   All come from the one builder the dataset and the learned controllers use, so they are
//!   the dataset's values bit for bit.
//!   With `camera`, [`VecEnv::step`] also
//!   renders each environment's downward frame (the group's `camera` settings) into an
//!   `n × height × width × 3` byte buffer.
//! * **Reward** ([`Reward`]): the paper's sparse reward (1 when the aircraft stops safely on
//!   the ground), or 1 only for a safe stop in the target field, or the sparse reward plus a
//!   potential-based shaping term (the decrease of the horizontal distance to the goal, per
//!   `scale_m` metres), which leaves the optimal policy unchanged.
//! * **Termination and truncation**: landing and crashing end an episode as *terminated*, and
//!   so does leaving f_constr (off the map or above the ceiling), a failure state of the task.
//!   Reaching the scenario's `limits.max_steps` (counted per episode, not on the world clock)
//!   *truncates* it (also when the episode terminates in that very step, as Gymnasium's
//!   `TimeLimit` does).
//! * **Auto-reset** ([`AutoReset`]) as in Gymnasium 1.x: with `NextStep` (Gymnasium's
//!   default), the step after an episode ended resets that environment (its action is
//!   ignored; reward 0, flags false, the observation is the new start). With `SameStep`, the
//!   ended environment is reset in the same step and its final observation is kept in
//!   [`VecEnv::final_obs`]. With `Disabled`, it waits for [`VecEnv::reset`] with a mask.
//! * **Starts**: environment `i`'s `k`-th episode starts at draw `k` of its own stream of the
//!   group's start distribution, keyed by its seed (`seed + i`, as Gymnasium seeds the
//!   copies of a vector environment, so `n` single environments seeded `seed + i` fly the
//!   very same episodes; see
//!   [`crate::scenario::sample_start_in`]), so a seeded reset gives the same episodes whatever
//!   the other environments do. [`VecEnv::reset`] also takes explicit starts (to replay a
//!   dataset's episodes).
//!
//! * **Goals**: the group's fixed goal (`Poi`, `Tile`, `Metres`) for every environment, or
//!   with `BestReachable` each episode's own, chosen at its start as `engine run` chooses it
//!   (the best reachable landing site of the map's catalogue by the goal's rank, or the
//!   longest strip as a best effort, [`crate::sites::choose_or_longest`]): the goal is the
//!   site's aim point in its field, the v3 observation describes that very strip, and
//!   [`VecEnv::goal`], [`VecEnv::site`] and [`VecEnv::feasibility`] report it. Re-choosing in
//!   flight (`recheck_s`) is left to `engine run`.
//!
//! [`VecEnv::ends`] lists the episodes that ended in the last step with their outcome,
//! success, distance to the goal and length.

mod options;

pub use options::{AutoReset, Buffers, EnvError, EnvOptions, EpisodeEnd, Reward};

use crate::aircraft::dynamics::{GlideParams, GliderState, Phase};
use crate::aircraft::lanes::applied_bank;
use crate::aircraft::{
    Active, AircraftId, AircraftSpawn, AircraftType, ControlInput, DirX, DirY, Goal, PosX, PosY,
    PosZ, spawn_aircraft,
};
use crate::app::{DeadstickPlugins, RunOptions, sim_config};
use crate::episode::{EndedThisStep, Outcome, OutcomeRecord, end_trial, trial_record};
use crate::health::{DestroyedCrops, Health};
use crate::observation::{ObsVersion, observation, v2};
use crate::scenario::{
    ControllerSpec, GoalSpec, Scenario, StartSpec, sample_start_in, spawn_scenario,
};
use crate::seed::mix;
use crate::sim::SimSchedule;
use crate::sites::{Feasibility, LandingSite, Rank, ReachOptions, Site, SiteCatalogue};
use crate::terrain::{MapGrid, MapId};
use crate::vision::{BaseImage, BaseImages, CameraSpec, render_frame};
use bevy_app::App;
use bevy_ecs::prelude::*;
use bevy_ecs::query::QueryState;
use glam::{Vec2, Vec3};
use std::sync::Arc;

/// Salt of the environments' start streams.
const SALT_ENV: u64 = 0x454e_5653_5452_0003;

type ObsQuery = (
    &'static AircraftId,
    &'static PosX,
    &'static PosY,
    &'static PosZ,
    &'static DirX,
    &'static DirY,
    &'static Phase,
);

/// How the environments of a `BestReachable` group choose their sites.
struct Chooser {
    catalogue: Arc<SiteCatalogue>,
    rank: Rank,
    reach: ReachOptions,
}

/// `n` environments in one engine world (see the module docs).
pub struct VecEnv {
    world: World,
    n: usize,
    start: StartSpec,
    grid: MapGrid,
    /// Each environment's goal (the group's fixed goal, or its episode's chosen site).
    goals: Vec<Goal>,
    /// Each environment's landing strip (observation v3): the fixed goal's
    /// ([`crate::sites::goal_site`]) or the chosen site.
    strips: Vec<Option<Site>>,
    /// With `BestReachable`: how each episode's site is chosen, and each one's feasibility.
    chooser: Option<Chooser>,
    feasibility: Vec<Option<Feasibility>>,
    ty: AircraftType,
    health: i32,
    params: GlideParams,
    bank_limit: f32,
    z_max: f32,
    dt: f32,
    max_steps: u64,
    /// Floats per observation (of `opts.observation`).
    dim: usize,
    opts: EnvOptions,
    seeds: Vec<u64>,
    entities: Vec<Entity>,
    episode: Vec<u64>,
    elapsed: Vec<u64>,
    prev_bank: Vec<f32>,
    dist: Vec<f32>,
    /// NextStep: the episode ended in the last step and the environment resets in this one.
    /// Disabled: the episode ended and waits for a reset.
    done: Vec<bool>,
    running: Vec<bool>,
    ends: Vec<EpisodeEnd>,
    final_obs: Vec<f32>,
    final_image: Vec<u8>,
    camera: Option<(CameraSpec, Arc<BaseImage>)>,
    scratch: Vec<u8>,
    q_obs: QueryState<ObsQuery>,
    q_act: QueryState<(&'static AircraftId, &'static mut ControlInput), With<Active>>,
}

impl VecEnv {
    /// Builds `num_envs` environments from a group of `s` and resets them with `seed`.
    pub fn new(
        s: &Scenario,
        num_envs: usize,
        seed: u64,
        opts: EnvOptions,
    ) -> Result<Self, EnvError> {
        if num_envs == 0 || num_envs > u32::MAX as usize {
            return Err(EnvError::Invalid(format!(
                "num_envs = {num_envs}: must be at least 1"
            )));
        }
        if s.groups.is_empty() {
            return Err(EnvError::Invalid(format!(
                "scenario `{}` has no aircraft group to take the environment from",
                s.name
            )));
        }
        let gi = match &opts.group {
            None => 0,
            Some(name) => s
                .groups
                .iter()
                .position(|g| &g.name == name)
                .ok_or_else(|| {
                    let names: Vec<&str> = s.groups.iter().map(|g| g.name.as_str()).collect();
                    EnvError::Invalid(format!(
                        "scenario `{}` has no group `{name}` (its groups: {})",
                        s.name,
                        names.join(", ")
                    ))
                })?,
        };
        let g = &s.groups[gi];
        let mi = s
            .map_index(g)
            .ok_or_else(|| s.invalid(&format!("groups[{gi}].map"), "no such map"))?;
        if opts.camera && g.camera.is_none() {
            return Err(EnvError::Invalid(format!(
                "camera observations asked for, but group `{}` of scenario `{}` has no `camera`",
                g.name, s.name
            )));
        }
        if let Some(0) = opts.max_steps {
            return Err(EnvError::Invalid(
                "max_episode_steps must be at least 1".into(),
            ));
        }
        if let Reward::Shaped { scale_m } = opts.reward
            && !(scale_m.is_finite() && scale_m > 0.0)
        {
            return Err(EnvError::Invalid(format!(
                "shaping scale {scale_m} m: must be positive"
            )));
        }
        // Refused before allocating when the environments would not fit in memory: the
        // group's map and `num_envs` of its aircraft, as a run of them would be estimated.
        {
            let mut probe = s.clone();
            probe.maps = vec![s.maps[mi].clone()];
            probe.evaluation = None;
            let mut one_group = g.clone();
            one_group.count = num_envs as u32;
            one_group.map = Some(s.maps[mi].name.clone());
            probe.groups = vec![one_group];
            let need = crate::scenario::memory::estimate(&probe).bytes;
            if let Some(budget) = crate::scenario::memory::budget()
                && need > budget
            {
                return Err(EnvError::Invalid(format!(
                    "num_envs = {num_envs}: the environments need about {:.1} GB of memory, more \
                     than the {:.1} GB this process can use; use fewer environments",
                    need as f64 / 1e9,
                    budget as f64 / 1e9
                )));
            }
        }
        // The world holds only this group's map and no aircraft: the environments spawn their
        // own.
        let mut one = s.clone();
        one.maps = vec![s.maps[mi].clone()];
        one.evaluation = None;
        let mut grp = g.clone();
        grp.count = 0;
        grp.map = Some(one.maps[0].name.clone());
        grp.controller = ControllerSpec::External;
        if !opts.camera {
            grp.camera = None;
        }
        one.groups = vec![grp];
        let mut run = RunOptions::single(1);
        run.threads = opts.threads.max(1);
        let mut sim = sim_config(&one, &run);
        sim.max_steps = u64::MAX;
        sim.exit_when_done = false;
        let mut app = App::new();
        app.add_plugins(DeadstickPlugins { sim });
        app.finish();
        app.cleanup();
        let spawned = spawn_scenario(app.world_mut(), &one)?;
        let mut world = std::mem::take(app.world_mut());
        drop(app);
        let grid = world
            .query::<(&MapId, &MapGrid)>()
            .iter(&world)
            .find(|(id, _)| id.0 == 0)
            .map(|(_, g)| g.clone())
            .ok_or_else(|| EnvError::Invalid("the scenario's map was not spawned".into()))?;
        let camera = match (&one.groups[0].camera, opts.camera) {
            (Some(cam), true) => {
                let base = world
                    .resource::<BaseImages>()
                    .0
                    .first()
                    .cloned()
                    .flatten()
                    .ok_or_else(|| EnvError::Invalid("no base image for the camera".into()))?;
                Some((cam.clone(), base))
            }
            _ => None,
        };
        let params = g.aircraft.params();
        // A fixed goal and its strip, or (BestReachable) the map's catalogue to choose from
        // at every start; the first episodes' goals are set by their resets below.
        let (goal, strip, chooser) = match spawned.goals[0] {
            Some(goal) => {
                let strip = opts
                    .observation
                    .sees_strip()
                    .then(|| {
                        crate::sites::goal_site(
                            &grid,
                            goal.pos,
                            goal.field,
                            &params,
                            &s.landing.sites,
                        )
                    })
                    .flatten();
                (goal, strip, None)
            }
            None => {
                let GoalSpec::BestReachable { rank, .. } = *g.goal.as_ref().unwrap_or(&s.goal)
                else {
                    return Err(EnvError::Invalid(
                        "the group's goal was neither fixed nor BestReachable".into(),
                    ));
                };
                // The spawn refused a map without an admissible site.
                let catalogue = Arc::clone(&spawned.catalogues[0]);
                let first = *catalogue.sites.first().ok_or_else(|| {
                    EnvError::Invalid(format!("map `{}` has no landing site", grid.name))
                })?;
                let goal = Goal {
                    pos: first.aim(),
                    field: first.field,
                };
                let chooser = Chooser {
                    catalogue,
                    rank,
                    reach: s.landing.reach,
                };
                (goal, None, Some(chooser))
            }
        };
        let q_obs = world.query::<ObsQuery>();
        let q_act = world.query_filtered::<(&AircraftId, &mut ControlInput), With<Active>>();
        let image_len = camera
            .as_ref()
            .map_or(0, |(c, _)| c.width as usize * c.height as usize * 3);
        let mut env = VecEnv {
            world,
            n: num_envs,
            start: g.start.clone(),
            grid,
            goals: vec![
                Goal {
                    pos: goal.pos,
                    field: goal.field,
                };
                num_envs
            ],
            strips: vec![strip; num_envs],
            chooser,
            feasibility: vec![None; num_envs],
            ty: AircraftType(0),
            health: g.health,
            bank_limit: params.bank_limit,
            params,
            z_max: s.limits.z_max_m,
            dt: s.limits.dt_s,
            max_steps: opts.max_steps.unwrap_or(s.limits.max_steps),
            dim: opts.observation.dim(),
            final_obs: vec![0.0; num_envs * opts.observation.dim()],
            opts,
            seeds: (0..num_envs as u64).map(|i| seed.wrapping_add(i)).collect(),
            entities: vec![Entity::PLACEHOLDER; num_envs],
            episode: vec![0; num_envs],
            elapsed: vec![0; num_envs],
            prev_bank: vec![0.0; num_envs],
            dist: vec![0.0; num_envs],
            done: vec![false; num_envs],
            running: vec![false; num_envs],
            ends: Vec::new(),
            final_image: vec![0; num_envs * image_len],
            camera,
            scratch: Vec::new(),
            q_obs,
            q_act,
        };
        for i in 0..num_envs {
            let st = env.next_start(i);
            env.respawn(i, st);
        }
        Ok(env)
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.n
    }

    /// Bank limit of the aircraft, rad (the action space is ±this).
    pub fn bank_limit(&self) -> f32 {
        self.bank_limit
    }

    /// The episode step limit.
    pub fn max_steps(&self) -> u64 {
        self.max_steps
    }

    /// The map's side, m.
    pub fn extent(&self) -> f32 {
        self.grid.extent
    }

    /// Ceiling of f_constr, m.
    pub fn z_max(&self) -> f32 {
        self.z_max
    }

    /// Bounds of every observation entry (the observation space): the dataset's
    /// ([`crate::observation::ObsBounds`] for v1, with x, y, dx and dy widened by two steps of
    /// flight, since the final observation of an aircraft that left the map lies just outside
    /// it; [`v2::bounds`] for v2, with range and margin widened as much).
    pub fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let m = 2.0 * (self.params.airspeed + self.params.wind.length()) * self.dt;
        match self.opts.observation {
            ObsVersion::V1 => {
                let b = crate::observation::ObsBounds::new(
                    self.grid.extent,
                    self.z_max,
                    self.bank_limit,
                );
                let (mut lo, mut hi) = (b.low, b.high);
                for k in [0, 1, 4, 5] {
                    lo[k] -= m;
                    hi[k] += m;
                }
                (lo.to_vec(), hi.to_vec())
            }
            ObsVersion::V2 | ObsVersion::V3 => {
                let bounds = match self.opts.observation {
                    ObsVersion::V3 => crate::observation::v3::bounds,
                    _ => v2::bounds,
                };
                let (mut lo, mut hi) = bounds(
                    self.grid.extent,
                    self.z_max,
                    self.bank_limit,
                    self.params.wind.length(),
                );
                hi[0] += m;
                lo[4] -= m;
                (lo, hi)
            }
        }
    }

    /// Floats per observation.
    pub fn obs_dim(&self) -> usize {
        self.dim
    }

    /// The names of the observation entries, in order.
    pub fn obs_layout(&self) -> Vec<String> {
        self.opts.observation.layout()
    }

    /// Environment `i`'s goal (x, y), m: the group's fixed goal, or with `BestReachable` the
    /// aim point of the site its episode chose.
    ///
    /// # Panics
    /// When `i` is not an environment.
    pub fn goal(&self, i: usize) -> [f32; 2] {
        self.goals[i].pos.to_array()
    }

    /// Environment `i`'s landing strip: the chosen site with `BestReachable`, the fixed goal's
    /// own strip with observation v3, else `None`.
    ///
    /// # Panics
    /// When `i` is not an environment.
    pub fn site(&self, i: usize) -> Option<Site> {
        self.strips[i]
    }

    /// Whether environment `i`'s episode could reach its chosen site from its start
    /// (`BestReachable` only; `None` for a fixed goal).
    ///
    /// # Panics
    /// When `i` is not an environment.
    pub fn feasibility(&self, i: usize) -> Option<Feasibility> {
        self.feasibility[i]
    }

    /// The camera frame size (width, height), when the environment renders one.
    pub fn image_size(&self) -> Option<(u32, u32)> {
        self.camera.as_ref().map(|(c, _)| (c.width, c.height))
    }

    /// The options it was built with.
    pub fn options(&self) -> &EnvOptions {
        &self.opts
    }

    /// Episodes that ended in the last step.
    pub fn ends(&self) -> &[EpisodeEnd] {
        &self.ends
    }

    /// Final observations of the episodes in [`VecEnv::ends`] (`SameStep` mode keeps them
    /// here because the observation buffer already holds the next episode's start): row `i`
    /// is environment `i`'s.
    pub fn final_obs(&self) -> &[f32] {
        &self.final_obs
    }

    /// Final camera frames of the episodes in [`VecEnv::ends`] (with a camera).
    pub fn final_image(&self) -> &[u8] {
        &self.final_image
    }

    /// The world (for inspection and tests).
    pub fn world(&self) -> &World {
        &self.world
    }

    fn next_start(&mut self, i: usize) -> GliderState {
        let k = self.episode[i];
        self.episode[i] += 1;
        sample_start_in(
            &self.start,
            mix(self.seeds[i], SALT_ENV),
            k,
            self.grid.tile_m,
        )
    }

    /// Replaces environment `i`'s aircraft by a new one at `st` (the episode plugin's hooks
    /// count the old one out and the new one in).
    fn respawn(&mut self, i: usize, st: GliderState) {
        let old = self.entities[i];
        if old != Entity::PLACEHOLDER {
            self.world.despawn(old);
        }
        let surface = self.grid.data.kinds[self.grid.cell_clamped(st.pos.x, st.pos.y)];
        let ep = self.episode[i];
        let site = self.chooser.as_ref().and_then(|c| {
            crate::sites::choose_or_longest(&c.catalogue, &st, &self.params, &c.reach, c.rank)
        });
        if let Some((site, f)) = site {
            self.goals[i] = Goal {
                pos: site.aim(),
                field: site.field,
            };
            self.strips[i] = Some(site);
            self.feasibility[i] = Some(f);
        }
        self.entities[i] = spawn_aircraft(
            &mut self.world,
            AircraftSpawn {
                state: st,
                ty: self.ty,
                map: MapId(0),
                goal: self.goals[i],
                id: AircraftId {
                    group: 0,
                    index: i as u32,
                },
                rng_seed: mix(mix(self.seeds[i], SALT_ENV), ep),
                surface,
            },
            Health::new(self.health),
        );
        if let Some((site, f)) = site {
            self.world
                .entity_mut(self.entities[i])
                .insert((LandingSite(site), f));
        }
        self.elapsed[i] = 0;
        self.prev_bank[i] = 0.0;
        self.dist[i] = st.pos.truncate().distance(self.goals[i].pos);
        self.done[i] = false;
    }

    fn check_start(&self, i: usize, s: [f32; 4]) -> Result<GliderState, EnvError> {
        let [x, y, z, th] = s;
        if !(s.iter().all(|v| v.is_finite())
            && self.grid.contains(x, y)
            && z > 0.0
            && z < self.z_max)
        {
            return Err(EnvError::Invalid(format!(
                "starts[{i}] = ({x}, {y}, {z}, {th}): a start must lie on the map \
                 (0 < x, y < {}) between the ground and the ceiling (0 < z < {})",
                self.grid.extent, self.z_max
            )));
        }
        Ok(GliderState::new(Vec3::new(x, y, z), th))
    }

    /// Starts new episodes in the environments of `mask` (all when `None`) and writes every
    /// environment's observation. With `seed` (one value: environment `i` gets `seed + i`, as
    /// Gymnasium seeds the copies of a vector environment; or one per environment, `None`
    /// keeping that environment's stream), the start streams of those environments are
    /// re-seeded (episode counters back to 0); `starts` (x, y, z, θ per environment, rows of
    /// unmasked environments ignored) replaces the sampled starts.
    pub fn reset(
        &mut self,
        seed: Option<&[Option<u64>]>,
        starts: Option<&[[f32; 4]]>,
        mask: Option<&[bool]>,
        bufs: Buffers,
    ) -> Result<(), EnvError> {
        self.check_buffers(&bufs)?;
        let rows = |what: &str, unit: &str, len: usize| {
            if len == self.n {
                Ok(())
            } else {
                Err(EnvError::Invalid(format!(
                    "{what} has {len} {unit} for {} environments",
                    self.n
                )))
            }
        };
        if let Some(m) = mask {
            rows("reset_mask", "entries", m.len())?;
        }
        if let Some(st) = starts {
            rows("starts", "rows", st.len())?;
        }
        let chosen = |i: usize| mask.is_none_or(|m| m[i]);
        // The given start of each chosen environment (all checked before anything changes).
        let mut explicit: Vec<Option<GliderState>> = vec![None; self.n];
        if let Some(st) = starts {
            for (i, &s) in st.iter().enumerate() {
                if chosen(i) {
                    explicit[i] = Some(self.check_start(i, s)?);
                }
            }
        }
        if let Some(sd) = seed {
            if sd.len() != 1 && sd.len() != self.n {
                return Err(EnvError::Invalid(format!(
                    "{} seeds for {} environments: give one (environment i gets seed + i) or one each",
                    sd.len(),
                    self.n
                )));
            }
            for i in 0..self.n {
                let s = if sd.len() == 1 {
                    sd[0].map(|s| s.wrapping_add(i as u64))
                } else {
                    sd[i]
                };
                if chosen(i)
                    && let Some(s) = s
                {
                    self.seeds[i] = s;
                    self.episode[i] = 0;
                }
            }
        }
        self.ends.clear();
        for i in (0..self.n).filter(|&i| chosen(i)) {
            // A given start still advances the stream, so explicit and sampled resets
            // interleave deterministically.
            let sampled = self.next_start(i);
            self.respawn(i, explicit[i].unwrap_or(sampled));
        }
        bufs.reward.fill(0.0);
        bufs.terminated.fill(false);
        bufs.truncated.fill(false);
        self.observe(bufs.obs, None);
        if let Some(img) = bufs.image {
            self.render(img);
        }
        Ok(())
    }

    fn check_buffers(&self, b: &Buffers) -> Result<(), EnvError> {
        let n = self.n;
        let bad = |what: &str, len: usize, want: usize| {
            EnvError::Invalid(format!("{what} buffer holds {len} values, expected {want}"))
        };
        if b.obs.len() != n * self.dim {
            return Err(bad("observation", b.obs.len(), n * self.dim));
        }
        if b.reward.len() != n {
            return Err(bad("reward", b.reward.len(), n));
        }
        if b.terminated.len() != n {
            return Err(bad("terminated", b.terminated.len(), n));
        }
        if b.truncated.len() != n {
            return Err(bad("truncated", b.truncated.len(), n));
        }
        let want = n * self.image_len().unwrap_or(0);
        match (&b.image, want) {
            (None, 0) => Ok(()),
            (Some(img), w) if img.len() == w && w > 0 => Ok(()),
            (Some(img), w) => Err(bad("image", img.len(), w)),
            (None, w) => Err(bad("image", 0, w)),
        }
    }

    /// Advances every environment by one step with `actions` (bank, rad, one per
    /// environment; clamped to ± the bank limit) and writes the results (see the module
    /// docs). The actions it applies must be finite.
    pub fn step(&mut self, actions: &[f32], bufs: Buffers) -> Result<(), EnvError> {
        self.check_buffers(&bufs)?;
        if actions.len() != self.n {
            return Err(EnvError::Invalid(format!(
                "{} actions for {} environments",
                actions.len(),
                self.n
            )));
        }
        // Only the actions this step applies must be finite (environments being reset or
        // waiting for a reset ignore theirs, as Gymnasium's do).
        if let Some(i) = (0..self.n).find(|&i| !self.done[i] && !actions[i].is_finite()) {
            return Err(EnvError::Invalid(format!(
                "actions[{i}] is {}: a bank angle must be finite",
                actions[i]
            )));
        }
        let n = self.n;
        let Buffers {
            obs,
            reward,
            terminated,
            truncated,
            image,
        } = bufs;
        reward.fill(0.0);
        terminated.fill(false);
        truncated.fill(false);
        self.ends.clear();
        // Which environments this step advances.
        for i in 0..n {
            self.running[i] = !self.done[i];
        }
        for (id, mut input) in self.q_act.iter_mut(&mut self.world) {
            input.bypass_change_detection().bank = actions[id.index as usize];
        }
        self.world.run_schedule(SimSchedule);
        // Episodes the engine ended.
        let ended = std::mem::take(&mut self.world.resource_mut::<EndedThisStep>().0);
        for &e in &ended {
            let (Some(id), Some(rec)) = (
                self.world.get::<AircraftId>(e),
                self.world.get::<OutcomeRecord>(e),
            ) else {
                continue;
            };
            let i = id.index as usize;
            self.elapsed[i] += 1;
            self.ends.push(EpisodeEnd {
                env: i,
                outcome: rec.outcome,
                success: rec.success(),
                distance_to_goal: rec.distance_to_goal,
                steps: self.elapsed[i],
            });
            self.done[i] = true;
        }
        self.world.resource_mut::<EndedThisStep>().0 = ended;
        // The step limit, per episode.
        for i in 0..n {
            if !self.running[i] || self.done[i] {
                continue;
            }
            self.elapsed[i] += 1;
            if self.elapsed[i] >= self.max_steps {
                let e = self.entities[i];
                let p = Vec3::new(
                    self.world.get::<PosX>(e).map_or(0.0, |v| v.0),
                    self.world.get::<PosY>(e).map_or(0.0, |v| v.0),
                    self.world.get::<PosZ>(e).map_or(0.0, |v| v.0),
                );
                let rec = trial_record(Outcome::TimedOut, self.elapsed[i], p, &self.goals[i], None);
                let d = rec.distance_to_goal;
                end_trial(&mut self.world.commands(), e, rec);
                self.world.flush();
                self.ends.push(EpisodeEnd {
                    env: i,
                    outcome: Outcome::TimedOut,
                    success: false,
                    distance_to_goal: d,
                    steps: self.elapsed[i],
                });
                self.done[i] = true;
            }
        }
        // Observations of every aircraft as it stands (the final state of those that ended).
        self.observe(obs, Some(actions));
        // Rewards and flags of the environments that advanced.
        if let Reward::Shaped { scale_m } = self.opts.reward {
            for i in (0..n).filter(|&i| self.running[i]) {
                let e = self.entities[i];
                let (x, y) = (
                    self.world.get::<PosX>(e).map_or(0.0, |c| c.0),
                    self.world.get::<PosY>(e).map_or(0.0, |c| c.0),
                );
                let d = Vec2::new(x, y).distance(self.goals[i].pos);
                reward[i] += ((self.dist[i] - d) / scale_m) as f64;
                self.dist[i] = d;
            }
        }
        for end in &self.ends {
            let i = end.env;
            let landed = end.outcome == Outcome::Landed;
            reward[i] += match self.opts.reward {
                Reward::Sparse | Reward::Shaped { .. } => landed as u8 as f64,
                Reward::Success => end.success as u8 as f64,
            };
            terminated[i] = end.outcome != Outcome::TimedOut;
            // As Gymnasium's TimeLimit: an episode that also reaches the limit in its last
            // step is truncated as well (the engine's own clock limit is off here).
            truncated[i] = end.steps >= self.max_steps;
        }
        // Auto-reset.
        match self.opts.autoreset {
            AutoReset::NextStep => {
                // Environments that were done before this step start again now; the ones that
                // ended in it restart in the next.
                for i in 0..n {
                    if !self.running[i] {
                        let st = self.next_start(i);
                        self.respawn(i, st);
                        self.write_one(i, obs);
                    }
                }
            }
            AutoReset::SameStep => {
                for k in 0..self.ends.len() {
                    let i = self.ends[k].env;
                    let row = i * self.dim..(i + 1) * self.dim;
                    self.final_obs[row.clone()].copy_from_slice(&obs[row]);
                    if let Some(len) = self.image_len() {
                        let mut frame = std::mem::take(&mut self.final_image);
                        self.render_one(i, &mut frame[i * len..(i + 1) * len]);
                        self.final_image = frame;
                    }
                    let st = self.next_start(i);
                    self.respawn(i, st);
                    self.write_one(i, obs);
                }
            }
            AutoReset::Disabled => {}
        }
        if let Some(img) = image {
            self.render(img);
        }
        Ok(())
    }

    /// Environment `i`'s observation context: its goal, field and strip.
    fn context(&self, i: usize) -> v2::Context<'_> {
        let goal = self.goals[i];
        v2::Context::new(&self.grid, goal.pos, goal.field, &self.params).with_strip(self.strips[i])
    }

    /// Writes environment `i`'s observation from its aircraft.
    fn write_one(&self, i: usize, obs: &mut [f32]) {
        let e = self.entities[i];
        let w = &self.world;
        let v = |c: Option<f32>| c.unwrap_or(0.0);
        let ctx = self.context(i);
        write_obs(
            &mut obs[i * self.dim..(i + 1) * self.dim],
            [
                v(w.get::<PosX>(e).map(|c| c.0)),
                v(w.get::<PosY>(e).map(|c| c.0)),
                v(w.get::<PosZ>(e).map(|c| c.0)),
                v(w.get::<DirX>(e).map(|c| c.0)),
                v(w.get::<DirY>(e).map(|c| c.0)),
            ],
            &ctx,
            self.opts.observation,
            self.prev_bank[i],
        );
    }

    /// Writes every environment's observation; after a step (`actions`), the running
    /// environments' previous bank becomes the bank applied in it.
    fn observe(&mut self, obs: &mut [f32], actions: Option<&[f32]>) {
        let (dim, version) = (self.dim, self.opts.observation);
        for (id, x, y, z, dx, dy, phase) in self.q_obs.iter(&self.world) {
            let i = id.index as usize;
            let goal = self.goals[i];
            let ctx = v2::Context::new(&self.grid, goal.pos, goal.field, &self.params)
                .with_strip(self.strips[i]);
            if let Some(a) = actions
                && self.running[i]
            {
                self.prev_bank[i] = applied_bank(a[i], &self.params, *phase);
            }
            write_obs(
                &mut obs[i * dim..(i + 1) * dim],
                [x.0, y.0, z.0, dx.0, dy.0],
                &ctx,
                version,
                self.prev_bank[i],
            );
        }
    }

    fn image_len(&self) -> Option<usize> {
        self.camera
            .as_ref()
            .map(|(c, _)| c.width as usize * c.height as usize * 3)
    }

    /// Renders every environment's camera frame into `img`.
    fn render(&mut self, img: &mut [u8]) {
        let Some(len) = self.image_len() else {
            return;
        };
        for i in 0..self.n {
            self.render_one(i, &mut img[i * len..(i + 1) * len]);
        }
    }

    /// Renders environment `i`'s camera frame into `out`.
    fn render_one(&mut self, i: usize, out: &mut [u8]) {
        let Some((cam, base)) = &self.camera else {
            return;
        };
        let e = self.entities[i];
        let (Some(x), Some(y), Some(z)) = (
            self.world.get::<PosX>(e),
            self.world.get::<PosY>(e),
            self.world.get::<PosZ>(e),
        ) else {
            return;
        };
        let crops = self
            .world
            .get::<DestroyedCrops>(e)
            .map_or(&[][..], |c| &c.0[..]);
        render_frame(
            base,
            &self.grid,
            Vec2::new(x.0, y.0),
            z.0,
            cam.fov_deg,
            cam.width,
            cam.height,
            crops,
            &mut self.scratch,
        );
        out.copy_from_slice(&self.scratch);
    }
}

/// Writes the observation (of version `v`, in context `ctx`) of the state
/// (x, y, z, cos θ, sin θ) into `row`.
#[inline]
fn write_obs(row: &mut [f32], s: [f32; 5], ctx: &v2::Context, v: ObsVersion, prev: f32) {
    let [x, y, z, cx, sy] = s;
    let th = sy.atan2(cx);
    match v {
        ObsVersion::V1 => {
            row.copy_from_slice(&observation(x, y, z, th, ctx.goal.into(), prev));
        }
        ObsVersion::V2 => row.copy_from_slice(&v2::observation(ctx, x, y, z, th, prev)),
        ObsVersion::V3 => {
            row.copy_from_slice(&crate::observation::v3::observation(ctx, x, y, z, th, prev))
        }
    }
}
