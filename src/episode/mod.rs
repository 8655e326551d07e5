//! Outcomes, termination and the trial counts.
//!
//! [`EpisodePlugin`] puts [`terminate_trials`] in [`SimSystems::Termination`]. It reads the
//! step flags set by the dynamics and damage passes (one byte per aircraft), except at the step
//! limit, when every remaining aircraft ends. An active aircraft ends, in this order of
//! precedence, as crashed (health 0, with the cause of the last damage), out of bounds (left
//! the map horizontally or climbed above f_constr's ceiling), landed (stopped on the ground)
//! or timed out (the step limit); an aircraft whose controller failed ([`ControllerFault`])
//! ends as a controller failure. Its [`OutcomeRecord`] holds the stopping point, the distance
//! to the goal, whether it stopped inside the target field and the paper's binary reward (1
//! for a safe landing, 0 otherwise).
//!
//! This module is the one owner of a trial's end and of the counts:
//! * [`trial_record`] is the one place an [`OutcomeRecord`] is built and [`end_trial`] the one
//!   way a trial ends (the termination pass and the Python environment's per-episode step
//!   limit both call it);
//! * hooks on the aircraft's [`Active`] marker keep [`SimStatus`] and [`EndedThisStep`]: a
//!   trial is counted in when `Active` is inserted and out when it is removed, whoever spawns
//!   or ends it.

use crate::aircraft::{Active, Goal, PosX, PosY, PosZ, StepFlags, StepSummary};
use crate::health::{CrashCause, Health};
use crate::sim::{SimClock, SimConfig, SimStatus, SimSystems};
use crate::terrain::{MapGrid, MapId, TerrainKind};
use bevy_app::{App, Plugin};
use bevy_ecs::lifecycle::HookContext;
use bevy_ecs::prelude::*;
use bevy_ecs::world::DeferredWorld;
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// How an aircraft's trial ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Outcome {
    /// Stopped on the ground with health left.
    Landed,
    /// Health reached 0.
    Crashed(CrashCause),
    /// Left the map or climbed above the ceiling.
    OutOfBounds,
    /// Still active at the step limit.
    TimedOut,
    /// The controller could not give a command (e.g. a model produced NaN).
    ControllerFailure,
}

impl Outcome {
    /// Short label used in tables.
    pub fn label(&self) -> &'static str {
        match self {
            Outcome::Landed => "landed",
            Outcome::Crashed(CrashCause::Tree) => "crash:tree",
            Outcome::Crashed(CrashCause::Water) => "crash:water",
            Outcome::Crashed(CrashCause::Damage) => "crash:damage",
            Outcome::OutOfBounds => "out_of_bounds",
            Outcome::TimedOut => "timed_out",
            Outcome::ControllerFailure => "controller_failure",
        }
    }
}

/// The end of one aircraft's trial.
#[derive(Component, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OutcomeRecord {
    /// How it ended.
    pub outcome: Outcome,
    /// Steps flown.
    pub steps: u64,
    /// Where it stopped (or ended), m.
    pub stop: Vec3,
    /// Horizontal distance from the stopping point to the goal, m.
    pub distance_to_goal: f32,
    /// Landed and stopped inside the target field.
    pub in_target_field: bool,
    /// The paper's sparse reward: 1 for a safe landing, 0 otherwise.
    pub reward: f32,
}

impl OutcomeRecord {
    /// Task success as evaluated by the paper: a safe landing inside the target field.
    pub fn success(&self) -> bool {
        self.outcome == Outcome::Landed && self.in_target_field
    }
}

/// Aircraft whose trial ended in the last step (for loggers and recorders), in the order they
/// ended. Kept by the hook on [`Active`]'s removal; cleared by the termination pass.
#[derive(Resource, Clone, Debug, Default)]
pub struct EndedThisStep(pub Vec<Entity>);

/// Registers [`terminate_trials`] and the hooks that count trials.
#[derive(Default)]
pub struct EpisodePlugin;

impl Plugin for EpisodePlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<EndedThisStep>();
        app.init_resource::<SimStatus>();
        app.world_mut()
            .register_component_hooks::<Active>()
            .on_add(count_started)
            .on_remove(count_ended);
        // Its commands, the removal of `Active`, apply before the Log set, whose systems find
        // the trials that ended this step in `EndedThisStep`.
        app.add_systems(
            crate::sim::SimSchedule,
            terminate_trials.in_set(SimSystems::Termination),
        );
    }
}

fn count_started(mut world: DeferredWorld, _: HookContext) {
    if let Some(mut status) = world.get_resource_mut::<SimStatus>() {
        status.active += 1;
    }
}

fn count_ended(mut world: DeferredWorld, ctx: HookContext) {
    if let Some(mut status) = world.get_resource_mut::<SimStatus>() {
        status.active = status.active.saturating_sub(1);
        status.ended += 1;
    }
    if let Some(mut ended) = world.get_resource_mut::<EndedThisStep>() {
        ended.0.push(ctx.entity);
    }
}

