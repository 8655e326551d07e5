//! Outcomes and termination.
//!
//! [`EpisodePlugin`] puts [`terminate_trials`] in [`SimSystems::Termination`]. It reads the
//! step flags set by the dynamics and damage passes (one byte per aircraft), except at the step
//! limit, when every remaining aircraft ends. An active aircraft ends, in this order of precedence, as crashed (health 0, with the cause of the last
//! damage), out of bounds (left the map horizontally or climbed above f_constr's ceiling),
//! landed (stopped on the ground) or timed out (the step limit). Its [`OutcomeRecord`] holds
//! the stopping point, the distance to the goal, whether it stopped inside the target field
//! and the paper's binary reward (1 for a safe landing, 0 otherwise); the [`Active`] marker is
//! removed so no system touches it again.

use crate::aircraft::lanes::{DEAD, OUT, STOPPED};
use crate::aircraft::{Active, Goal, PosX, PosY, PosZ, StepFlags};
use crate::health::Health;
use crate::sim::{SimClock, SimConfig, SimStatus, SimSystems};
use crate::terrain::{MapGrid, MapId, TerrainKind};
use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// Why an aircraft crashed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
pub enum CrashCause {
    /// Hit a tree.
    Tree,
    /// Touched down or rolled into water.
    Water,
    /// Health exhausted by rocks, stumps or crops.
    Damage,
}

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

/// Aircraft whose trial ended in the last step (for loggers and recorders), in the order the
/// termination pass found them.
#[derive(Resource, Clone, Debug, Default)]
pub struct EndedThisStep(pub Vec<Entity>);

/// Registers [`terminate_trials`].
#[derive(Default)]
pub struct EpisodePlugin;

impl Plugin for EpisodePlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<EndedThisStep>();
        app.add_systems(
            crate::sim::SimSchedule,
            // No sync point between them (the failure pass skips the trials the first one
            // ended). Their commands, the removal of `Active`, apply before the Log set, whose
            // systems find the trials that ended this step in `EndedThisStep`.
            (terminate_trials, end_controller_failures)
                .chain_ignore_deferred()
                .in_set(SimSystems::Termination),
        );
    }
}

/// Decides which aircraft ended this step and records their outcomes.
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
pub fn terminate_trials(
    mut commands: Commands,
    clock: Res<SimClock>,
    cfg: Res<SimConfig>,
    mut status: ResMut<SimStatus>,
    summary: Res<crate::sim::StepSummary>,
    mut ended_now: ResMut<EndedThisStep>,
    maps: Query<(&MapId, &MapGrid)>,
    q: Query<
        (
            Entity,
            &StepFlags,
            &PosX,
            &PosY,
            &PosZ,
            &Health,
            &MapId,
            &Goal,
        ),
        With<Active>,
    >,
) {
    let steps = clock.step + 1;
    let timed_out = steps >= cfg.max_steps;
    if !ended_now.0.is_empty() {
        ended_now.0.clear();
    }
    if !timed_out && summary.get() & (DEAD | OUT | STOPPED) == 0 {
        return;
    }
    let grids = crate::terrain::grids_by_id(&maps);
    let mut ended = 0usize;
    let mut end = |e: Entity, flags: u8, p: Vec3, h: &Health, map: &MapId, goal: &Goal| {
        let grid = grids.get(map.0 as usize).copied().flatten();
        let outcome = if h.hp <= 0 || flags & DEAD != 0 {
            Outcome::Crashed(h.last_cause.unwrap_or(CrashCause::Damage))
        } else if flags & OUT != 0 {
            Outcome::OutOfBounds
        } else if flags & STOPPED != 0 {
            Outcome::Landed
        } else if timed_out {
            Outcome::TimedOut
        } else {
            return;
        };
        let in_field = outcome == Outcome::Landed
            && grid.is_some_and(|g| {
                g.field_at(p.x, p.y) == goal.field && g.kind_at(p.x, p.y) == TerrainKind::Grass
            });
        commands.entity(e).remove::<Active>().insert(OutcomeRecord {
            outcome,
            steps,
            stop: p,
            distance_to_goal: p.truncate().distance(goal.pos),
            in_target_field: in_field,
            reward: if outcome == Outcome::Landed { 1.0 } else { 0.0 },
        });
        ended += 1;
        ended_now.0.push(e);
    };
    let Ok(it) = q.contiguous_iter() else {
        unreachable!("aircraft components are table-stored, so the query is dense")
    };
    for (es, fl, xs, ys, zs, hs, ms, gs) in it {
        if !timed_out
            && !fl
                .iter()
                .fold(false, |a, f| a | (f.0 & (DEAD | OUT | STOPPED) != 0))
        {
            continue;
        }
        for i in 0..es.len() {
            let f = fl[i].0;
            if f & (DEAD | OUT | STOPPED) != 0 || timed_out {
                end(
                    es[i],
                    f,
                    Vec3::new(xs[i].0, ys[i].0, zs[i].0),
                    &hs[i],
                    &ms[i],
                    &gs[i],
                );
            }
        }
    }
    status.active -= ended.min(status.active);
    status.ended += ended;
}

/// Marks an aircraft whose controller failed this step; [`end_controller_failures`] ends its
/// trial as [`Outcome::ControllerFailure`]. The message says why.
#[derive(Component, Clone, Debug, PartialEq)]
pub struct ControllerFault(pub String);

/// Ends the trials of aircraft marked with [`ControllerFault`] (unless the termination pass
/// ended them this step for another reason).
#[allow(clippy::type_complexity)]
pub fn end_controller_failures(
    mut commands: Commands,
    clock: Res<SimClock>,
    mut status: ResMut<SimStatus>,
    mut ended_now: ResMut<EndedThisStep>,
    q: Query<(Entity, &ControllerFault, &PosX, &PosY, &PosZ, &Goal), With<Active>>,
) {
    for (e, fault, x, y, z, goal) in &q {
        if ended_now.0.contains(&e) {
            continue;
        }
        log::warn!("aircraft {e}: controller failure: {}", fault.0);
        let p = Vec3::new(x.0, y.0, z.0);
        commands.entity(e).remove::<Active>().insert(OutcomeRecord {
            outcome: Outcome::ControllerFailure,
            steps: clock.step + 1,
            stop: p,
            distance_to_goal: p.truncate().distance(goal.pos),
            in_target_field: false,
            reward: 0.0,
        });
        ended_now.0.push(e);
        status.active = status.active.saturating_sub(1);
        status.ended += 1;
    }
}
