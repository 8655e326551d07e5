//! Scenario files: the RON schema, loading with precise errors, validation, and spawning.
//!
//! A scenario names its maps (terrain seeds and parameters), its aircraft groups (count, start
//! distribution, controller, aircraft parameters, health, map, goal), the default goal, the
//! limits, the seed and the outputs. Unknown fields are rejected by serde; values that parse
//! but make no sense (a bank limit of 90° or more, a negative speed, a start outside the map,
//! a goal in water …) are refused by [`Scenario::validate`]. Every error is a
//! [`ScenarioError`] naming the file, line, column and field.
//!
//! Angles in files are degrees where the field name says so (`bank_limit_deg`); positions are
//! in tiles where the name says so (`centre_tiles`), everything else is SI.

// `!(x > 0.0)` is deliberate throughout validation: it also refuses NaN.
#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    clippy::nonminimal_bool,
    clippy::collapsible_match
)]

pub mod locate;
mod spawn;

pub use spawn::{
    ResolvedGoal, Spawned, mix, resolve_goal, sample_start as spawn_start, sample_start_in,
    spawn_scenario,
};

use crate::aircraft::dynamics::{GlideParams, SinkModel};
use crate::terrain::TerrainParams;
use bevy_ecs::component::Component;
use glam::Vec2;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A scenario error, always naming the file, line, column and (for semantic errors) the field.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read scenario: {source}")]
    Io {
        /// File.
        file: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// RON syntax or schema error (unknown field, wrong type, missing field).
    #[error("{file}:{line}:{col}: {message}")]
    Parse {
        /// File.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        col: usize,
        /// What ron said (it names the offending field).
        message: String,
    },
    /// The run's recording could not be opened.
    #[error("cannot record: {0}")]
    Recording(String),
    /// A value that parses but is not allowed.
    #[error("{file}:{line}:{col}: field `{field}`: {message}")]
    Invalid {
        /// File.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        col: usize,
        /// Path of the field, e.g. `groups[0].aircraft.bank_limit_deg`.
        field: String,
        /// Why it is refused.
        message: String,
    },
}

/// A whole scenario file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name, used for the default output folder.
    #[serde(default = "default_name")]
    pub name: String,
    /// Master seed: starts and per-aircraft random streams derive from it.
    #[serde(default)]
    pub seed: u64,
    /// Maps (terrain seeds). The first is the default map of every group.
    #[serde(default = "default_maps")]
    pub maps: Vec<MapSpec>,
    /// Default goal of every group.
    #[serde(default)]
    pub goal: GoalSpec,
    /// Aircraft groups (an `evaluation` adds its cells' groups after these).
    #[serde(default)]
    pub groups: Vec<GroupSpec>,
    /// An evaluation matrix: conditions × controllers × seeds, expanded into groups at load.
    #[serde(default)]
    pub evaluation: Option<Evaluation>,
    /// Step length and limits.
    #[serde(default)]
    pub limits: Limits,
    /// Outputs.
    #[serde(default)]
    pub outputs: Outputs,
    /// Crops destroyed by one aircraft are destroyed for all (default: per aircraft).
    #[serde(default)]
    pub shared_crop_destruction: bool,
    /// Where the scenario was read from (not part of the file).
    #[serde(skip)]
    pub source: Option<PathBuf>,
    /// The text it was read from, to locate late errors (not part of the file).
    #[serde(skip)]
    pub text: Option<String>,
}

fn default_name() -> String {
    "scenario".into()
}

fn default_maps() -> Vec<MapSpec> {
    vec![MapSpec::default()]
}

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

/// Settings of the scripted glide controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScriptedConfig {
    /// Length of the straight final approach before touchdown, m.
    pub final_m: f32,
    /// Extra height kept above the glide path until final, m.
    pub margin_m: f32,
    /// Heading-error time constant of the steering, s.
    pub steer_tau_s: f32,
    /// Largest heading offset used to burn height on the way, degrees.
    pub max_offset_deg: f32,
    /// Half width of the S-turns that burn height on final, m.
    pub weave_m: f32,
}

