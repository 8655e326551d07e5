//! `dataset: Some(Worlds(…))`: the distribution of worlds a dataset's episodes are drawn from
//! (terrain seeds, field priors, goals, start boxes, winds), with its checks and its draws.
//!
//! Attempt `i` of a dataset job flies in world `i`: map `i mod count` of the seeds
//! `first_seed, first_seed + 1, …` (each generated with the scenario's first map's terrain
//! parameters and the `priors[k mod len]` prior when priors are given), a goal drawn from
//! `goals` (the map's Pole of Inaccessibility, the centre of a random grass field whose
//! largest clear square is at least `min_side_tiles`, or a clear grass tile anywhere in such a
//! field), a start drawn around the goal (or from
//! the group's start box) and a wind of uniform direction and speed; in observation v3 the
//! goal's strip with the most slack, or with `goal_strip: Any` one of its strips drawn per
//! attempt (the dataset job draws it). Every draw is keyed by
//! (scenario seed, attempt index), so a world does not depend on the batch, the thread
//! count or the other attempts.

use super::schema::GroupSpec;
use crate::aircraft::dynamics::{GlideParams, GliderState};
use crate::seed::mix;
use crate::terrain::{FieldPrior, MapGrid, TerrainKind, TerrainParams, generate, poi};
use glam::{Vec2, Vec3};
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

/// A distribution of worlds (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Worlds {
    /// Observation version of the episodes (default 2; 1 is the paper's; 3 adds the goal's
    /// landing strip).
    #[serde(default = "d_obs")]
    pub observation: u32,
    /// First terrain seed.
    #[serde(default = "d_first")]
    pub first_seed: u64,
    /// Number of maps (terrain seeds).
    pub maps: u32,
    /// Field priors, cycled over the maps (empty: the first map's prior).
    #[serde(default)]
    pub priors: Vec<FieldPrior>,
    /// Goal choices, drawn uniformly per attempt.
    #[serde(default = "d_goals")]
    pub goals: Vec<GoalChoice>,
    /// Start distribution.
    #[serde(default)]
    pub start: StartChoice,
    /// Wind speed range (m/s); the direction is uniform.
    #[serde(default)]
    pub wind_mps: (f32, f32),
    /// Keep failed attempts too, labelled, with reward 0 (default true).
    #[serde(default = "d_true")]
    pub keep_failures: bool,
    /// Perturbed replays of every plan (default 1), kept whatever their outcome.
    #[serde(default = "d_one")]
    pub perturbed: u32,
    /// Size of a perturbation: a bank offset of N(0, σ) held for 5–30 steps, degrees.
    #[serde(default = "d_sigma")]
    pub perturb_deg: f32,
    /// Smooth every plan's banks by a centred moving average of this many steps before it is
    /// replayed (0 or 1: not at all). The smoothed plan is the demonstration when it lands
    /// in the target field in the full simulation, else the raw plan is (both are flown).
    #[serde(default, skip_serializing_if = "is_zero_u32")]
    pub smooth_steps: u32,
    /// A closed-loop (scripted) teacher flies with noise on its commands, and its clean
    /// commands are the labels (DART): the innovation σ of a first-order random walk,
    /// degrees (0: no noise). Needs a `Scripted` group as the teacher.
    #[serde(default, skip_serializing_if = "is_zero_f32")]
    pub teacher_noise_deg: f32,
    /// The walk's correlation from one step to the next, in [0, 1) (default 0.8).
    #[serde(default = "d_rho", skip_serializing_if = "is_d_rho")]
    pub teacher_noise_rho: f32,
    /// Plans from states a learned policy visits (DAgger with the planner as the expert; the
    /// dataset is then not offline: a policy flew in the loop). None: the paper's way.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learner: Option<LearnerStates>,
    /// Observation v3 only: keep the attempts whose goal field holds no strip that takes the
    /// roll (default false: they have no world). Their observations' strip entries are
    /// blank, as a controller sees them for such a goal, and the scripted teacher flies its
    /// own approach to the goal instead of a strip's.
    #[serde(default, skip_serializing_if = "is_false")]
    pub stripless_goals: bool,
    /// Observation v3 only: which of the goal's strips an attempt lands on (default
    /// `MostSlack`, the one controllers name for a fixed goal).
    #[serde(default, skip_serializing_if = "GoalStrip::is_most_slack")]
    pub goal_strip: GoalStrip,
}

