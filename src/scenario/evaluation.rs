//! Evaluation matrices: `evaluation: Some(Evaluation(…))` in a scenario names conditions,
//! controllers and seeds; at load the matrix expands into one group per cell
//! (condition × seed × controller), with paired starts per (condition, seed).

use super::ControllerSpec;
use super::schema::{AircraftSpec, GoalSpec, GroupSpec, StartSpec, default_health};
use crate::seed::mix;
use serde::{Deserialize, Serialize};

/// An evaluation matrix (issue-level name: conditions × controllers × seeds × aircraft per
/// cell). Every (condition, seed) pair has its own start sample, flown by every controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Evaluation {
    /// Conditions (rows of the report; may be empty when `sweeps` are given).
    #[serde(default)]
    pub conditions: Vec<Condition>,
    /// Controllers (series of the report).
    pub controllers: Vec<EvalController>,
    /// Seeds per (condition, controller): independent start samples and random streams.
    #[serde(default = "default_eval_seeds")]
    pub seeds: u32,
    /// Aircraft per (condition, controller, seed).
    #[serde(default = "default_per_cell")]
    pub per_cell: u32,
    /// Severity sweeps: each expands into one condition per value, in order, after
    /// `conditions` (named `<sweep>_<value>`), and the report draws success against severity.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sweeps: Vec<Sweep>,
}

/// A severity sweep: one quantity stepped over `values` from a base condition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// Name: the conditions are `<name>_<value>`, the chart `sweep_<name>.png`.
    pub name: String,
    /// What is stepped.
    pub field: SweepField,
    /// The steps, in the order of the curve.
    pub values: Vec<f32>,
    /// What every step shares (its `name` is ignored; default: the paper's set-up).
    #[serde(default)]
    pub base: Option<Condition>,
}

/// The quantity a sweep steps.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum SweepField {
    /// Steady wind speed, m/s, blowing towards this heading (degrees from east towards
    /// north).
    WindMps(f32),
    /// Top of the start box, m (its depth is the base's).
    StartHeightM,
    /// Sink rate, m/s.
    SinkRateMps,
    /// Forest tree density of the base's map (a map per step, `<map>_<sweep>_<value>`).
    ForestDensity,
}

impl SweepField {
    /// Axis label of the curve.
    pub fn label(&self) -> String {
        match self {
            SweepField::WindMps(h) => format!("wind towards {h}°, m/s"),
            SweepField::StartHeightM => "start height (top of the box), m".into(),
            SweepField::SinkRateMps => "sink rate, m/s".into(),
            SweepField::ForestDensity => "forest tree density".into(),
        }
    }
}

impl Sweep {
    /// Name of the condition of step `v`.
    pub fn condition_name(&self, v: f32) -> String {
        format!("{}_{}", self.name, v)
    }

    /// The conditions and (for a tree-density sweep) the maps of the steps; `maps` are the
    /// scenario's maps (the base's map gives the tile size of a start height).
    pub fn expand(&self, maps: &[super::MapSpec]) -> (Vec<Condition>, Vec<super::MapSpec>) {
        let base = self.base.clone().unwrap_or(Condition {
            name: String::new(),
            map: None,
            start: None,
            goal: None,
            aircraft: None,
            health: None,
        });
        let map_i = base
            .map
            .as_ref()
            .and_then(|n| maps.iter().position(|m| &m.name == n))
            .unwrap_or(0);
        let mut conds = Vec::new();
        let mut new_maps = Vec::new();
        for &v in &self.values {
            let mut c = base.clone();
            c.name = self.condition_name(v);
            match self.field {
                SweepField::WindMps(h) => {
                    let mut a = c.aircraft.clone().unwrap_or_default();
                    let r = h.to_radians();
                    a.wind_mps = (v * r.cos(), v * r.sin());
                    c.aircraft = Some(a);
                }
                SweepField::StartHeightM => {
                    let mut st = c.start.clone().unwrap_or_default();
                    let tile = maps.get(map_i).map_or(16.0, |m| m.terrain.tile_m);
                    st.centre_tiles.2 = v / tile;
                    c.start = Some(st);
                }
                SweepField::SinkRateMps => {
                    let mut a = c.aircraft.clone().unwrap_or_default();
                    a.sink_rate_mps = v;
                    c.aircraft = Some(a);
                }
                SweepField::ForestDensity => {
                    if let Some(m) = maps.get(map_i) {
                        let mut m = m.clone();
                        m.name = format!("{}_{}", m.name, c.name);
                        m.terrain.forest_density = v as f64;
                        c.map = Some(m.name.clone());
                        new_maps.push(m);
                    }
                }
            }
            conds.push(c);
        }
        (conds, new_maps)
    }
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

/// The start seed of the (condition, seed index) pair `condition`, `k` of a matrix in a
/// scenario whose master seed is `scenario_seed`: every controller of the pair flies the
/// starts it draws.
pub fn cell_start_seed(scenario_seed: u64, condition: &str, k: u32) -> u64 {
    mix(
        scenario_seed ^ 0xe7a1_0000_0000_0000,
        mix(crate::seed::key(condition), k as u64),
    )
}

/// The most cells (groups) an evaluation matrix may expand into.
pub const MAX_CELLS: u64 = 100_000;

impl Evaluation {
    /// The conditions of every sweep in order, and the maps they add (see [`Sweep::expand`]).
    pub fn sweep_conditions(
        &self,
        maps: &[super::MapSpec],
    ) -> (Vec<Condition>, Vec<super::MapSpec>) {
        let (mut conds, mut new_maps) = (Vec::new(), Vec::new());
        for sw in &self.sweeps {
            let (c, m) = sw.expand(maps);
            conds.extend(c);
            new_maps.extend(m);
        }
        (conds, new_maps)
    }