impl Default for ScriptedConfig {
    fn default() -> Self {
        ScriptedConfig {
            final_m: 1200.0,
            margin_m: 25.0,
            steer_tau_s: 3.0,
            max_offset_deg: 70.0,
            weave_m: 90.0,
        }
    }
}

/// Settings of the IS-MCTS planner (PAPER §5; paper defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MctsConfig {
    /// Iterations N_steps.
    pub steps: u32,
    /// Vertices sampled per iteration N_samples.
    pub samples: u32,
    /// Roll-out horizon H_n, steps.
    pub horizon: u32,
    /// Standard deviation of the bank random walk σ, rad.
    pub sigma_rad: f32,
    /// Selection temperature τ, m: vertices are drawn with weight exp(−cost / τ).
    pub tau_m: f32,
    /// Re-plan from the current state every this many steps (0: plan once, at the start).
    pub replan_every: u32,
}

impl Default for MctsConfig {
    fn default() -> Self {
        MctsConfig {
            steps: 2000,
            samples: 100,
            horizon: 10,
            sigma_rad: 0.2,
            tau_m: 1000.0,
            replan_every: 0,
        }
    }
}

/// Which controller flies a group. Each variant is served by a controller plugin.
#[derive(Component, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ControllerSpec {
    /// Hold a fixed bank, degrees.
    Constant(f32),
    /// The scripted glide controller.
    Scripted(ScriptedConfig),
    /// The IS-MCTS planner: plans at the start (optionally re-plans) and flies the plan.
    Mcts(MctsConfig),
    /// Behaviour cloning: the learned policy π(s, a_prev) flies the aircraft.
    Bc(BcConfig),
    /// MBOP-TrajOpt over the learned policy, dynamics and value (PAPER §6).
    Mbop(MbopConfig),
    /// The bank is written from outside the engine each step (the Python environment,
    /// [`crate::vecenv`]); no controller plugin touches it. Not available in scenario files.
    #[serde(skip)]
    External,
}

/// A behaviour-cloning controller: the model folder (made by `engine train`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcConfig {
    /// Model folder (relative paths: to the working directory).
    pub model: String,
}

/// An MBOP controller: the model folder and the TrajOpt settings (PAPER §6 names).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MbopConfig {
    /// Model folder holding policy, dynamics and value (relative paths: to the working
    /// directory).
    pub model: String,
    /// Trajectories per decision N.
    #[serde(default = "d_mbop_n")]
    pub n: usize,
    /// Horizon H, steps.
    #[serde(default = "d_mbop_h")]
    pub horizon: usize,
    /// Action noise σ (normalised actions).
    #[serde(default = "d_mbop_sigma")]
    pub sigma: f32,
    /// Mixing weight β of the previous plan.
    #[serde(default = "d_mbop_beta")]
    pub beta: f32,
    /// Return temperature κ.
    #[serde(default = "d_mbop_kappa")]
    pub kappa: f32,
    /// Decide every this many steps, flying the plan in between (1: every step).
    #[serde(default = "d_mbop_every")]
    pub replan_every: u32,
}

fn d_mbop_n() -> usize {
    crate::learn::MbopParams::default().n
}
fn d_mbop_h() -> usize {
    crate::learn::MbopParams::default().horizon
}
fn d_mbop_sigma() -> f32 {
    crate::learn::MbopParams::default().sigma
}
fn d_mbop_beta() -> f32 {
    crate::learn::MbopParams::default().beta
}
fn d_mbop_kappa() -> f32 {
    crate::learn::MbopParams::default().kappa
}
fn d_mbop_every() -> u32 {
    1
}

impl MbopConfig {
    /// Default settings for the models in `model`.
    pub fn new(model: impl Into<String>) -> Self {
        MbopConfig {
            model: model.into(),
            n: d_mbop_n(),
            horizon: d_mbop_h(),
            sigma: d_mbop_sigma(),
            beta: d_mbop_beta(),
            kappa: d_mbop_kappa(),
            replan_every: d_mbop_every(),
        }
    }

