//! [`MctsConfig`]: the IS-MCTS planner's settings (PAPER §5; paper defaults), written in a
//! scenario as `Mcts(MctsConfig(…))`, and their checks. The config is also the aircraft's
//! controller component, which [`super::MctsPlugin`] watches for.

use crate::controller::ControllerConfig;
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

/// Settings of the IS-MCTS planner (PAPER §5; paper defaults).
#[derive(Component, Clone, Debug, PartialEq, Serialize, Deserialize)]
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

/// The largest tree a plan may grow (steps × samples × horizon vertices), for memory.
pub const MAX_TREE: u64 = 50_000_000;

// `!(x >= 0.0)` is deliberate: it also refuses NaN.
#[allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)]
impl ControllerConfig for MctsConfig {
    fn label(&self) -> String {
        "mcts".into()
    }

    fn validate(&self) -> Result<(), String> {
        let c = self;
        if c.steps == 0 || c.samples == 0 || c.horizon == 0 {
            return Err("steps, samples and horizon must be at least 1".into());
        }
        if (c.steps as u64) * (c.samples as u64) * (c.horizon as u64) > MAX_TREE {
            return Err("steps × samples × horizon must stay below 50 000 000 (memory)".into());
        }
        if !(c.sigma_rad >= 0.0 && c.sigma_rad.is_finite() && c.tau_m > 0.0 && c.tau_m.is_finite())
        {
            return Err("needs sigma_rad ≥ 0 and tau_m > 0".into());
        }
        Ok(())
    }

    fn attach(&self, aircraft: &mut EntityWorldMut) {
        aircraft.insert(self.clone());
    }
}
