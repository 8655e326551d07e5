//! [`ScriptedConfig`]: the settings of the scripted glide controller, written in a scenario as
//! `Scripted(ScriptedConfig(…))`, and their checks. The config is also the aircraft's
//! controller component, which [`super::ScriptedPlugin`] watches for.

use crate::controller::ControllerConfig;
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

/// How the scripted controller flies to its strip.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Guidance {
    /// Air-mass Dubins paths to the final, with energy management ([`super::path`]).
    #[default]
    Path,
    /// The still-air traffic pattern (the module docs of [`super`]).
    Pattern,
}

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
    /// Pattern or path guidance.
    pub guidance: Guidance,
    /// Path guidance: turn radius of the planned paths as a multiple of the full-bank radius.
    pub path_radius_factor: f32,
    /// Path guidance: shortest straight final, m.
    pub path_final_m: f32,
    /// Path guidance: height the planned path keeps to spare, m (less on a strip whose slack
    /// cannot carry it off: landing long on half the slack takes what the strip has).
    pub path_margin_m: f32,
    /// Path guidance: how far inside the map's edge the paths and orbits stay, m.
    pub path_edge_m: f32,
    /// Path guidance, for an aircraft with a chosen landing site: when the path to its strip
    /// is lost, fly to another strip of the same field that can still be reached
    /// ([`super::path::other_strip`]). Written out only when off, so resolved scenarios
    /// written before it existed read the same.
    #[serde(skip_serializing_if = "is_on")]
    pub switch_strips: bool,
    /// Path guidance: when the path to the strip is lost and no other strip can be reached,
    /// or on the final when the straight glide would not stop clear in the field, land ahead
    /// in the target field: of the constant-bank holds whose straight glide stops clear in
    /// the field, the one that stops nearest the goal ([`super::ahead::land_ahead`]).
    /// Written out only when off.
    #[serde(skip_serializing_if = "is_on")]
    pub land_ahead: bool,
    /// Path guidance without memory: every decision is the one a scripted aircraft spawned
    /// in this state would make (the guide's mode, manoeuvre, search pause and last plan,
    /// and the landing-ahead latch, start afresh each step), so the command is a function
    /// of the state alone, as a policy's is. Off by default; written out only when on.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub memoryless: bool,
}

fn is_on(b: &bool) -> bool {
    *b
}

impl Default for ScriptedConfig {
    fn default() -> Self {
        ScriptedConfig {
            final_m: 1200.0,
            margin_m: 25.0,
            steer_tau_s: 3.0,
            max_offset_deg: 70.0,
            weave_m: 90.0,
            guidance: Guidance::Path,
            path_radius_factor: 1.1,
            path_final_m: 120.0,
            path_margin_m: 15.0,
            path_edge_m: 60.0,
            switch_strips: true,
            land_ahead: true,
            memoryless: false,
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
        if !(c.path_radius_factor.is_finite() && c.path_radius_factor >= 1.0)
            || !(c.path_final_m.is_finite() && c.path_final_m > 0.0)
            || !c.path_margin_m.is_finite()
            || !(c.path_edge_m.is_finite() && c.path_edge_m >= 0.0)
        {
            return Err(
                "needs path_radius_factor ≥ 1, path_final_m > 0, a finite path_margin_m and path_edge_m ≥ 0".into(),
            );
        }
        Ok(())
    }

    fn attach(&self, aircraft: &mut EntityWorldMut) {
        aircraft.insert(self.clone());
    }
}
