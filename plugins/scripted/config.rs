//! [`ScriptedConfig`]: the settings of the scripted glide controller, written in a scenario as
//! `Scripted(ScriptedConfig(…))`, and their checks. The config is also the aircraft's
//! controller component, which [`super::ScriptedPlugin`] watches for.

use crate::controller::ControllerConfig;
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

/// Settings of the scripted glide controller.
#[derive(Component, Clone, Debug, PartialEq, Serialize, Deserialize)]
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

// `!(x > 0.0)` is deliberate: it also refuses NaN.
#[allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)]
impl ControllerConfig for ScriptedConfig {
    fn label(&self) -> String {
        "scripted".into()
    }

    fn validate(&self) -> Result<(), String> {
        let c = self;
        if !(c.final_m > 0.0 && c.steer_tau_s > 0.0 && c.weave_m >= 0.0 && c.margin_m >= 0.0)
            || !(0.0..90.0).contains(&c.max_offset_deg)
        {
            return Err(
                "needs final_m > 0, steer_tau_s > 0, weave_m ≥ 0, margin_m ≥ 0, 0 ≤ max_offset_deg < 90"
                    .into(),
            );
        }
        Ok(())
    }

    fn attach(&self, aircraft: &mut EntityWorldMut) {
        aircraft.insert(self.clone());
    }
}
