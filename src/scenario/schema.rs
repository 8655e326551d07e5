//! The scenario file's schema: maps, goals, start distributions, aircraft, groups, limits and
//! outputs (the top-level [`super::Scenario`] and the controllers are in their own files).
//! Unknown fields are rejected by serde; the values are checked in `validate.rs`.

use super::ControllerSpec;
use super::evaluation::Cell;
use crate::aircraft::dynamics::{GlideParams, SinkModel};
use crate::terrain::TerrainParams;
use glam::Vec2;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// One map: a terrain seed and generation parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapSpec {
    /// Name groups refer to.
    pub name: String,
    /// Terrain seed.
    pub seed: u64,
    /// Generation parameters.
    pub terrain: TerrainParams,
}

impl Default for MapSpec {
    fn default() -> Self {
        MapSpec {
            name: "main".into(),
            seed: 7,
            terrain: TerrainParams::default(),
        }
    }
}

/// Where aircraft should land.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub enum GoalSpec {
    /// The Pole of Inaccessibility of the map's grass fields (PAPER §4): the centre of the
    /// largest all-grass square that lies inside one field, which is the target field.
    #[default]
    Poi,
    /// The paper's literal PoI over the whole grass mask (the square may span fields).
    PoiAnyGrass,
    /// The centre of tile (x, y).
    Tile(u32, u32),
    /// A point in metres.
    Metres(f32, f32),
    /// Chosen per aircraft at spawn from its start: the best reachable strip of the map's
    /// site catalogue by `rank` (see [`crate::sites`]), or when none is reachable the one
    /// closest to reach (the trial is then recorded as infeasible). The catalogue and the
    /// reachability test are the scenario's `landing` settings.
    BestReachable {
        /// How reachable sites are ranked (default `Quality`: the best strip that can be
        /// reached; `Weighted(200.0)` adds 200 m per unit of quality to the height to spare).
        #[serde(default)]
        rank: crate::sites::Rank,
        /// Re-choose in flight every this many seconds (0, the default: never). At each
        /// check an aircraft whose site is no longer reachable from where it is switches to
        /// the best reachable one by `rank` (or, when none is, to the one with most height
        /// to spare if that has more than its own); a site still reachable is kept. Its
        /// controller then flies to the new site, and the trial's success is judged there.
        #[serde(default)]
        recheck_s: f32,
        /// Below this height (m above the ground) the site is kept: low, the aircraft is on
        /// its approach, where the reach model's path (a turn to a gate 60 m out) no longer
        /// describes what it flies. Default 200 m.
        #[serde(default = "default_commit_m")]
        commit_m: f32,
    },
}

fn default_commit_m() -> f32 {
    200.0
}

impl GoalSpec {
    /// Whether the goal is chosen per aircraft (not one point per map).
    pub fn per_aircraft(&self) -> bool {
        matches!(self, GoalSpec::BestReachable { .. })
    }
}

/// A scenario's landing-site settings: how each map's catalogue is built and how reachability
/// is judged, for `BestReachable` goals, for the feasibility every trial records, and for the
/// strip observation v3 describes at a fixed goal ([`crate::sites::goal_site`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct LandingSpec {
    /// The catalogue.
    pub sites: crate::sites::SiteOptions,
    /// The reachability test.
    pub reach: crate::sites::ReachOptions,
}

/// Heading distribution at the start.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum HeadingSpec {
    /// Always this heading, degrees from +x (east) towards +y (north).
    Fixed(f32),
    /// Uniform between two headings, degrees.
    Uniform(f32, f32),
}

/// Start distribution: a box in tile units (PAPER §5: x, y ~ U[c ± 10], z ~ U[c_z − 10, c_z]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StartSpec {
    /// Centre (x, y) and top z of the box, tiles (z in tiles of the map's tile size).
    pub centre_tiles: (f32, f32, f32),
    /// Half extent in x and y, tiles.
    pub half_xy_tiles: (f32, f32),
    /// Depth below the top z, tiles.
    pub depth_tiles: f32,
    /// Heading distribution.
    pub heading_deg: HeadingSpec,
}

