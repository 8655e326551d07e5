//! Results of a run: one record per aircraft, a summary per group, `results.json`, and the
//! printed table.
//!
//! The evaluation report over those results (Wilson intervals, seed statistics, crash causes)
//! is [`evaluation`]; writing a run folder and merging the folders of `--shard` runs is
//! `merge.rs`.
//!
//! `results.json` holds only simulation results and the resolved scenario (no wall times, no
//! thread counts), so the same scenario and seed give byte-identical files whatever the
//! thread count.

pub mod evaluation;
mod merge;

pub use merge::{OutputError, merge_shards, write_report};

use crate::aircraft::{AircraftId, Goal, KinematicsQuery, glider_state};
use crate::episode::{Outcome, OutcomeRecord, trial_record};
use crate::health::CrashCause;
use crate::scenario::Scenario;
use crate::sites::{Feasibility, LandingSite, Rechoose, Site};
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

/// One aircraft's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AircraftResult {
    /// Group name.
    pub group: String,
    /// Index within the group.
    pub index: u32,
    /// Controller label.
    pub controller: String,
    /// Start position, m.
    pub start: [f32; 3],
    /// Start heading, degrees.
    pub start_heading_deg: f32,
    /// Goal, m.
    pub goal: [f32; 2],
    /// Outcome label (`landed`, `crash:tree`, …).
    pub outcome: String,
    /// The outcome as data.
    pub outcome_kind: Outcome,
    /// Steps flown.
    pub steps: u64,
    /// Stopping point, m.
    pub stop: [f32; 3],
    /// Distance from the stopping point to the goal, m.
    pub distance_to_goal: f32,
    /// Stopped inside the target field.
    pub in_target_field: bool,
    /// Safe landing inside the target field (task success).
    pub success: bool,
    /// The paper's binary reward.
    pub reward: f32,
    /// Whether the task could be done at all from the start: the goal's and any site's
    /// reachability, the margin, the regret ([`crate::sites`]; none in files written before
    /// it existed).
    #[serde(default)]
    pub feasibility: Option<Feasibility>,
    /// The strip chosen for a `BestReachable` goal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub site: Option<Site>,
    /// How many times the site was chosen again in flight (`BestReachable(recheck_s: …)`;
    /// absent when it never changed). `site` and `goal` are the last choice.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub site_changes: u32,
}

impl AircraftResult {
    /// The goal could be reached from the start (trials without a record count as feasible,
    /// as they always did).
    pub fn feasible(&self) -> bool {
        self.feasibility.is_none_or(|f| f.goal_reachable)
    }
}

/// Counts for one group.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct GroupSummary {
    /// Group name.
    pub group: String,
    /// Controller label.
    pub controller: String,
    /// Aircraft.
    pub n: usize,
    /// Safe landings anywhere.
    pub landed: usize,
    /// Safe landings inside the target field.
    pub success: usize,
    /// Success rate.
    pub success_rate: f64,
    /// Crashes into trees.
    pub crash_tree: usize,
    /// Crashes into water.
    pub crash_water: usize,
    /// Crashes from accumulated damage.
    pub crash_damage: usize,
    /// Left the bounds.
    pub out_of_bounds: usize,
    /// Hit the step limit.
    pub timed_out: usize,
    /// The controller failed (e.g. a model produced NaN).
    #[serde(default)]
    pub controller_failure: usize,
    /// Mean distance from the stopping point to the goal over all aircraft, m.
    pub mean_distance_m: f64,
    /// Aircraft whose goal was reachable from the start.
    #[serde(default)]
    pub feasible: usize,
    /// Successes among those.
    #[serde(default)]
    pub success_feasible: usize,
}

/// Everything a run produced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// The resolved scenario.
    pub scenario: Scenario,
    /// Per group.
    pub summary: Vec<GroupSummary>,
    /// Per aircraft, by group then index.
    pub aircraft: Vec<AircraftResult>,
    /// The evaluation report (per condition × controller; see [`evaluation`]).
    #[serde(default)]
    pub evaluation: Vec<evaluation::EvalRow>,
    /// The slice of the groups this run flew (`--shard I/N`), if any.
    #[serde(default)]
    pub shard: Option<(u32, u32)>,
    /// Success against severity of every sweep of the evaluation (see
    /// [`evaluation::curves`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub curves: Vec<evaluation::SweepCurve>,
}

fn is_zero(n: &u32) -> bool {
    *n == 0
}