/// Which of a goal's strips ([`crate::sites::goal_strips`]) an attempt of a v3 dataset
/// lands on (the teacher flies it, the observation names it, a learner flies to it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum GoalStrip {
    /// The one with the most length to spare in the attempt's wind
    /// ([`crate::sites::goal_site`]), as a controller names it for a fixed goal.
    #[default]
    MostSlack,
    /// One drawn uniformly among them (keyed by the attempt): approaches from every course
    /// the goal allows.
    Any,
}

impl GoalStrip {
    fn is_most_slack(&self) -> bool {
        *self == GoalStrip::MostSlack
    }
}

/// States a learned policy visits, as further starts of the planner (DAgger's aggregation
/// step with the planner as the expert).
///
/// Every attempt's world is also flown by this behaviour-cloning model from the attempt's
/// start; from `states` of its airborne steps, drawn uniformly, the planner plans again, and
/// each of those plans, replayed in the full simulation, is a further episode of the attempt
/// (`from_learner: true` in its metadata). Those are the states where the learner's own
/// mistakes took it, labelled by the expert: what a policy trained on the plain
/// demonstrations never saw.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerStates {
    /// The learner's model folder (relative to the working directory, as a controller's).
    pub model: String,
    /// States per attempt (default 2).
    #[serde(default = "d_two")]
    pub states: u32,
    /// Only states at least this high, m (default 20: below it there is little left to plan).
    #[serde(default = "d_min_height")]
    pub min_height_m: f32,
    /// Draw the states only from the learner's flights that fail (default false: from
    /// every flight). A flight that lands in the field passes through states the expert's
    /// own flights already cover; one that fails passes through the states where the
    /// learner goes wrong, so the expert's labels go where they are missing.
    #[serde(default, skip_serializing_if = "is_false")]
    pub failures_only: bool,
}

/// How an attempt's goal is chosen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum GoalChoice {
    /// The map's Pole of Inaccessibility (its largest clear grass square inside one field).
    Poi,
    /// The centre of the largest clear square of a grass field, drawn uniformly among the
    /// fields whose square is at least this many tiles a side.
    AnyField {
        /// Smallest square side, tiles.
        min_side_tiles: u32,
    },
    /// A clear grass tile anywhere in a grass field, not only its centre: a field drawn as
    /// for `AnyField`, then a tile drawn uniformly among its clear grass tiles within three
    /// square sides of its centre (the centre when 64 draws find none). A goal off the
    /// centre lies anywhere along its strip, as a goal a scenario names may (forest_oob's
    /// other_field).
    AnyPoint {
        /// Smallest square side, tiles.
        min_side_tiles: u32,
    },
}

/// Where an attempt starts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub enum StartChoice {
    /// The group's start box (tiles).
    #[default]
    Group,
    /// Around the goal: range and height uniform, bearing and heading uniform; positions off
    /// the map are drawn again.
    AroundGoal {
        /// Horizontal distance from the goal, m.
        range_m: (f32, f32),
        /// Height, m.
        height_m: (f32, f32),
    },
}

fn d_obs() -> u32 {
    2
}
fn d_rho() -> f32 {
    0.8
}
fn is_d_rho(v: &f32) -> bool {
    *v == d_rho()
}
fn is_zero_f32(v: &f32) -> bool {
    *v == 0.0
}
fn d_first() -> u64 {
    100_000
}
fn d_goals() -> Vec<GoalChoice> {
    vec![GoalChoice::Poi]
}
fn d_true() -> bool {
    true
}
fn d_one() -> u32 {
    1
}
fn d_sigma() -> f32 {
    10.0
}
fn is_false(v: &bool) -> bool {
    !*v
}
fn is_zero_u32(v: &u32) -> bool {
    *v == 0
}
fn d_two() -> u32 {
    2
}
fn d_min_height() -> f32 {
    20.0
}

/// The most maps a distribution may name.
pub const MAX_MAPS: u32 = 1_000_000;

