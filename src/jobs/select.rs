//! [`ScenarioJudge`]: flies a candidate policy on an evaluation scenario's starts, for
//! choosing a training run's checkpoint by closed-loop success
//! ([`crate::learn::TrainConfig::select`]).
//!
//! The scenario is an ordinary one (it runs with `engine run` as well, and then flies the
//! models it names). The judge keeps the groups of its first behaviour-cloning controller,
//! points them at the candidate's folder, flies them in a fresh engine world and counts the
//! safe landings in the target field. Every other group is left out, so the scenario may
//! compare the candidate's yardsticks (the planner, the shipped policy) when run on its own.

use crate::app::{RunOptions, run_scenario};
use crate::learn::LearnError;
use crate::learn::train::Judge;
use crate::plugins::learned::BcConfig;
use crate::scenario::{ControllerSpec, Scenario};
use std::path::{Path, PathBuf};

/// Flies candidate policies on the groups of a scenario's first BC controller.
#[derive(Clone, Debug)]
pub struct ScenarioJudge {
    /// The scenario, reduced to the groups that fly the candidate.
    scenario: Scenario,
    /// Its file, for errors.
    file: PathBuf,
    /// Engine settings of the flights.
    opts: RunOptions,
}

impl ScenarioJudge {
    /// Loads `file` and keeps the groups of its first BC controller: in an evaluation matrix
    /// the cells of the first controller whose spec is `Bc`, otherwise every `Bc` group. A
    /// scenario without one is refused, naming the file.
    pub fn load(file: &Path, opts: RunOptions) -> Result<Self, LearnError> {
        let mut s = Scenario::load(file)
            .map_err(|e| LearnError::Input(format!("field `select.scenario`: {e}")))?;
        let first = s
            .groups
            .iter()
            .find(|g| matches!(g.controller, ControllerSpec::Bc(_)))
            .map(|g| g.cell.as_ref().map(|c| c.controller.clone()))
            .ok_or_else(|| {
                LearnError::Input(format!(
                    "{}: field `select.scenario`: the scenario has no Bc controller to fly the candidate policy",
                    file.display()
                ))
            })?;
        s.groups.retain(|g| {
            matches!(g.controller, ControllerSpec::Bc(_))
                && g.cell.as_ref().map(|c| &c.controller) == first.as_ref()
        });
        Ok(ScenarioJudge {
            scenario: s,
            file: file.to_path_buf(),
            opts,
        })
    }

    /// Trials one judgement flies.
    pub fn trials(&self) -> u64 {
        self.scenario.groups.iter().map(|g| g.count as u64).sum()
    }
}

impl Judge for ScenarioJudge {
    fn judge(&mut self, dir: &Path) -> Result<(u64, u64), LearnError> {
        let mut s = self.scenario.clone();
        let model = std::fs::canonicalize(dir)
            .unwrap_or_else(|_| dir.to_path_buf())
            .to_string_lossy()
            .into_owned();
        for g in &mut s.groups {
            g.controller = ControllerSpec::Bc(BcConfig {
                model: model.clone(),
            });
        }
        let report = run_scenario(&s, &self.opts).map_err(|e| {
            LearnError::Input(format!(
                "{}: field `select.scenario`: cannot fly the candidate: {e}",
                self.file.display()
            ))
        })?;
        let success = report.aircraft.iter().filter(|a| a.success).count() as u64;
        Ok((success, report.aircraft.len() as u64))
    }
}