impl Default for StartSpec {
    fn default() -> Self {
        StartSpec {
            centre_tiles: (128.0, 128.0, 64.0),
            half_xy_tiles: (10.0, 10.0),
            depth_tiles: 10.0,
            heading_deg: HeadingSpec::Uniform(0.0, 360.0),
        }
    }
}

/// Aircraft parameters as written in a file (PAPER §2 defaults: a Cessna 172 gliding).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AircraftSpec {
    /// Airspeed, m/s.
    pub airspeed_mps: f32,
    /// Sink rate, m/s.
    pub sink_rate_mps: f32,
    /// Turn-rate gain c_φ, 1/s.
    pub c_phi: f32,
    /// Bank limit, degrees (0 < limit < 90).
    pub bank_limit_deg: f32,
    /// Steady wind (east, north), m/s.
    pub wind_mps: (f32, f32),
    /// Sink grows with load factor in turns.
    pub load_factor_sink: bool,
    /// Rolling deceleration on grass, m/s².
    pub roll_decel_mps2: f32,
}

impl Default for AircraftSpec {
    fn default() -> Self {
        let p = GlideParams::default();
        AircraftSpec {
            airspeed_mps: p.airspeed,
            sink_rate_mps: p.sink_rate,
            c_phi: p.c_phi,
            bank_limit_deg: 30.0,
            wind_mps: (0.0, 0.0),
            load_factor_sink: false,
            roll_decel_mps2: p.roll_decel,
        }
    }
}

impl AircraftSpec {
    /// The kernel parameters in SI units.
    pub fn params(&self) -> GlideParams {
        GlideParams {
            airspeed: self.airspeed_mps,
            sink_rate: self.sink_rate_mps,
            c_phi: self.c_phi,
            bank_limit: self.bank_limit_deg.to_radians(),
            wind: Vec2::new(self.wind_mps.0, self.wind_mps.1),
            sink_model: if self.load_factor_sink {
                SinkModel::LoadFactor
            } else {
                SinkModel::Constant
            },
            roll_decel: self.roll_decel_mps2,
        }
    }
}

/// A group of aircraft sharing a start distribution, controller and parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupSpec {
    /// Name in tables and results.
    pub name: String,
    /// Number of aircraft.
    pub count: u32,
    /// Controller.
    pub controller: ControllerSpec,
    /// Start distribution.
    #[serde(default)]
    pub start: StartSpec,
    /// Aircraft parameters.
    #[serde(default)]
    pub aircraft: AircraftSpec,
    /// Health points at start.
    #[serde(default = "default_health")]
    pub health: i32,
    /// Map name (default: the first map).
    #[serde(default)]
    pub map: Option<String>,
    /// Goal (default: the scenario's goal).
    #[serde(default)]
    pub goal: Option<GoalSpec>,
    /// Give these aircraft a downward camera (`CameraImage` each step, PAPER §3).
    #[serde(default)]
    pub camera: Option<crate::vision::CameraSpec>,
    /// Seed of the start sample (default: the scenario's seed). Groups with the same start
    /// distribution and start seed fly the same starts.
    #[serde(default)]
    pub start_seed: Option<u64>,
    /// The evaluation cell this group is (set by the expansion of `evaluation`).
    #[serde(default)]
    pub cell: Option<Cell>,
}

pub(super) fn default_health() -> i32 {
    1
}

/// Step length and limits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Step length, s.
    pub dt_s: f32,
    /// Step limit: after it an active aircraft has timed out.
    pub max_steps: u64,
    /// Ceiling of f_constr, m.
    pub z_max_m: f32,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            dt_s: 1.0,
            max_steps: 1000,
            z_max_m: 1024.0,
        }
    }
}

/// Outputs of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Outputs {
    /// Run folder (default `runs/<name>`); `--out` overrides it.
    pub dir: Option<PathBuf>,
    /// Also write the map PNG into the run folder.
    pub map_png: bool,
}
