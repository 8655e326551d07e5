//! Swappable controllers and other feature plugins.
//!
//! Each plugin uses only the engine's core (`crate::prelude` and core modules), never another
//! plugin, so any of them could move to its own crate. A controller plugin owns its
//! configuration type (`config.rs`, a [`ControllerConfig`](crate::controller::ControllerConfig)
//! and the aircraft's controller component), watches for aircraft that get it, sets them up,
//! and adds one system in `SimSystems::Control` that writes their `ControlInput`. The
//! scenario's [`ControllerSpec`](crate::scenario::ControllerSpec) only lists the configs. All
//! controller plugins are registered together, so many policies fly in one world.

pub mod constant;
pub mod learned;
pub mod mcts;
#[cfg(feature = "rerun")]
pub mod rerun;
pub mod scripted;

use bevy_app::{PluginGroup, PluginGroupBuilder};

/// Every built-in controller plugin.
pub struct ControllerPlugins;

impl PluginGroup for ControllerPlugins {
    fn build(self) -> PluginGroupBuilder {
        PluginGroupBuilder::start::<Self>()
            .add(constant::ConstantPlugin)
            .add(learned::LearnedPlugin)
            .add(mcts::MctsPlugin)
            .add(scripted::ScriptedPlugin)
    }
}