/// One generated map of a distribution with its goal candidates.
#[derive(Debug)]
pub struct MapWorld {
    /// The map.
    pub grid: MapGrid,
    /// Its Pole of Inaccessibility (centre, field), if it has grass.
    pub poi: Option<(Vec2, u32)>,
    /// Per grass field: (centre of its largest clear square, field id, side in tiles),
    /// ordered by field id.
    pub fields: Vec<(Vec2, u32, u32)>,
}

/// A clear grass tile's centre in field `f` (its square's centre, field id, side in tiles),
/// drawn uniformly within three square sides of the centre; the centre when 64 draws find
/// none.
fn point_in_field(grid: &MapGrid, f: &(Vec2, u32, u32), r: &mut rand_pcg::Pcg64Mcg) -> Vec2 {
    let (centre, field, side) = *f;
    let tile = grid.tile_m;
    let reach = 3.0 * side as f32 * tile;
    for _ in 0..64 {
        let q = centre
            + Vec2::new(
                r.random_range(-reach..=reach),
                r.random_range(-reach..=reach),
            );
        let Some(cell) = grid.cell(q.x, q.y) else {
            continue;
        };
        let n = grid.size as usize;
        let c = Vec2::new((cell % n) as f32 + 0.5, (cell / n) as f32 + 0.5) * tile;
        if grid.data.fields[cell] == field
            && TerrainKind::from_u8(grid.data.kinds[cell]) == TerrainKind::Grass
            && grid.data.cell_obstacle[cell] == u32::MAX
        {
            return c;
        }
    }
    centre
}

/// One attempt's world.
#[derive(Clone, Debug)]
pub struct World {
    /// Map index (0 ≤ k < `maps`).
    pub map: u32,
    /// Goal and target field.
    pub goal: (Vec2, u32),
    /// Start.
    pub start: GliderState,
    /// Aircraft, with the drawn wind.
    pub params: GlideParams,
}

/// Salts of the draws.
const SALT_WORLD: u64 = 0x574f_524c_4400_0001;