/// The record of a trial that ends with `outcome` after `steps` steps at `stop`: the one place
/// the distance to the goal, the target-field test and the reward are worked out.
pub fn trial_record(
    outcome: Outcome,
    steps: u64,
    stop: Vec3,
    goal: &Goal,
    grid: Option<&MapGrid>,
) -> OutcomeRecord {
    let in_field = outcome == Outcome::Landed
        && grid.is_some_and(|g| {
            g.field_at(stop.x, stop.y) == goal.field
                && g.kind_at(stop.x, stop.y) == TerrainKind::Grass
        });
    OutcomeRecord {
        outcome,
        steps,
        stop,
        distance_to_goal: stop.truncate().distance(goal.pos),
        in_target_field: in_field,
        reward: if outcome == Outcome::Landed { 1.0 } else { 0.0 },
    }
}

/// Ends aircraft `e`'s trial with `record`: no system touches it again (the hooks count it
/// out and list it in [`EndedThisStep`] when the command applies).
pub fn end_trial(commands: &mut Commands, e: Entity, record: OutcomeRecord) {
    commands.entity(e).remove::<Active>().insert(record);
}

/// The columns the termination pass reads.
#[derive(bevy_ecs::query::QueryData)]
#[query_data(contiguous(all))]
pub struct TerminationQuery {
    /// The aircraft.
    pub entity: Entity,
    /// Its step flags.
    pub flags: &'static StepFlags,
    /// East, m.
    pub x: &'static PosX,
    /// North, m.
    pub y: &'static PosY,
    /// Up, m.
    pub z: &'static PosZ,
    /// Its health.
    pub health: &'static Health,
    /// Its map.
    pub map: &'static MapId,
    /// Its goal.
    pub goal: &'static Goal,
}

/// The aircraft whose controller failed.
#[derive(bevy_ecs::query::QueryData)]
pub struct FaultQuery {
    /// The aircraft.
    pub entity: Entity,
    /// Why its controller failed.
    pub fault: &'static ControllerFault,
    /// East, m.
    pub x: &'static PosX,
    /// North, m.
    pub y: &'static PosY,
    /// Up, m.
    pub z: &'static PosZ,
    /// Its goal.
    pub goal: &'static Goal,
}

/// The outcome the step flags and health give, if the trial ends now.
fn outcome_of(flags: StepFlags, h: &Health, timed_out: bool) -> Option<Outcome> {
    Some(if h.hp <= 0 || flags.contains(StepFlags::DEAD) {
        Outcome::Crashed(h.last_cause.unwrap_or(CrashCause::Damage))
    } else if flags.contains(StepFlags::OUT) {
        Outcome::OutOfBounds
    } else if flags.contains(StepFlags::STOPPED) {
        Outcome::Landed
    } else if timed_out {
        Outcome::TimedOut
    } else {
        return None;
    })
}

/// Decides which aircraft ended this step and records their outcomes; then ends the trials
/// of aircraft marked with [`ControllerFault`] that did not end for another reason.
#[allow(clippy::too_many_arguments)]
pub fn terminate_trials(
    mut commands: Commands,
    clock: Res<SimClock>,
    cfg: Res<SimConfig>,
    summary: Res<StepSummary>,
    mut ended_now: ResMut<EndedThisStep>,
    maps: Query<(&MapId, &MapGrid)>,
    q: Query<TerminationQuery, With<Active>>,
    faults: Query<FaultQuery, With<Active>>,
) {
    let steps = clock.step + 1;
    let timed_out = steps >= cfg.max_steps;
    if !ended_now.0.is_empty() {
        ended_now.0.clear();
    }
    let mut ended: Vec<Entity> = Vec::new();
    if timed_out || summary.get().intersects(StepFlags::ENDS) {
        let grids = crate::terrain::grids_by_id(&maps);
        let Ok(it) = q.contiguous_iter() else {
            unreachable!("aircraft components are table-stored, so the query is dense")
        };
        for c in it {
            if !timed_out
                && !c
                    .flags
                    .iter()
                    .fold(false, |a, f| a | f.intersects(StepFlags::ENDS))
            {
                continue;
            }
            for i in 0..c.entity.len() {
                let Some(outcome) = outcome_of(c.flags[i], &c.health[i], timed_out) else {
                    continue;
                };
                let p = Vec3::new(c.x[i].0, c.y[i].0, c.z[i].0);
                let grid = grids.get(c.map[i].0 as usize).copied().flatten();
                let rec = trial_record(outcome, steps, p, &c.goal[i], grid);
                end_trial(&mut commands, c.entity[i], rec);
                ended.push(c.entity[i]);
            }
        }
    }
    for f in &faults {
        if ended.contains(&f.entity) {
            continue;
        }
        log::warn!("aircraft {}: controller failure: {}", f.entity, f.fault.0);
        let p = Vec3::new(f.x.0, f.y.0, f.z.0);
        let rec = trial_record(Outcome::ControllerFailure, steps, p, f.goal, None);
        end_trial(&mut commands, f.entity, rec);
    }
}

/// Marks an aircraft whose controller failed this step; the termination pass ends its trial as
/// [`Outcome::ControllerFailure`]. The message says why.
#[derive(Component, Clone, Debug, PartialEq)]
pub struct ControllerFault(pub String);
