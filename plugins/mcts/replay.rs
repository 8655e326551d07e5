//! Replaying recorded plans in the full simulation: [`ReplayPlugin`] lets an aircraft that
//! carries [`ReplayBanks`] fly them step by step (then wings level) and logs every step's
//! state into its [`TrajectoryLog`]. The dataset job ([`crate::jobs::dataset`]) adds it to its
//! replay worlds; no other world carries these systems.
//!
//! A closed-loop teacher (the scripted controller) can fly with [`TeacherNoise`] on its
//! commands: the noise is added after the controllers and before the dynamics, and the clean
//! commands are kept as labels.
//!
//! The systems are in [`ReplaySystems`]: the bank is written in `SimSystems::Control`, the
//! noise after it, and the log is taken after the dynamics and before the termination pass
//! removes `Active` from the aircraft that end in this step (so their last step is logged too).

use crate::aircraft::Active;
use crate::aircraft::KinematicsQuery;
use crate::prelude::*;

/// The replay systems.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ReplaySystems {
    /// Writes the replayed bank (inside `SimSystems::Control`).
    Fly,
    /// Adds a closed-loop teacher's noise to its command (after `SimSystems::Control`, before
    /// `SimSystems::Dynamics`).
    Noise,
    /// Logs the step's state (after `SimSystems::Dynamics`, before `SimSystems::Termination`).
    Log,
}

/// Registers [`fly_replay`] and [`log_trajectories`].
pub struct ReplayPlugin;

impl Plugin for ReplayPlugin {
    fn build(&self, app: &mut App) {
        app.configure_sets(
            SimSchedule,
            (
                ReplaySystems::Fly.in_set(SimSystems::Control),
                ReplaySystems::Noise
                    .after(SimSystems::Control)
                    .before(SimSystems::Dynamics),
                ReplaySystems::Log
                    .after(SimSystems::Dynamics)
                    .before(SimSystems::Termination),
            ),
        );
        app.add_systems(
            SimSchedule,
            (
                // Replayed aircraft have no controller config: their commands are disjoint from
                // every controller's.
                fly_replay
                    .in_set(ReplaySystems::Fly)
                    .ambiguous_with(SimSystems::Control),
                log_trajectories.in_set(ReplaySystems::Log),
                noisy_teacher.in_set(ReplaySystems::Noise),
            ),
        );
    }
}

/// A fixed bank sequence to fly (one per step from the start), then wings level: how the
/// dataset job replays plans in the full simulation.
#[derive(Component, Clone, Debug, Default, PartialEq)]
pub struct ReplayBanks(pub Vec<f32>);

/// Every step's (x, y, z, θ, applied bank) of an aircraft that carries it.
#[derive(Component, Clone, Debug, Default, PartialEq)]
pub struct TrajectoryLog(pub Vec<[f32; 5]>);

/// Noise on a closed-loop teacher's commands (DART: the dataset job flies its teacher with it,
/// so the demonstrations visit the states a policy's own errors lead to, and keeps the
/// teacher's clean commands as the labels). The noise is a first-order random walk,
/// n ← ρ n + N(0, σ), added to the command and clamped to the bank limit.
#[derive(Component, Clone, Debug)]
pub struct TeacherNoise {
    /// Standard deviation of each step's innovation, rad.
    pub sigma: f32,
    /// Correlation from one step to the next.
    pub rho: f32,
    /// The current offset, rad.
    pub offset: f32,
    /// Its random stream.
    pub rng: rand_pcg::Pcg64Mcg,
    /// The teacher's clean command of every step (the labels).
    pub labels: Vec<f32>,
}

/// Records each noisy teacher's clean command, then adds its noise to the command.
pub fn noisy_teacher(
    table: Res<AircraftTable>,
    mut q: Query<(&mut TeacherNoise, &mut ControlInput, &AircraftType), With<Active>>,
) {
    use rand_distr::{Distribution, StandardNormal};
    for (mut n, mut u, ty) in &mut q {
        let limit = table.0[ty.0 as usize].bank_limit;
        let n = &mut *n;
        n.labels.push(u.bank.clamp(-limit, limit));
        let z: f32 = <StandardNormal as Distribution<f32>>::sample(&StandardNormal, &mut n.rng);
        n.offset = n.rho * n.offset + n.sigma * z;
        u.bank = (u.bank + n.offset).clamp(-limit, limit);
    }
}

/// Writes the replayed bank of this step.
pub fn fly_replay(
    clock: Res<SimClock>,
    mut q: Query<(&ReplayBanks, &mut ControlInput), With<Active>>,
) {
    let i = clock.step as usize;
    for (b, mut input) in &mut q {
        input.bank = b.0.get(i).copied().unwrap_or(0.0);
    }
}

/// Appends this step's state to each trajectory log.
pub fn log_trajectories(
    table: Res<AircraftTable>,
    mut q: Query<
        (
            KinematicsQuery,
            &ControlInput,
            &AircraftType,
            &mut TrajectoryLog,
        ),
        With<Active>,
    >,
) {
    for (k, u, ty, mut log) in &mut q {
        let s = k.state();
        let bank = crate::aircraft::lanes::applied_bank(u.bank, &table.0[ty.0 as usize], s.phase);
        log.0.push([s.pos.x, s.pos.y, s.pos.z, s.heading(), bank]);
    }
}