    /// The TrajOpt parameters.
    pub fn params(&self) -> crate::learn::MbopParams {
        crate::learn::MbopParams {
            n: self.n,
            horizon: self.horizon,
            sigma: self.sigma,
            beta: self.beta,
            kappa: self.kappa,
        }
    }
}

impl ControllerSpec {
    /// Short name used in tables.
    pub fn label(&self) -> String {
        match self {
            ControllerSpec::Constant(b) => format!("constant({b}°)"),
            ControllerSpec::Scripted(_) => "scripted".into(),
            ControllerSpec::Mcts(_) => "mcts".into(),
            ControllerSpec::Bc(_) => "bc".into(),
            ControllerSpec::Mbop(_) => "mbop".into(),
            ControllerSpec::External => "external".into(),
        }
    }

    /// The model folder of a learned controller.
    pub fn model(&self) -> Option<&str> {
        match self {
            ControllerSpec::Bc(c) => Some(&c.model),
            ControllerSpec::Mbop(c) => Some(&c.model),
            _ => None,
        }
    }

    /// Checks that a learned controller's models load (and, for MBOP, that the dynamics and
    /// value are there). `checked` holds the folders already found good, so each folder of a
    /// scenario is read once however many groups name it.
    pub fn check_model(
        &self,
        checked: &mut std::collections::HashSet<String>,
    ) -> Result<(), String> {
        let Some(dir) = self.model() else {
            return Ok(());
        };
        let key = format!("{}:{}", matches!(self, ControllerSpec::Mbop(_)), dir);
        if checked.contains(&key) {
            return Ok(());
        }
        let set = crate::learn::ModelSet::load(Path::new(dir))
            .map_err(|e| format!("cannot load the model: {e}"))?;
        if matches!(self, ControllerSpec::Mbop(_)) {
            set.mbop().map_err(|e| e.to_string())?;
        }
        checked.insert(key);
        Ok(())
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

/// An evaluation matrix (issue-level name: conditions × controllers × seeds × aircraft per
/// cell). Every (condition, seed) pair has its own start sample, flown by every controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Evaluation {
    /// Conditions (rows of the report).
    pub conditions: Vec<Condition>,
    /// Controllers (series of the report).
    pub controllers: Vec<EvalController>,
    /// Seeds per (condition, controller): independent start samples and random streams.
    #[serde(default = "default_eval_seeds")]
    pub seeds: u32,
    /// Aircraft per (condition, controller, seed).
    #[serde(default = "default_per_cell")]
    pub per_cell: u32,
}

fn default_eval_seeds() -> u32 {
    5
}
fn default_per_cell() -> u32 {
    100
}

/// One condition of an evaluation: what differs from the scenario's defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Condition {
    /// Name in the report.
    pub name: String,
    /// Map (default: the first).
    #[serde(default)]
    pub map: Option<String>,
    /// Start distribution (default: the paper's cube).
    #[serde(default)]
    pub start: Option<StartSpec>,
    /// Goal (default: the scenario's goal).
    #[serde(default)]
    pub goal: Option<GoalSpec>,
    /// Aircraft, wind included (default: the paper's glider, still air).
    #[serde(default)]
    pub aircraft: Option<AircraftSpec>,
    /// Health at start.
    #[serde(default)]
    pub health: Option<i32>,
}

/// A named controller of an evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalController {
    /// Name in the report.
    pub name: String,
    /// The controller and its parameters or model.
    pub controller: ControllerSpec,
}

/// Which evaluation cell a group is.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Cell {
    /// Condition name.
    pub condition: String,
    /// Controller name.
    pub controller: String,
    /// Seed index (0-based).
    pub seed: u32,
}

