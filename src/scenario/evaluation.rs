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

/// The most cells (groups) an evaluation matrix may expand into.
pub const MAX_CELLS: u64 = 100_000;

impl Evaluation {
    /// The groups of the matrix, condition-major, then seed, then controller. The start seed
    /// of a (condition, seed) pair is derived from the scenario seed and the condition's
    /// *name*, so every controller of that pair flies the same starts, and a condition flies
    /// the same starts whatever other conditions the matrix holds. (The aircraft's own
    /// streams are keyed by the group name, `condition/controller/seed`: see
    /// [`super::spawn::spawn_scenario`].)
    pub fn expand(&self, scenario_seed: u64) -> Vec<GroupSpec> {
        let mut out = Vec::new();
        for c in &self.conditions {
            for k in 0..self.seeds {
                let start_seed = mix(
                    scenario_seed ^ 0xe7a1_0000_0000_0000,
                    mix(crate::seed::key(&c.name), k as u64),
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
