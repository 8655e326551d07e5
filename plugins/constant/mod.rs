//! `Constant(bank_deg)`: holds one bank angle for the whole flight.
//!
//! [`ConstantPlugin`] has no per-step system: when an aircraft gets its [`ConstantConfig`],
//! an observer writes its `ControlInput` once. It is the reference controller of the
//! kernel tests and of the step benchmarks (the step cost is then dynamics, collision and
//! termination only).

pub mod config;

pub use config::ConstantConfig;

use crate::prelude::*;

/// Sets the bank of `Constant` aircraft when they spawn.
pub struct ConstantPlugin;

impl Plugin for ConstantPlugin {
    fn build(&self, app: &mut App) {
        app.add_observer(set_constant_bank);
    }
}

/// Observer: a new `Constant(deg)` aircraft gets its bank command.
pub fn set_constant_bank(
    add: On<Add<ConstantConfig>>,
    mut q: Query<(&ConstantConfig, &mut ControlInput)>,
) {
    let Ok((cfg, mut input)) = q.get_mut(add.entity) else {
        return;
    };
    input.bank = cfg.bank_deg.to_radians();
}
