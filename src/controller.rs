//! What a controller plugin provides to the scenario layer.
//!
//! A controller plugin (`plugins/<name>/`) owns its configuration type: the settings a scenario
//! file writes inside its variant of [`crate::scenario::ControllerSpec`]. The type implements
//! [`ControllerConfig`], so the scenario only delegates: it asks the config to check itself,
//! to name itself in tables and to attach itself to a spawned aircraft. The config is also the
//! aircraft's controller component: the plugin's observer on `Add<Config>` sets the aircraft
//! up, and its control system queries the config directly. A new controller is therefore one
//! folder under `plugins/` plus one line in the scenario's controller list.

use bevy_ecs::world::EntityWorldMut;

/// The configuration of one controller, as a scenario names it.
pub trait ControllerConfig {
    /// Short name used in tables and results.
    fn label(&self) -> String;

    /// Checks the settings; the error says what is wrong (the scenario adds the field path).
    fn validate(&self) -> Result<(), String>;

    /// The model folder a learned controller loads, if any.
    fn model(&self) -> Option<&str> {
        None
    }

    /// The model folder, to resolve it against the working directory at load.
    fn model_mut(&mut self) -> Option<&mut String> {
        None
    }

    /// Checks that the models this controller needs load; `checked` holds the keys of the
    /// folders already found good, so a folder named by many groups is read once.
    fn check_model(&self, checked: &mut std::collections::HashSet<String>) -> Result<(), String> {
        let _ = checked;
        Ok(())
    }

    /// Whether the controller can fly to a goal chosen per aircraft (`BestReachable`): the
    /// error says why not. Controllers that read their aircraft's `Goal` can.
    fn flies_any_goal(&self) -> Result<(), String> {
        Ok(())
    }

    /// Attaches the controller to a spawned aircraft: inserts the config as its component.
    fn attach(&self, aircraft: &mut EntityWorldMut);
}
