//! [`ControllerSpec`]: which controller flies a group. Every variant wraps the configuration
//! type of a controller plugin, which owns its settings and their checks
//! ([`crate::controller::ControllerConfig`]); this enum only delegates. A new controller is a
//! folder under `plugins/` plus one line in the list below.

use crate::controller::ControllerConfig;
use crate::plugins::constant::ConstantConfig;
use crate::plugins::learned::{BcConfig, MbopConfig};
use crate::plugins::mcts::MctsConfig;
use crate::plugins::scripted::ScriptedConfig;
use bevy_ecs::world::EntityWorldMut;
use serde::{Deserialize, Serialize};

macro_rules! controllers {
    ($($(#[$doc:meta])* $variant:ident($config:ty),)*) => {
        /// Which controller flies a group. Each variant is served by a controller plugin.
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        pub enum ControllerSpec {
            $($(#[$doc])* $variant($config),)*
            /// The bank is written from outside the engine each step (the Python environment,
            /// [`crate::vecenv`]); no controller plugin touches it. Not available in scenario
            /// files.
            #[serde(skip)]
            External,
        }

        impl ControllerSpec {
            /// The plugin's configuration (`None` for [`ControllerSpec::External`]).
            pub fn config(&self) -> Option<&dyn ControllerConfig> {
                match self {
                    $(ControllerSpec::$variant(c) => Some(c),)*
                    ControllerSpec::External => None,
                }
            }

            fn config_mut(&mut self) -> Option<&mut dyn ControllerConfig> {
                match self {
                    $(ControllerSpec::$variant(c) => Some(c),)*
                    ControllerSpec::External => None,
                }
            }
        }
    };
}

controllers! {
    /// Hold a fixed bank, degrees (`plugins/constant`).
    Constant(ConstantConfig),
    /// The scripted glide controller (`plugins/scripted`).
    Scripted(ScriptedConfig),
    /// The IS-MCTS planner: plans at the start (optionally re-plans) and flies the plan
    /// (`plugins/mcts`).
    Mcts(MctsConfig),
    /// Behaviour cloning: the learned policy π(s, a_prev) flies the aircraft
    /// (`plugins/learned`).
    Bc(BcConfig),
    /// MBOP-TrajOpt over the learned policy, dynamics and value (PAPER §6, `plugins/learned`).
    Mbop(MbopConfig),
}

impl ControllerSpec {
    /// Holds `bank_deg` degrees.
    pub const fn constant(bank_deg: f32) -> Self {
        ControllerSpec::Constant(ConstantConfig::new(bank_deg))
    }

    /// Short name used in tables.
    pub fn label(&self) -> String {
        self.config()
            .map_or_else(|| "external".into(), |c| c.label())
    }

    /// Checks the settings (the error says why; the caller names the field).
    pub fn validate(&self) -> Result<(), String> {
        self.config().map_or(Ok(()), |c| c.validate())
    }

    /// The model folder of a learned controller.
    pub fn model(&self) -> Option<&str> {
        self.config().and_then(|c| c.model())
    }

    /// The model folder, to resolve it at load.
    pub fn model_mut(&mut self) -> Option<&mut String> {
        self.config_mut().and_then(|c| c.model_mut())
    }

    /// Checks that a learned controller's models load; `checked` holds the folders already
    /// found good, so each folder of a scenario is read once however many groups name it.
    pub fn check_model(
        &self,
        checked: &mut std::collections::HashSet<String>,
    ) -> Result<(), String> {
        self.config().map_or(Ok(()), |c| c.check_model(checked))
    }

    /// Whether the controller can fly to a per-aircraft goal (see
    /// [`ControllerConfig::flies_any_goal`]).
    pub fn flies_any_goal(&self) -> Result<(), String> {
        self.config().map_or(Ok(()), |c| c.flies_any_goal())
    }

    /// Attaches the controller to a spawned aircraft (nothing for `External`).
    pub fn attach(&self, aircraft: &mut EntityWorldMut) {
        if let Some(c) = self.config() {
            c.attach(aircraft);
        }
    }
}