/// Gathers the outcome of every aircraft in the world.
pub fn collect_report(world: &mut World, s: &Scenario) -> RunReport {
    let mut q = world.query::<(
        &AircraftId,
        &Goal,
        Option<&OutcomeRecord>,
        Option<&Feasibility>,
        Option<&LandingSite>,
        Option<&Rechoose>,
        KinematicsQuery,
    )>();
    let mut rows: Vec<(AircraftId, AircraftResult)> = q
        .iter(world)
        .map(|(id, goal, rec, feas, site, rechoose, k)| {
            let st = glider_state(k);
            let g = &s.groups[id.group as usize];
            let mi = s.map_index(g).unwrap_or(0);
            let start = crate::scenario::spawn_start(
                s,
                id.group as usize,
                id.index,
                s.maps[mi].terrain.tile_m,
            );
            let rec = rec
                .copied()
                .unwrap_or_else(|| trial_record(Outcome::TimedOut, 0, st.pos, goal, None));
            (
                *id,
                AircraftResult {
                    group: g.name.clone(),
                    index: id.index,
                    controller: g.controller.label(),
                    start: start.pos.to_array(),
                    start_heading_deg: start.heading().to_degrees(),
                    goal: goal.pos.to_array(),
                    outcome: rec.outcome.label().into(),
                    outcome_kind: rec.outcome,
                    steps: rec.steps,
                    stop: rec.stop.to_array(),
                    distance_to_goal: rec.distance_to_goal,
                    in_target_field: rec.in_target_field,
                    success: rec.success(),
                    reward: rec.reward,
                    feasibility: feas.copied(),
                    site: site.map(|s| s.0),
                    site_changes: rechoose.map_or(0, |r| r.changes),
                },
            )
        })
        .collect();
    rows.sort_by_key(|(id, _)| *id);
    let aircraft: Vec<AircraftResult> = rows.into_iter().map(|(_, r)| r).collect();
    RunReport::new(s.clone(), aircraft, None)
}

impl RunReport {
    /// A report of `aircraft` (sorted by group, then index) flown under `scenario`: the
    /// group summaries (groups that flew) and the evaluation rows.
    pub fn new(
        scenario: Scenario,
        aircraft: Vec<AircraftResult>,
        shard: Option<(u32, u32)>,
    ) -> Self {
        let summary = scenario
            .groups
            .iter()
            .map(|g| {
                summarise(
                    &g.name,
                    &g.controller.label(),
                    aircraft.iter().filter(|a| a.group == g.name),
                )
            })
            .filter(|g| g.n > 0)
            .collect();
        let mut r = RunReport {
            scenario,
            summary,
            aircraft,
            evaluation: Vec::new(),
            shard,
            curves: Vec::new(),
        };
        r.evaluation = evaluation::evaluate(&r);
        r.curves = evaluation::curves(&r);
        r
    }
}

/// Summarises a set of aircraft results.
pub fn summarise<'a>(
    group: &str,
    controller: &str,
    rows: impl Iterator<Item = &'a AircraftResult>,
) -> GroupSummary {
    let mut s = GroupSummary {
        group: group.into(),
        controller: controller.into(),
        ..Default::default()
    };
    let mut dist = 0.0f64;
    for a in rows {
        s.n += 1;
        dist += a.distance_to_goal as f64;
        match a.outcome_kind {
            Outcome::Landed => s.landed += 1,
            Outcome::Crashed(CrashCause::Tree) => s.crash_tree += 1,
            Outcome::Crashed(CrashCause::Water) => s.crash_water += 1,
            Outcome::Crashed(CrashCause::Damage) => s.crash_damage += 1,
            Outcome::OutOfBounds => s.out_of_bounds += 1,
            Outcome::TimedOut => s.timed_out += 1,
            Outcome::ControllerFailure => s.controller_failure += 1,
        }
        if a.success {
            s.success += 1;
        }
        if a.feasible() {
            s.feasible += 1;
            s.success_feasible += a.success as usize;
        }
    }
    if s.n > 0 {
        s.success_rate = s.success as f64 / s.n as f64;
        s.mean_distance_m = dist / s.n as f64;
    }
    s
}

impl RunReport {
    /// The summary as a fixed-width table.
    pub fn table(&self) -> String {
        let mut out = format!(
            "{:<16} {:<16} {:>6} {:>7} {:>8} {:>8} {:>6} {:>6} {:>7} {:>5} {:>8} {:>5} {:>10} {:>8} {:>7}\n",
            "group",
            "controller",
            "n",
            "landed",
            "success",
            "rate",
            "tree",
            "water",
            "damage",
            "oob",
            "timeout",
            "fail",
            "mean_d_m",
            "feasible",
            "rate_f"
        );
        for s in &self.summary {
            out += &format!(
                "{:<16} {:<16} {:>6} {:>7} {:>8} {:>7.1}% {:>6} {:>6} {:>7} {:>5} {:>8} {:>5} {:>10.1} {:>8} {:>6.1}%\n",
                s.group,
                s.controller,
                s.n,
                s.landed,
                s.success,
                100.0 * s.success_rate,
                s.crash_tree,
                s.crash_water,
                s.crash_damage,
                s.out_of_bounds,
                s.timed_out,
                s.controller_failure,
                s.mean_distance_m,
                s.feasible,
                100.0 * s.success_feasible as f64 / s.feasible.max(1) as f64
            );
        }
        out
    }

    /// `results.json` text.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    }
}
