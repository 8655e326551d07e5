//! The simulation clock, the step schedule and its driver.
//!
//! [`SimPlugin`] creates the [`SimSchedule`] with the chained [`SimSystems`] sets (Spawn,
//! Observe, Control, Dynamics, Collision, Damage, Termination, Log) and a driver in bevy's
//! `Update` that runs it [`SimConfig::steps_per_update`] times per `App::update` while any
//! aircraft is still active. Feature plugins only put their systems `.in_set(..)`. The
//! simulation never reads wall time: every system reads the one [`SimClock`].
//!
//! The step's sets are a strict chain, so a multi-threaded executor has nothing to overlap and
//! only adds fixed cost (measured: ~50× slower per step at 100 aircraft on 2 cores). The
//! schedule therefore always uses the single-threaded executor, and the parallelism lives
//! inside the per-aircraft systems: they split their work over the compute task pool
//! ([`SimConfig::threads`]) once the world holds at least [`PAR_THRESHOLD`] active aircraft.

use bevy_app::{App, AppExit, Plugin, Update};
use bevy_ecs::prelude::*;
use bevy_ecs::schedule::ScheduleLabel;
use bevy_ecs::schedule::{IntoScheduleConfigs, ScheduleConfigs, SingleThreadedExecutor};
use bevy_ecs::system::ScheduleSystem;

/// The schedule that advances the simulation by one step.
#[derive(ScheduleLabel, Clone, Debug, PartialEq, Eq, Hash)]
pub struct SimSchedule;

/// The ordered phases of one simulation step.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SimSystems {
    /// Late spawning and controller set-up.
    Spawn,
    /// Observation building (cameras, features).
    Observe,
    /// Controllers write `ControlInput`; each controller adds its systems with [`in_control`]
    /// (they write the commands of disjoint aircraft and need no order among themselves).
    Control,
    /// The glide kernel moves aircraft.
    Dynamics,
    /// Obstacle and water contacts are detected.
    Collision,
    /// Contacts become damage.
    Damage,
    /// Outcomes are decided.
    Termination,
    /// Recording and logging.
    Log,
}

/// The one simulation clock.
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct SimClock {
    /// Step length, s.
    pub dt: f32,
    /// Steps completed.
    pub step: u64,
    /// Simulated time, s.
    pub t: f64,
}

/// Simulation settings.
#[derive(Resource, Clone, Debug, PartialEq)]
pub struct SimConfig {
    /// Step length, s.
    pub dt: f32,
    /// Step limit: an aircraft still active after this many steps has timed out.
    pub max_steps: u64,
    /// Upper bound of f_constr, m: climbing above it is out of bounds.
    pub z_max: f32,
    /// Sim steps per `App::update`.
    pub steps_per_update: u32,
    /// Threads (1 selects the single-threaded executor).
    pub threads: usize,
    /// Write `AppExit` when no aircraft is active.
    pub exit_when_done: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            dt: 1.0,
            max_steps: 1000,
            z_max: 1024.0,
            steps_per_update: 16,
            threads: 1,
            exit_when_done: true,
        }
    }
}

/// Below this many active aircraft, per-aircraft systems run serially (task dispatch costs
/// more than it saves).
pub const PAR_THRESHOLD: usize = 32768;

/// Names of the aircraft groups, in group order (set when a scenario is spawned).
#[derive(Resource, Clone, Debug, Default)]
pub struct GroupNames(pub Vec<String>);

/// Live counts of trials, the driver's stop condition. Its one writer is the episode plugin
/// ([`crate::episode`]): hooks on the aircraft's `Active` marker count a trial in when it is
/// inserted and out when it is removed, so no spawner or terminator updates it by hand.
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimStatus {
    /// Whether per-aircraft systems should split their work over threads this step.
    pub parallel: bool,
    /// Aircraft still flying or rolling.
    pub active: usize,
    /// Aircraft whose trial has ended.
    pub ended: usize,
}

/// Creates the step schedule, the clock and the driver.
#[derive(Default)]
pub struct SimPlugin {
    /// Settings inserted as a resource.
    pub config: SimConfig,
}

impl SimPlugin {
    /// With these settings.
    pub fn with_config(config: SimConfig) -> Self {
        SimPlugin { config }
    }
}

impl Plugin for SimPlugin {
    fn build(&self, app: &mut App) {
        let cfg = self.config.clone();
        let mut schedule = Schedule::new(SimSchedule);
        schedule.set_executor(SingleThreadedExecutor::new());
        schedule.configure_sets(
            (
                SimSystems::Spawn,
                SimSystems::Observe,
                SimSystems::Control,
                SimSystems::Dynamics,
                SimSystems::Collision,
                SimSystems::Damage,
                SimSystems::Termination,
                SimSystems::Log,
            )
                .chain(),
        );
        schedule.add_systems(advance_clock.after(SimSystems::Log));
        app.add_schedule(schedule);
        app.insert_resource(SimClock {
            dt: cfg.dt,
            step: 0,
            t: 0.0,
        });
        app.init_resource::<SimStatus>();
        app.insert_resource(cfg);
        app.add_systems(Update, drive_sim);
    }
}

/// Advances the clock at the end of every step.
pub fn advance_clock(
    mut clock: ResMut<SimClock>,
    cfg: Res<SimConfig>,
    mut status: ResMut<SimStatus>,
) {
    clock.step += 1;
    clock.t += clock.dt as f64;
    let par = cfg.threads > 1 && status.active >= PAR_THRESHOLD;
    if status.parallel != par {
        status.parallel = par;
    }
}

/// Runs the step schedule `steps_per_update` times while aircraft are active.
pub fn drive_sim(world: &mut World) {
    let n = world.resource::<SimConfig>().steps_per_update.max(1);
    for _ in 0..n {
        if world.resource::<SimStatus>().active == 0 {
            break;
        }
        world.run_schedule(SimSchedule);
    }
    let done = world.resource::<SimStatus>().active == 0;
    if done && world.resource::<SimConfig>().exit_when_done {
        world.write_message(AppExit::Success);
    }
}

/// Puts a controller's systems in [`SimSystems::Control`], free of order against the other
/// controllers' systems: each aircraft carries exactly one controller config, so controllers
/// write the commands of disjoint aircraft (bevy's ambiguity check cannot see that from the
/// queries, so this declares it).
pub fn in_control<M>(
    systems: impl IntoScheduleConfigs<ScheduleSystem, M>,
) -> ScheduleConfigs<ScheduleSystem> {
    systems
        .in_set(SimSystems::Control)
        .ambiguous_with(SimSystems::Control)
}

/// Runs the step schedule once on a world (benches and tests).
pub fn step_world(world: &mut World) {
    world.run_schedule(SimSchedule);
}
