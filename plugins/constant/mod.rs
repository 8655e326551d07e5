//! `Constant(bank_deg)`: holds one bank angle for the whole flight.
//!
//! [`ConstantPlugin`] has no per-step system: when an aircraft with a `Constant` controller
//! appears, an observer writes its `ControlInput` once. It is the reference controller of the
//! kernel tests and of the step benchmarks (the step cost is then dynamics, collision and
//! termination only).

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
    add: On<Add<ControllerSpec>>,
    mut q: Query<(&ControllerSpec, &mut ControlInput)>,
) {
    let Ok((spec, mut input)) = q.get_mut(add.entity) else {
        return;
    };
    if let ControllerSpec::Constant(deg) = spec {
        input.bank = deg.to_radians();
    }
}
