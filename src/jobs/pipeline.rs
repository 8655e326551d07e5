//! `engine pipeline`: the presets (dataset size, network size, training steps) and the
//! evaluation scenario that flies MCTS, BC and MBOP on the same starts. The command line
//! (`main.rs`) runs the three stages with its progress output.

use crate::plugins::learned::{BcConfig, MbopConfig};
use crate::scenario::{ControllerSpec, GroupSpec, Scenario};

/// A pipeline preset.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Preset {
    /// Demonstrations to keep.
    pub episodes: u64,
    /// Hidden layer widths of every network.
    pub hidden: Vec<usize>,
    /// Training steps per network (early stopping may end sooner).
    pub steps: u64,
}

impl Preset {
    /// The preset called `name`: `small` (the shipped models' recipe,
    /// `models/default.train.ron`) or `paper` (the paper's network and steps).
    pub fn named(name: &str) -> Result<Preset, String> {
        match name {
            "small" => Ok(Preset {
                episodes: 500,
                hidden: vec![256, 256],
                steps: 20_000,
            }),
            "paper" => Ok(Preset {
                episodes: 500,
                hidden: vec![500, 500],
                steps: 20_000,
            }),
            other => Err(format!(
                "--preset: `{other}` is not a preset (small, paper)"
            )),
        }
    }
}

/// The evaluation scenario: group `gi` of `s` (its starts, map, goal and aircraft) flown by
/// `eval` aircraft each of MCTS (the group's own settings), BC and MBOP with the models in
/// `models`.
pub fn evaluation_scenario(s: &Scenario, gi: usize, eval: u32, models: &str) -> Scenario {
    let mut e = s.clone();
    let base = e.groups[gi].clone();
    e.groups = vec![
        GroupSpec {
            name: "mcts".into(),
            count: eval,
            ..base.clone()
        },
        GroupSpec {
            name: "bc".into(),
            count: eval,
            controller: ControllerSpec::Bc(BcConfig {
                model: models.to_string(),
            }),
            ..base.clone()
        },
        GroupSpec {
            name: "mbop".into(),
            count: eval,
            controller: ControllerSpec::Mbop(MbopConfig::new(models)),
            ..base
        },
    ];
    e
}