impl Evaluation {
    /// The groups of the matrix, condition-major, then seed, then controller. The start seed
    /// of a (condition, seed) pair is derived from the scenario seed, so every controller of
    /// that pair flies the same starts.
    pub fn expand(&self, scenario_seed: u64) -> Vec<GroupSpec> {
        let mut out = Vec::new();
        for (ci, c) in self.conditions.iter().enumerate() {
            for k in 0..self.seeds {
                let start_seed = spawn::mix(
                    scenario_seed ^ 0xe7a1_0000_0000_0000,
                    ((ci as u64) << 32) | k as u64,
                );
                for ec in &self.controllers {
                    out.push(GroupSpec {
                        name: format!("{}/{}/{}", c.name, ec.name, k),
                        count: self.per_cell,
                        controller: ec.controller.clone(),
                        start: c.start.clone().unwrap_or_default(),
                        aircraft: c.aircraft.clone().unwrap_or_default(),
                        health: c.health.unwrap_or_else(default_health),
                        map: c.map.clone(),
                        goal: c.goal.clone(),
                        camera: None,
                        start_seed: Some(start_seed),
                        cell: Some(Cell {
                            condition: c.name.clone(),
                            controller: ec.name.clone(),
                            seed: k,
                        }),
                    });
                }
            }
        }
        out
    }

    /// Checks the matrix before expansion; the error is `(field path, message)`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let err = |f: &str, m: &str| Err((format!("evaluation.{f}"), m.to_string()));
        if self.conditions.is_empty() {
            return err("conditions", "the matrix has no condition");
        }
        if self.controllers.is_empty() {
            return err("controllers", "the matrix has no controller");
        }
        if self.seeds == 0 {
            return err("seeds", "must be at least 1");
        }
        if self.per_cell == 0 {
            return err("per_cell", "must be at least 1");
        }
        for (i, c) in self.conditions.iter().enumerate() {
            if self.conditions[..i].iter().any(|o| o.name == c.name) || c.name.contains('/') {
                return Err((
                    format!("evaluation.conditions[{i}].name"),
                    "condition names must be unique and contain no '/'".into(),
                ));
            }
        }
        let mut checked = std::collections::HashSet::new();
        for (i, c) in self.controllers.iter().enumerate() {
            if self.controllers[..i].iter().any(|o| o.name == c.name) || c.name.contains('/') {
                return Err((
                    format!("evaluation.controllers[{i}].name"),
                    "controller names must be unique and contain no '/'".into(),
                ));
            }
            c.controller
                .check_model(&mut checked)
                .map_err(|m| (format!("evaluation.controllers[{i}].controller"), m))?;
        }
        Ok(())
    }
}