impl Worlds {
    /// Checks the distribution against the scenario's limits and group; the error names the
    /// field (relative to `dataset`) and says why.
    pub fn validate(&self, z_max: f32, group: &GroupSpec) -> Result<(), (String, String)> {
        let bad = |f: &str, m: String| Err((format!("dataset.{f}"), m));
        if !(1..=3).contains(&self.observation) {
            return bad(
                "observation",
                format!(
                    "{} is not an observation version (1, 2 or 3)",
                    self.observation
                ),
            );
        }
        if self.maps == 0 || self.maps > MAX_MAPS {
            return bad("maps", format!("{} maps: 1 to {MAX_MAPS}", self.maps));
        }
        if self.first_seed.checked_add(self.maps as u64).is_none() {
            return bad("first_seed", "the seeds overflow".into());
        }
        for (k, p) in self.priors.iter().enumerate() {
            let w = [p.grass, p.orchard, p.crops, p.forest];
            if w.iter().any(|v| !v.is_finite() || *v < 0.0) || w.iter().sum::<f64>() <= 0.0 {
                return bad(
                    &format!("priors[{k}]"),
                    "weights must be finite, ≥ 0 and not all 0".into(),
                );
            }
            if p.grass <= 0.0 {
                return bad(
                    &format!("priors[{k}].grass"),
                    "is 0: maps of this prior have no grass field to land in".into(),
                );
            }
        }
        if self.goals.is_empty() {
            return bad("goals", "no goal choice".into());
        }
        for (k, g) in self.goals.iter().enumerate() {
            if let GoalChoice::AnyField { min_side_tiles } | GoalChoice::AnyPoint { min_side_tiles } =
                g
                && *min_side_tiles == 0
            {
                return bad(
                    &format!("goals[{k}].min_side_tiles"),
                    "must be at least 1".into(),
                );
            }
        }
        let (w0, w1) = self.wind_mps;
        if !(w0.is_finite() && w1.is_finite() && 0.0 <= w0 && w0 <= w1) {
            return bad("wind_mps", format!("({w0}, {w1}) is not a range 0 ≤ a ≤ b"));
        }
        let airspeed = group.aircraft.airspeed_mps;
        if w1 >= airspeed {
            return bad(
                "wind_mps",
                format!(
                    "{w1} m/s is not below the airspeed ({airspeed} m/s): the aircraft cannot make way upwind"
                ),
            );
        }
        if !(self.perturb_deg.is_finite() && self.perturb_deg >= 0.0) {
            return bad(
                "perturb_deg",
                format!("{} must be finite and ≥ 0", self.perturb_deg),
            );
        }
        if let StartChoice::AroundGoal { range_m, height_m } = self.start {
            let ok = |(a, b): (f32, f32)| a.is_finite() && b.is_finite() && 0.0 <= a && a <= b;
            if !ok(range_m) {
                return bad(
                    "start.range_m",
                    format!("{range_m:?} is not a range 0 ≤ a ≤ b"),
                );
            }
            if !ok(height_m) || height_m.0 <= 0.0 || height_m.1 > z_max {
                return bad(
                    "start.height_m",
                    format!("{height_m:?} must lie in (0, {z_max}] (the ceiling)"),
                );
            }
            // The nearest start, from the highest, must be within a still-air glide.
            let ratio = airspeed / group.aircraft.sink_rate_mps.max(1e-6);
            let reach = height_m.1 * ratio;
            if range_m.0 > reach {
                return bad(
                    "start.range_m",
                    format!(
                        "no start can reach its goal: the nearest is {} m away, and the still-air glide from the highest start ({} m) reaches {reach:.0} m",
                        range_m.0, height_m.1
                    ),
                );
            }
        }
        if !(self.teacher_noise_deg.is_finite() && (0.0..=30.0).contains(&self.teacher_noise_deg)) {
            return bad(
                "teacher_noise_deg",
                format!(
                    "{} must be a finite number from 0 to 30",
                    self.teacher_noise_deg
                ),
            );
        }
        if !(self.teacher_noise_rho.is_finite() && (0.0..1.0).contains(&self.teacher_noise_rho)) {
            return bad(
                "teacher_noise_rho",
                format!("{} must lie in [0, 1)", self.teacher_noise_rho),
            );
        }
        if self.teacher_noise_deg > 0.0
            && !matches!(group.controller, super::ControllerSpec::Scripted(_))
        {
            return bad(
                "teacher_noise_deg",
                format!(
                    "teacher noise needs a closed-loop teacher: the dataset's group `{}` is not a `Scripted` one",
                    group.name
                ),
            );
        }
        if self.smooth_steps > 61 {
            return bad(
                "smooth_steps",
                format!("{} steps: at most 61", self.smooth_steps),
            );
        }
        // The options about the goal's strip need the observation that describes one.
        let strip_options = [
            ("stripless_goals", self.stripless_goals),
            ("goal_strip", self.goal_strip != GoalStrip::MostSlack),
        ];
        if let Some((field, _)) = strip_options.iter().find(|(_, on)| *on)
            && self.observation != 3
        {
            return bad(
                field,
                format!(
                    "observation {} describes no strip; only observation 3 does",
                    self.observation
                ),
            );
        }
        if let Some(l) = &self.learner {
            if l.states == 0 || l.states > 64 {
                return bad(
                    "learner.states",
                    format!("{}: 1 to 64 states per attempt", l.states),
                );
            }
            if !(l.min_height_m.is_finite() && l.min_height_m >= 0.0) {
                return bad(
                    "learner.min_height_m",
                    format!("{} must be finite and ≥ 0", l.min_height_m),
                );
            }
            // Refused before planning: every batch would otherwise fly it and fault.
            if let Err(e) = crate::learn::ModelSet::load(std::path::Path::new(&l.model)) {
                return bad("learner.model", format!("cannot load the model: {e}"));
            }
        }
        if !self.keep_failures && self.perturbed > 0 {
            // Perturbed replays are kept whatever their outcome; say so rather than drop them.
            return bad(
                "perturbed",
                "perturbed replays are kept whatever their outcome; with keep_failures: false set perturbed: 0".into(),
            );
        }
        Ok(())
    }

    /// Terrain parameters and seed of map `k`, from the template `base`.
    pub fn map_params(&self, base: &TerrainParams, k: u32) -> (TerrainParams, u64) {
        let mut p = base.clone();
        if !self.priors.is_empty() {
            p.prior = self.priors[k as usize % self.priors.len()].clone();
        }
        // The grids are all that a dataset job needs.
        p.tile_entities = false;
        (p, self.first_seed + k as u64)
    }

