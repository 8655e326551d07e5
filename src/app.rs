//! Assembling and running a headless engine [`App`].
//!
//! [`DeadstickPlugins`] is the whole engine as a plugin group (so a test can disable one
//! part); [`build_app`] adds it with the scenario's settings (and the Rerun plugin when the run
//! records) and spawns the scenario; [`run_scenario`] steps the app until every aircraft has
//! ended and gathers the [`RunReport`].

use crate::aircraft::AircraftPlugin;
use crate::collision::CollisionPlugin;
use crate::episode::EpisodePlugin;
use crate::health::HealthPlugin;
use crate::plugins::ControllerPlugins;
use crate::results::{RunReport, collect_report};
use crate::scenario::{Scenario, ScenarioError, spawn_scenario};
use crate::sim::{SimConfig, SimPlugin, SimStatus};
use bevy_app::{
    App, AppExit, PluginGroup, PluginGroupBuilder, TaskPoolOptions, TaskPoolPlugin,
    TaskPoolThreadAssignmentPolicy,
};

/// Why a run could not start.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scenario cannot be spawned (a goal that does not resolve, a missing map …).
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The recording cannot be made.
    #[cfg(feature = "rerun")]
    #[error(transparent)]
    Recording(#[from] crate::plugins::rerun::RecordingError),
}

/// The whole engine as a plugin group.
pub struct DeadstickPlugins {
    /// Simulation settings.
    pub sim: SimConfig,
}

impl PluginGroup for DeadstickPlugins {
    fn build(self) -> PluginGroupBuilder {
        PluginGroupBuilder::start::<Self>()
            .add(TaskPoolPlugin {
                task_pool_options: pool_options(self.sim.threads.max(1)),
            })
            .add(SimPlugin::with_config(self.sim))
            .add(AircraftPlugin)
            .add(CollisionPlugin)
            .add(HealthPlugin)
            .add(EpisodePlugin)
            .add(crate::sites::SitesPlugin)
            .add(crate::vision::VisionPlugin)
            .add_group(ControllerPlugins)
    }
}

/// Task pools with exactly `threads` compute threads (the simulation does no I/O or async work
/// on the pools, so those get one thread each beside them).
pub fn pool_options(threads: usize) -> TaskPoolOptions {
    let one = |min: usize| TaskPoolThreadAssignmentPolicy {
        min_threads: min,
        max_threads: min,
        percent: 1.0,
        on_thread_spawn: None,
        on_thread_destroy: None,
    };
    TaskPoolOptions {
        min_total_threads: threads + 2,
        max_total_threads: threads + 2,
        io: one(1),
        async_compute: one(1),
        compute: one(threads),
    }
}

/// How to run a scenario.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Worker threads (default: all cores).
    pub threads: usize,
    /// Sim steps per `App::update`.
    pub steps_per_update: u32,
    /// Record to Rerun.
    #[cfg(feature = "rerun")]
    pub recording: Option<crate::plugins::rerun::RerunConfig>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            steps_per_update: 16,
            #[cfg(feature = "rerun")]
            recording: None,
        }
    }
}

impl RunOptions {
    /// Single-threaded options with `steps_per_update` (tests and tools).
    pub fn single(steps_per_update: u32) -> Self {
        RunOptions {
            threads: 1,
            steps_per_update,
            #[cfg(feature = "rerun")]
            recording: None,
        }
    }
}

/// The simulation settings a scenario asks for.
pub fn sim_config(s: &Scenario, opts: &RunOptions) -> SimConfig {
    SimConfig {
        dt: s.limits.dt_s,
        max_steps: s.limits.max_steps,
        z_max: s.limits.z_max_m,
        steps_per_update: opts.steps_per_update,
        threads: opts.threads.max(1),
        exit_when_done: true,
    }
}

/// Builds a ready-to-run app with the scenario spawned.
pub fn build_app(s: &Scenario, opts: &RunOptions) -> Result<App, RunError> {
    let mut app = App::new();
    app.add_plugins(DeadstickPlugins {
        sim: sim_config(s, opts),
    });
    #[cfg(feature = "rerun")]
    if let Some(cfg) = &opts.recording {
        app.add_plugins(crate::plugins::rerun::RerunPlugin::start(cfg.clone())?);
    }
    app.finish();
    app.cleanup();
    spawn_scenario(app.world_mut(), s)?;
    Ok(app)
}

/// Runs a scenario to completion; `progress(ended, total)` is called after each update.
pub fn run_scenario_with(
    s: &Scenario,
    opts: &RunOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<RunReport, RunError> {
    let mut app = build_app(s, opts)?;
    loop {
        app.update();
        let st = *app.world().resource::<SimStatus>();
        progress(st.ended, st.ended + st.active);
        if st.active == 0 || app.should_exit().is_some_and(|e| e != AppExit::Success) {
            break;
        }
    }
    Ok(collect_report(app.world_mut(), s))
}

/// Runs a scenario to completion.
pub fn run_scenario(s: &Scenario, opts: &RunOptions) -> Result<RunReport, RunError> {
    run_scenario_with(s, opts, |_, _| {})
}
