//! Scenario files: the RON schema, loading with precise errors, validation, and spawning.
//!
//! A scenario names its maps (terrain seeds and parameters), its aircraft groups (count, start
//! distribution, controller, aircraft parameters, health, map, goal), the default goal, the
//! limits, the seed and the outputs. Every error is a [`ScenarioError`] naming the file, line,
//! column and field. Angles in files are degrees where the field name says so
//! (`bank_limit_deg`); positions are in tiles where the name says so (`centre_tiles`),
//! everything else is SI.
//!
//! The parts, one job a file:
//! * this file: [`Scenario`], loading ([`Scenario::load`]) and [`ScenarioError`];
//! * `schema.rs`: maps, goals, starts, aircraft, groups, limits, outputs;
//! * `controller.rs`: [`ControllerSpec`], which delegates to each controller plugin's config;
//! * `evaluation.rs`: evaluation matrices and their expansion into groups;
//! * `validate.rs`: [`Scenario::validate`];
//! * `locate.rs`: finding a field's line and column in the source text;
//! * `memory.rs`: the memory a scenario needs, refused before allocating when it does not fit;
//! * `worlds.rs`: the world distribution of a dataset (`dataset: Some(Worlds(…))`);
//! * `spawn.rs`: spawning maps and aircraft into a world; `problem.rs`: a group's planning
//!   problem for the IS-MCTS planner.

pub mod controller;
pub mod evaluation;
pub mod locate;
pub mod memory;
mod problem;
pub mod schema;
mod spawn;
pub mod validate;
pub mod worlds;

pub use controller::ControllerSpec;
pub use evaluation::{Cell, Condition, EvalController, Evaluation, Sweep, SweepField};
pub use schema::{
    AircraftSpec, GoalSpec, GroupSpec, HeadingSpec, LandingSpec, Limits, MapSpec, Outputs,
    StartSpec,
};
pub use spawn::{
    Spawned, resolve_goal, sample_start as spawn_start, sample_start_in, spawn_scenario,
};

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

impl ScenarioError {
    /// An [`ScenarioError::Invalid`] for `field` of `file`, located in its `text` when known
    /// (1:1 otherwise): the one place a field path becomes a line and column.
    pub fn invalid(
        file: &Path,
        text: Option<&str>,
        field: &str,
        message: impl Into<String>,
    ) -> ScenarioError {
        let (line, col) = text.map_or((1, 1), |t| locate::locate(t, field));
        ScenarioError::Invalid {
            file: file.to_path_buf(),
            line,
            col,
            field: field.to_string(),
            message: message.into(),
        }
    }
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
    /// The worlds `engine dataset` draws its episodes from (default: the first MCTS group's
    /// map, goal and start box: the paper's single-map dataset).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset: Option<worlds::Worlds>,
    /// Step length and limits.
    #[serde(default)]
    pub limits: Limits,
    /// Outputs.
    #[serde(default)]
    pub outputs: Outputs,
    /// Crops destroyed by one aircraft are destroyed for all (default: per aircraft).
    #[serde(default)]
    pub shared_crop_destruction: bool,
    /// Landing sites and reachability (`BestReachable` goals, every trial's feasibility).
    #[serde(default)]
    pub landing: schema::LandingSpec,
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

impl Scenario {
    /// Replaces the master seed (`engine run --seed`). The seed drives the start states, so
    /// the start seed of every evaluation cell, fixed when the matrix expanded at load, is
    /// derived again from the new seed (each controller of a (condition, seed) pair still
    /// flies the same starts as the others). A group's own `start_seed` outside a matrix is
    /// left as written.
    pub fn set_seed(&mut self, seed: u64) {
        self.seed = seed;
        for g in &mut self.groups {
            if let Some(c) = &g.cell {
                g.start_seed = Some(evaluation::cell_start_seed(seed, &c.condition, c.seed));
            }
        }
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Scenario::from_str_named(&text, path)
    }

    /// Parses and validates scenario text; `file` names it in errors. A UTF-8 byte-order mark
    /// at the start is ignored.
    pub fn from_str_named(text: &str, file: &Path) -> Result<Scenario, ScenarioError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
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
            ScenarioError::invalid(file, Some(text), &field, message)
        };
        if let Some(ev) = &s.evaluation {
            ev.validate().map_err(locate_err)?;
            // A resolved scenario (written beside results) already holds its cells.
            if !s.groups.iter().any(|g| g.cell.is_some()) {
                let (sweep_conditions, sweep_maps) = ev.sweep_conditions(&s.maps);
                s.maps.extend(sweep_maps);
                let cells = ev.expand(s.seed, &sweep_conditions);
                s.groups.extend(cells);
            }
        }
        // Model folders are relative to the working directory, like every other path of a
        // run; they are made absolute when they exist, so the resolved scenario written
        // beside results still finds them.
        for g in &mut s.groups {
            let Some(model) = g.controller.model_mut() else {
                continue;
            };
            if let Ok(abs) = std::fs::canonicalize(&*model) {
                *model = abs.to_string_lossy().into_owned();
            }
        }
        s.validate().map_err(locate_err)?;
        Ok(s)
    }

    /// An [`ScenarioError::Invalid`] for `field`, located in the source text when known.
    pub fn invalid(&self, field: &str, message: impl Into<String>) -> ScenarioError {
        let file = self.source.as_deref().unwrap_or(Path::new("<scenario>"));
        ScenarioError::invalid(file, self.text.as_deref(), field, message)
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
}