    /// Generates map `k` and its goal candidates.
    pub fn make_map(&self, base: &TerrainParams, k: u32) -> MapWorld {
        let (p, seed) = self.map_params(base, k);
        let grid = MapGrid::new(&format!("w{k}"), seed, &p, generate(&p, seed));
        let n = grid.size as usize;
        let mask = grid.grass_mask();
        // Obstacle-free grass only: a square with a tree in it is no place to land.
        let clear: Vec<bool> = mask
            .iter()
            .enumerate()
            .map(|(c, &g)| g && grid.data.cell_obstacle[c] == u32::MAX)
            .collect();
        let centre = |q: &poi::Poi| {
            let (cx, cy) = q.centre_tiles();
            Vec2::new(cx * grid.tile_m, cy * grid.tile_m)
        };
        let poi = poi::pole_of_inaccessibility(&mask, Some(&grid.data.fields), n, n).map(|q| {
            let c = centre(&q);
            (c, grid.field_at(c.x, c.y))
        });
        let fields = poi::poles_per_label(&clear, &grid.data.fields, n, n)
            .into_iter()
            .map(|(f, q)| (centre(&q), f, q.side))
            .filter(|(c, f, _)| {
                grid.kind_at(c.x, c.y) == TerrainKind::Grass && grid.field_at(c.x, c.y) == *f
            })
            .collect();
        MapWorld { grid, poi, fields }
    }

    /// Map index of attempt `i`.
    pub fn map_of(&self, i: u64) -> u32 {
        (i % self.maps as u64) as u32
    }

    /// World of attempt `i` on its map (`m`, made by [`Worlds::make_map`] for
    /// [`Worlds::map_of`]`(i)`), or why none can be drawn there.
    pub fn draw(
        &self,
        seed: u64,
        i: u64,
        m: &MapWorld,
        group: &GroupSpec,
        start_seed: u64,
    ) -> Result<World, &'static str> {
        let mut r = rand_pcg::Pcg64Mcg::seed_from_u64(mix(seed ^ SALT_WORLD, i));
        let choice = &self.goals[r.random_range(0..self.goals.len())];
        let goal = match choice {
            GoalChoice::Poi => m.poi.ok_or("the map has no grass")?,
            GoalChoice::AnyField { min_side_tiles } | GoalChoice::AnyPoint { min_side_tiles } => {
                let ok: Vec<&(Vec2, u32, u32)> =
                    m.fields.iter().filter(|f| f.2 >= *min_side_tiles).collect();
                if ok.is_empty() {
                    return Err("no grass field is large enough for the goal");
                }
                let f = ok[r.random_range(0..ok.len())];
                let anywhere = matches!(choice, GoalChoice::AnyPoint { .. });
                let pos = if anywhere {
                    point_in_field(&m.grid, f, &mut r)
                } else {
                    f.0
                };
                (pos, f.1)
            }
        };
        let tile = m.grid.tile_m;
        let start = match self.start {
            StartChoice::Group => super::sample_start_in(&group.start, start_seed, i, tile),
            StartChoice::AroundGoal { range_m, height_m } => {
                let margin = 2.0 * tile;
                let lim = m.grid.extent - margin;
                let mut pos = None;
                for _ in 0..32 {
                    let d = range_m.0 + (range_m.1 - range_m.0) * r.random::<f32>();
                    let phi = std::f32::consts::TAU * r.random::<f32>();
                    let q = goal.0 + d * Vec2::new(phi.cos(), phi.sin());
                    if q.x >= margin && q.y >= margin && q.x <= lim && q.y <= lim {
                        pos = Some(q);
                        break;
                    }
                }
                let q = pos.ok_or("no start around the goal lies on the map")?;
                let z = height_m.0 + (height_m.1 - height_m.0) * r.random::<f32>();
                let th = std::f32::consts::TAU * r.random::<f32>();
                GliderState::new(Vec3::new(q.x, q.y, z), th)
            }
        };
        let mut params = group.aircraft.params();
        let (w0, w1) = self.wind_mps;
        let speed = w0 + (w1 - w0) * r.random::<f32>();
        let dir = std::f32::consts::TAU * r.random::<f32>();
        if w1 > 0.0 {
            params.wind = speed * Vec2::new(dir.cos(), dir.sin());
        }
        Ok(World {
            map: self.map_of(i),
            goal,
            start,
            params,
        })
    }
}
