//! [`BcConfig`] and [`MbopConfig`]: the settings of the learned controllers, written in a
//! scenario as `Bc(BcConfig(model: …))` and `Mbop(MbopConfig(model: …, …))`, and their checks
//! (settings in range, and the model folder loads: for MBOP with its dynamics and value). Each
//! config is also the aircraft's controller component, which [`super::LearnedPlugin`] watches
//! for.

use crate::controller::ControllerConfig;
use crate::learn::{MbopParams, ModelSet};
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::Path;

/// A behaviour-cloning controller: the model folder (made by `engine train`).
#[derive(Component, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BcConfig {
    /// Model folder (relative paths: to the working directory).
    pub model: String,
}

/// An MBOP controller: the model folder and the TrajOpt settings (PAPER §6 names).
#[derive(Component, Clone, Debug, PartialEq, Serialize, Deserialize)]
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
    /// Propose trajectory n with policy member n mod K alone (MBOP's ensemble of
    /// behaviour-cloning heads; `MbopParams::policy_heads`). Default false: from the
    /// members' mean.
    #[serde(default)]
    pub policy_heads: bool,
}

fn d_mbop_n() -> usize {
    MbopParams::default().n
}
fn d_mbop_h() -> usize {
    MbopParams::default().horizon
}
fn d_mbop_sigma() -> f32 {
    MbopParams::default().sigma
}
fn d_mbop_beta() -> f32 {
    MbopParams::default().beta
}
fn d_mbop_kappa() -> f32 {
    MbopParams::default().kappa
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
            policy_heads: false,
        }
    }

    /// The TrajOpt parameters.
    pub fn params(&self) -> MbopParams {
        MbopParams {
            n: self.n,
            horizon: self.horizon,
            sigma: self.sigma,
            beta: self.beta,
            kappa: self.kappa,
            policy_heads: self.policy_heads,
        }
    }
}

/// Loads the models of `dir` once per key (`mbop` also needs the dynamics and value).
fn check_models(dir: &str, mbop: bool, checked: &mut HashSet<String>) -> Result<(), String> {
    let key = format!("{mbop}:{dir}");
    if checked.contains(&key) {
        return Ok(());
    }
    let set = ModelSet::load(Path::new(dir)).map_err(|e| format!("cannot load the model: {e}"))?;
    if mbop {
        set.mbop().map_err(|e| e.to_string())?;
    }
    checked.insert(key);
    Ok(())
}

/// A per-aircraft goal needs an observation that is relative to the goal and nothing else:
/// v2. A v1 model also reads absolute x, y and θ, learnt around one goal of one map.
fn goal_relative(dir: &str) -> Result<(), String> {
    let set = ModelSet::load(Path::new(dir)).map_err(|e| format!("cannot load the model: {e}"))?;
    match set.policy.obs() {
        crate::observation::ObsVersion::V1 => Err(format!(
            "the model in {dir} reads observation v1 (absolute x, y and θ, learnt around one \
             goal): it cannot fly to a goal chosen per aircraft; use a v2 model (for example \
             models/general) or a fixed goal"
        )),
        _ => Ok(()),
    }
}

/// The methods both learned configs share: the model folder, its check and the attachment.
macro_rules! learned_config_common {
    ($mbop:expr) => {
        fn model(&self) -> Option<&str> {
            Some(&self.model)
        }

        fn model_mut(&mut self) -> Option<&mut String> {
            Some(&mut self.model)
        }

        fn check_model(&self, checked: &mut HashSet<String>) -> Result<(), String> {
            check_models(&self.model, $mbop, checked)
        }

        fn attach(&self, aircraft: &mut EntityWorldMut) {
            aircraft.insert(self.clone());
        }

        fn flies_any_goal(&self) -> Result<(), String> {
            goal_relative(&self.model)
        }
    };
}

impl ControllerConfig for BcConfig {
    fn label(&self) -> String {
        "bc".into()
    }

    fn validate(&self) -> Result<(), String> {
        Ok(())
    }

    learned_config_common!(false);
}

// `!(x >= 0.0)` is deliberate: it also refuses NaN.
#[allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)]
impl ControllerConfig for MbopConfig {
    fn label(&self) -> String {
        "mbop".into()
    }

    fn validate(&self) -> Result<(), String> {
        let c = self;
        if c.n == 0 || c.horizon == 0 || c.replan_every == 0 {
            return Err("n, horizon and replan_every must be at least 1".into());
        }
        if !(c.sigma >= 0.0 && c.sigma.is_finite())
            || !(0.0..=1.0).contains(&c.beta)
            || !(c.kappa >= 0.0 && c.kappa.is_finite())
        {
            return Err("needs sigma ≥ 0, 0 ≤ beta ≤ 1 and kappa ≥ 0".into());
        }
        Ok(())
    }

    learned_config_common!(true);
}
