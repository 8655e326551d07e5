//! IS-MCTS (PAPER §5, Algorithm 3): the demonstration planner and the `Mcts` controller.
//!
//! * [`planner`]: [`plan`], a library function over the pure glide kernel that never steps the
//!   World, with its tree (`tree.rs`) and lockstep roll-outs (`rollout.rs`).
//! * [`config`]: [`MctsConfig`], the controller's settings in a scenario, and their checks.
//! * this file: [`MctsPlugin`], whose controller plans each `Mcts` aircraft at its first step
//!   (all aircraft in parallel, each with its own random stream) and flies the plan; with
//!   `replan_every` it plans again from its current state every that many steps.
//! * [`replay`]: [`ReplayPlugin`], the systems with which the dataset job
//!   ([`crate::jobs::dataset`]) flies recorded plans in the full simulation and logs their
//!   trajectories; only that job's worlds add it.

pub mod config;
pub mod planner;
pub mod replay;
mod rollout;
mod tree;

pub use config::MctsConfig;
pub use planner::{Plan, PlanProblem, ScenarioProblem, fast_exp, field_radius, plan, state_cost};
pub use replay::{ReplayBanks, ReplayPlugin, ReplaySystems, TeacherNoise, TrajectoryLog};

use crate::aircraft::{Active, AircraftRng, KinematicsQuery};
use crate::prelude::*;

/// Per-aircraft state of the MCTS controller.
#[derive(Component, Clone, Debug, Default)]
pub struct MctsPilot {
    /// The plan being flown (empty until the first plan).
    pub banks: Vec<f32>,
    /// Step at which the plan started.
    pub plan_step: u64,
    /// Whether a plan exists.
    pub planned: bool,
}

/// Registers the set-up observer and [`fly_mcts`] in `SimSystems::Control`.
pub struct MctsPlugin;

impl Plugin for MctsPlugin {
    fn build(&self, app: &mut App) {
        app.add_observer(setup_mcts);
        app.add_observer(replan_mcts);
        app.add_systems(SimSchedule, crate::sim::in_control(fly_mcts));
    }
}

fn setup_mcts(add: On<Add<MctsConfig>>, mut commands: Commands) {
    commands.entity(add.entity).insert(MctsPilot::default());
}

/// Observer: a landing site (and goal) replaced in flight (`BestReachable(recheck_s: …)`)
/// makes the planner plan again at once, to the new goal.
fn replan_mcts(ins: On<Insert<crate::sites::LandingSite>>, mut q: Query<&mut MctsPilot>) {
    if let Ok(mut pilot) = q.get_mut(ins.entity) {
        pilot.planned = false;
    }
}

/// The columns the MCTS controller reads and writes.
#[derive(bevy_ecs::query::QueryData)]
#[query_data(mutable)]
pub struct MctsQuery {
    /// The kinematic state.
    pub kinematics: KinematicsQuery,
    /// The planner's settings.
    pub config: &'static MctsConfig,
    /// Aircraft type.
    pub ty: &'static AircraftType,
    /// Its map.
    pub map: &'static MapId,
    /// Its goal.
    pub goal: &'static Goal,
    /// The plan being flown.
    pub pilot: &'static mut MctsPilot,
    /// The bank command.
    pub input: &'static mut ControlInput,
    /// Its random stream.
    pub rng: &'static mut AircraftRng,
}

/// Plans where due (in parallel) and writes each MCTS aircraft's bank for this step.
pub fn fly_mcts(
    clock: Res<SimClock>,
    cfg: Res<SimConfig>,
    table: Res<AircraftTable>,
    maps: Query<(&MapId, &MapGrid)>,
    mut q: Query<MctsQuery, With<Active>>,
) {
    let grids: Vec<(MapId, &MapGrid)> = maps.iter().map(|(i, g)| (*i, g)).collect();
    let (step, dt, z_max) = (clock.step, clock.dt, cfg.z_max);
    let table = &table.0;
    q.par_iter_mut().for_each(|mut a| {
        let mc = a.config;
        let s = a.kinematics.state();
        if s.phase != Phase::Flying {
            return;
        }
        let due = !a.pilot.planned
            || (mc.replan_every > 0 && step >= a.pilot.plan_step + mc.replan_every as u64);
        if due {
            let Some((_, grid)) = grids.iter().find(|(i, _)| i == a.map) else {
                return;
            };
            let problem = PlanProblem {
                start: s,
                params: &table[a.ty.0 as usize],
                grid,
                goal: a.goal.pos,
                field: a.goal.field,
                z_max,
                dt,
            };
            let p = plan(&problem, mc, &mut a.rng.0);
            a.pilot.banks = p.banks;
            a.pilot.plan_step = step;
            a.pilot.planned = true;
        }
        let i = (step - a.pilot.plan_step) as usize;
        a.input.bank = a.pilot.banks.get(i).copied().unwrap_or(0.0);
    });
}
