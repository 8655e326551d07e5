//! [`ConstantConfig`]: the bank a `Constant(deg)` controller holds, and its check. It is
//! written in a scenario as a bare number (`Constant(10.0)`, serde-transparent) and is also
//! the aircraft's controller component.

use crate::controller::ControllerConfig;
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

/// A constant bank, degrees.
#[derive(Component, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ConstantConfig {
    /// Bank, degrees (positive turns left).
    pub bank_deg: f32,
}

impl ConstantConfig {
    /// Holds `bank_deg` degrees.
    pub const fn new(bank_deg: f32) -> Self {
        ConstantConfig { bank_deg }
    }
}

impl ControllerConfig for ConstantConfig {
    fn label(&self) -> String {
        format!("constant({}°)", self.bank_deg)
    }

    fn validate(&self) -> Result<(), String> {
        if !self.bank_deg.is_finite() {
            return Err("bank must be finite".into());
        }
        Ok(())
    }

    fn attach(&self, aircraft: &mut EntityWorldMut) {
        aircraft.insert(*self);
    }
}