    /// The groups of the matrix (its conditions, then `sweep_conditions`), condition-major, then seed, then controller. The start seed
    /// of a (condition, seed) pair is derived from the scenario seed and the condition's
    /// *name*, so every controller of that pair flies the same starts, and a condition flies
    /// the same starts whatever other conditions the matrix holds. (The aircraft's own
    /// streams are keyed by the group name, `condition/controller/seed`: see
    /// [`super::spawn::spawn_scenario`].)
    pub fn expand(&self, scenario_seed: u64, sweep_conditions: &[Condition]) -> Vec<GroupSpec> {
        let mut out = Vec::new();
        for c in self.conditions.iter().chain(sweep_conditions) {
            for k in 0..self.seeds {
                let start_seed = cell_start_seed(scenario_seed, &c.name, k);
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
        if self.conditions.is_empty() && self.sweeps.is_empty() {
            return err("conditions", "the matrix has no condition and no sweep");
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
        let mut sweep_names = std::collections::HashSet::new();
        for (i, sw) in self.sweeps.iter().enumerate() {
            let f = |n: &str| format!("evaluation.sweeps[{i}].{n}");
            super::validate::check_name(&sw.name).map_err(|m| (f("name"), m))?;
            if !sweep_names.insert(sw.name.as_str()) {
                return Err((f("name"), "sweep names must be unique".into()));
            }
            if sw.values.is_empty() {
                return Err((f("values"), "the sweep has no steps".into()));
            }
            if let Some(v) = sw.values.iter().find(|v| !v.is_finite()) {
                return Err((f("values"), format!("{v} is not a finite number")));
            }
            let mut seen = std::collections::HashSet::new();
            if let Some(v) = sw.values.iter().find(|v| !seen.insert(v.to_bits())) {
                return Err((f("values"), format!("{v} is listed twice")));
            }
            if let SweepField::WindMps(h) = sw.field
                && !h.is_finite()
            {
                return Err((f("field"), "the wind heading must be finite".into()));
            }
        }
        let cells = (self.conditions.len() as u64)
            .saturating_mul(self.controllers.len() as u64)
            .saturating_mul(self.seeds as u64);
        if cells > MAX_CELLS {
            return Err((
                "evaluation.seeds".into(),
                format!(
                    "the matrix has {cells} cells (conditions × controllers × seeds); at most \
                     {MAX_CELLS} (run larger studies as several scenarios or seeds)"
                ),
            ));
        }
        // Sets, not pairwise scans: a file may list very many names.
        let mut names = std::collections::HashSet::new();
        for (i, c) in self.conditions.iter().enumerate() {
            let field = || format!("evaluation.conditions[{i}].name");
            super::validate::check_name(&c.name).map_err(|m| (field(), m))?;
            if !names.insert(c.name.as_str()) {
                return Err((field(), "condition names must be unique".into()));
            }
        }
        let mut all: std::collections::HashSet<String> =
            names.iter().map(|n| n.to_string()).collect();
        for (i, sw) in self.sweeps.iter().enumerate() {
            for v in &sw.values {
                let name = sw.condition_name(*v);
                super::validate::check_name(&name)
                    .map_err(|m| (format!("evaluation.sweeps[{i}].values"), m))?;
                if !all.insert(name) {
                    return Err((
                        format!("evaluation.sweeps[{i}].name"),
                        format!(
                            "the step `{}` clashes with another condition",
                            sw.condition_name(*v)
                        ),
                    ));
                }
            }
        }
        let mut checked = std::collections::HashSet::new();
        let mut names = std::collections::HashSet::new();
        for (i, c) in self.controllers.iter().enumerate() {
            let field = || format!("evaluation.controllers[{i}].name");
            super::validate::check_name(&c.name).map_err(|m| (field(), m))?;
            if !names.insert(c.name.as_str()) {
                return Err((field(), "controller names must be unique".into()));
            }
            c.controller
                .check_model(&mut checked)
                .map_err(|m| (format!("evaluation.controllers[{i}].controller"), m))?;
        }
        Ok(())
    }
}