fn default_health() -> i32 {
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

impl Scenario {
    /// Reads, parses and validates a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Scenario::from_str_named(&text, path)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn from_str_named(text: &str, file: &Path) -> Result<Scenario, ScenarioError> {
        let mut s: Scenario =
            ron::Options::default()
                .from_str(text)
                .map_err(|e| ScenarioError::Parse {
                    file: file.to_path_buf(),
                    line: e.span.start.line,
                    col: e.span.start.col,
                    message: e.code.to_string(),
                })?;
        s.source = Some(file.to_path_buf());
        s.text = Some(text.to_string());
        let locate_err = |(field, message): (String, String)| {
            let (line, col) = locate::locate(text, &field);
            ScenarioError::Invalid {
                file: file.to_path_buf(),
                line,
                col,
                field,
                message,
            }
        };
        if let Some(ev) = &s.evaluation {
            ev.validate().map_err(locate_err)?;
            // A resolved scenario (written beside results) already holds its cells.
            if !s.groups.iter().any(|g| g.cell.is_some()) {
                let cells = ev.expand(s.seed);
                s.groups.extend(cells);
            }
        }
        // Model folders are relative to the working directory, like every other path of a
        // run; they are made absolute when they exist, so the resolved scenario written
        // beside results still finds them.
        for g in &mut s.groups {
            let model = match &mut g.controller {
                ControllerSpec::Bc(c) => &mut c.model,
                ControllerSpec::Mbop(c) => &mut c.model,
                _ => continue,
            };
            if let Ok(abs) = std::fs::canonicalize(&*model) {
                *model = abs.to_string_lossy().into_owned();
            }
        }
        s.validate().map_err(|(field, message)| {
            let (line, col) = locate::locate(text, &field);
            ScenarioError::Invalid {
                file: file.to_path_buf(),
                line,
                col,
                field,
                message,
            }
        })?;
        Ok(s)
    }

    /// An [`ScenarioError::Invalid`] for `field`, located in the source text when known.
    pub fn invalid(&self, field: &str, message: impl Into<String>) -> ScenarioError {
        let (line, col) = self
            .text
            .as_deref()
            .map_or((1, 1), |t| locate::locate(t, field));
        ScenarioError::Invalid {
            file: self
                .source
                .clone()
                .unwrap_or_else(|| PathBuf::from("<scenario>")),
            line,
            col,
            field: field.to_string(),
            message: message.into(),
        }
    }

    /// The scenario as RON text (the resolved form written beside results).
    pub fn to_ron(&self) -> String {
        ron::ser::to_string_pretty(self, ron::ser::PrettyConfig::default())
            .unwrap_or_else(|e| format!("/* cannot serialise scenario: {e} */"))
    }

    /// Index of the map a group flies on.
    pub fn map_index(&self, g: &GroupSpec) -> Option<usize> {
        match &g.map {
            None => Some(0),
            Some(name) => self.maps.iter().position(|m| &m.name == name),
        }
    }

    /// Checks every value; the error is `(field path, message)`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        fn err<T>(field: impl Into<String>, msg: impl Into<String>) -> Result<T, (String, String)> {
            Err((field.into(), msg.into()))
        }
        if self.maps.is_empty() {
            return err("maps", "at least one map is needed");
        }
        if self.maps.len() > u16::MAX as usize {
            return err("maps", "too many maps");
        }
        for (i, m) in self.maps.iter().enumerate() {
            let f = |n: &str| format!("maps[{i}].terrain.{n}");
            let t = &m.terrain;
            if self.maps[..i].iter().any(|o| o.name == m.name) {
                return err(
                    format!("maps[{i}].name"),
                    format!("duplicate map name `{}`", m.name),
                );
            }
            if !(8..=8192).contains(&t.size) {
                return err(f("size"), format!("must be 8..=8192 tiles, got {}", t.size));
            }
            if !(t.tile_m > 0.0 && t.tile_m.is_finite()) {
                return err(f("tile_m"), format!("must be positive, got {}", t.tile_m));
            }
            if t.noise_scales_tiles.is_empty() || t.noise_scales_tiles.iter().any(|s| !(*s > 0.0)) {
                return err(f("noise_scales_tiles"), "needs at least one positive scale");
            }
            if !(t.beach_width >= 0.0) {
                return err(f("beach_width"), "must be ≥ 0");
            }
            let p = &t.prior;
            let w = [p.grass, p.orchard, p.crops, p.forest];
            if w.iter().any(|v| !(*v >= 0.0)) || w.iter().sum::<f64>() <= 0.0 {
                return err(f("prior"), "weights must be ≥ 0 and not all 0");
            }
            for (name, v) in [
                ("forest_density", t.forest_density),
                ("crop_density", t.crop_density),
                ("orchard_density", t.orchard_density),
                ("apple_fraction", t.apple_fraction),
                ("banana_density", t.banana_density),
            ] {
                if !(0.0..=1.0).contains(&v) {
                    return err(f(name), format!("must be in [0, 1], got {v}"));
                }
            }
            for (name, h) in [
                ("forest_tree_height_m", t.forest_tree_height_m),
                ("apple_tree_height_m", t.apple_tree_height_m),
                ("banana_tree_height_m", t.banana_tree_height_m),
                ("crop_height_m", t.crop_height_m),
                ("stump_height_m", t.stump_height_m),
                ("rock_height_m", t.rock_height_m),
            ] {
                if !(h.0 >= 0.0 && h.1 >= h.0) {
                    return err(
                        f(name),
                        format!("needs 0 ≤ min ≤ max, got ({}, {})", h.0, h.1),
                    );
                }
            }
        }
        let l = &self.limits;
        if !(l.dt_s > 0.0 && l.dt_s <= 10.0) {
            return err(
                "limits.dt_s",
                format!("must be in (0, 10] s, got {}", l.dt_s),
            );
        }
        if l.max_steps == 0 {
            return err("limits.max_steps", "must be at least 1");
        }
        if !(l.z_max_m > 0.0) {
            return err(
                "limits.z_max_m",
                format!("must be positive, got {}", l.z_max_m),
            );
        }
        self.validate_goal(&self.goal, "goal", None)?;
        if self.groups.is_empty() {
            return err("groups", "at least one aircraft group is needed");
        }
        let mut checked_models = std::collections::HashSet::new();
        for (i, g) in self.groups.iter().enumerate() {
            let f = |n: &str| format!("groups[{i}].{n}");
            if self.groups[..i].iter().any(|o| o.name == g.name) {
                return err(f("name"), format!("duplicate group name `{}`", g.name));
            }
            if g.count == 0 {
                return err(f("count"), "must be at least 1");
            }
            if g.health < 1 {
                return err(f("health"), format!("must be at least 1, got {}", g.health));
            }
            let Some(mi) = self.map_index(g) else {
                return err(
                    f("map"),
                    format!("no map named `{}`", g.map.as_deref().unwrap_or("")),
                );
            };
            let a = &g.aircraft;
            if !(a.airspeed_mps > 0.0 && a.airspeed_mps.is_finite()) {
                return err(
                    f("aircraft.airspeed_mps"),
                    format!("must be positive, got {}", a.airspeed_mps),
                );
            }
            if !(a.sink_rate_mps > 0.0 && a.sink_rate_mps.is_finite()) {
                return err(
                    f("aircraft.sink_rate_mps"),
                    format!("must be positive, got {}", a.sink_rate_mps),
                );
            }
            if !(a.c_phi > 0.0 && a.c_phi.is_finite()) {
                return err(
                    f("aircraft.c_phi"),
                    format!("must be positive, got {}", a.c_phi),
                );
            }
            if !(a.bank_limit_deg > 0.0 && a.bank_limit_deg < 90.0) {
                return err(
                    f("aircraft.bank_limit_deg"),
                    format!("must be in (0, 90) degrees, got {}", a.bank_limit_deg),
                );
            }
            if !(a.roll_decel_mps2 > 0.0 && a.roll_decel_mps2.is_finite()) {
                return err(
                    f("aircraft.roll_decel_mps2"),
                    format!("must be positive, got {}", a.roll_decel_mps2),
                );
            }
            if !(a.wind_mps.0.is_finite() && a.wind_mps.1.is_finite())
                || Vec2::new(a.wind_mps.0, a.wind_mps.1).length() >= a.airspeed_mps
            {
                return err(
                    f("aircraft.wind_mps"),
                    "must be finite and slower than the airspeed",
                );
            }
            match &g.controller {
                ControllerSpec::Constant(b) if !b.is_finite() => {
                    return err(f("controller"), "bank must be finite");
                }
                ControllerSpec::Scripted(c) => {
                    if !(c.final_m > 0.0
                        && c.steer_tau_s > 0.0
                        && c.weave_m >= 0.0
                        && c.margin_m >= 0.0)
                        || !(0.0..90.0).contains(&c.max_offset_deg)
                    {
                        return err(
                            f("controller"),
                            "needs final_m > 0, steer_tau_s > 0, weave_m ≥ 0, margin_m ≥ 0, 0 ≤ max_offset_deg < 90",
                        );
                    }
                }
                ControllerSpec::Mcts(c) => {
                    if c.steps == 0 || c.samples == 0 || c.horizon == 0 {
                        return err(
                            f("controller"),
                            "steps, samples and horizon must be at least 1",
                        );
                    }
                    if (c.steps as u64) * (c.samples as u64) * (c.horizon as u64) > 50_000_000 {
                        return err(
                            f("controller"),
                            "steps × samples × horizon must stay below 50 000 000 (memory)",
                        );
                    }
                    if !(c.sigma_rad >= 0.0
                        && c.sigma_rad.is_finite()
                        && c.tau_m > 0.0
                        && c.tau_m.is_finite())
                    {
                        return err(f("controller"), "needs sigma_rad ≥ 0 and tau_m > 0");
                    }
                }
                ControllerSpec::Mbop(c) => {
                    if c.n == 0 || c.horizon == 0 || c.replan_every == 0 {
                        return err(
                            f("controller"),
                            "n, horizon and replan_every must be at least 1",
                        );
                    }
                    if !(c.sigma >= 0.0 && c.sigma.is_finite())
                        || !(0.0..=1.0).contains(&c.beta)
                        || !(c.kappa >= 0.0 && c.kappa.is_finite())
                    {
                        return err(
                            f("controller"),
                            "needs sigma ≥ 0, 0 ≤ beta ≤ 1 and kappa ≥ 0",
                        );
                    }
                }
                _ => {}
            }
            if let Err(m) = g.controller.check_model(&mut checked_models) {
                return err(f("controller"), m);
            }
            let t = &self.maps[mi].terrain;
            let n = t.size as f32;
            let s = &g.start;
            let (cx, cy, cz) = s.centre_tiles;
            let (hx, hy) = s.half_xy_tiles;
            if !(hx >= 0.0 && hy >= 0.0 && s.depth_tiles >= 0.0) {
                return err(f("start.half_xy_tiles"), "extents must be ≥ 0");
            }
            if !(cx - hx >= 0.0 && cx + hx <= n && cy - hy >= 0.0 && cy + hy <= n) {
                return err(
                    f("start.centre_tiles"),
                    format!(
                        "start box x {}..{}, y {}..{} tiles is not inside the {}×{} map",
                        cx - hx,
                        cx + hx,
                        cy - hy,
                        cy + hy,
                        t.size,
                        t.size
                    ),
                );
            }
            let ztop = cz * t.tile_m;
            let zbot = (cz - s.depth_tiles) * t.tile_m;
            if !(zbot > 0.0 && ztop <= l.z_max_m) {
                return err(
                    f("start.centre_tiles"),
                    format!(
                        "start heights {zbot}..{ztop} m must lie in (0, z_max_m = {}]",
                        l.z_max_m
                    ),
                );
            }
            match &s.heading_deg {
                HeadingSpec::Fixed(h) if !h.is_finite() => {
                    return err(f("start.heading_deg"), "must be finite");
                }
                HeadingSpec::Uniform(a, b) if !(a.is_finite() && b.is_finite() && a <= b) => {
                    return err(f("start.heading_deg"), "needs finite lo ≤ hi");
                }
                _ => {}
            }
            if let Some(goal) = &g.goal {
                self.validate_goal(goal, &f("goal"), Some(mi))?;
            }
            if let Some(c) = &g.camera {
                if !(1..=8192).contains(&c.width) || !(1..=8192).contains(&c.height) {
                    return err(
                        f("camera"),
                        format!(
                            "frame size must be 1..=8192 pixels, got {}×{}",
                            c.width, c.height
                        ),
                    );
                }
                if !(c.fov_deg > 0.0 && c.fov_deg < 90.0) {
                    return err(
                        f("camera.fov_deg"),
                        format!("must be in (0, 90) degrees, got {}", c.fov_deg),
                    );
                }
                if c.every_steps == 0 {
                    return err(f("camera.every_steps"), "must be at least 1");
                }
            }
        }
        Ok(())
    }

    fn validate_goal(
        &self,
        goal: &GoalSpec,
        field: &str,
        map: Option<usize>,
    ) -> Result<(), (String, String)> {
        let maps: Vec<usize> = match map {
            Some(m) => vec![m],
            None => (0..self.maps.len()).collect(),
        };
        for mi in maps {
            let t = &self.maps[mi].terrain;
            let ext = t.extent_m();
            let p = match goal {
                GoalSpec::Poi | GoalSpec::PoiAnyGrass => continue,
                GoalSpec::Tile(x, y) => {
                    if *x >= t.size || *y >= t.size {
                        return Err((
                            field.into(),
                            format!("tile ({x}, {y}) is outside the {}×{} map", t.size, t.size),
                        ));
                    }
                    continue;
                }
                GoalSpec::Metres(x, y) => Vec2::new(*x, *y),
            };
            if !(p.x >= 0.0 && p.y >= 0.0 && p.x < ext && p.y < ext) {
                return Err((
                    field.into(),
                    format!("({}, {}) m is outside the {ext} m map", p.x, p.y),
                ));
            }
        }
        Ok(())
    }
}
