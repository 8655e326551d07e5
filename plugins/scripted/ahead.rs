//! Landing ahead: what path guidance does when its strip is lost.
//!
//! A pilot who can no longer make the runway lands on what lies ahead. Path guidance flies a
//! Dubins path to a final on its strip's course. Two things start landing ahead:
//! * the path is lost (its spare height short of the margin by more than
//!   [`super::path::LOST_M`]: an aircraft beside or past the strip, too low for the loop
//!   round) and no other strip of the field can be reached ([`super::path::other_strip`]);
//! * on the final, the straight glide from the aircraft would not stop clear in the field
//!   ([`straight_ends_clear`]): a long landing that would roll off a short strip's end, or a
//!   glide into an obstacle.
//!
//! Then [`land_ahead`] searches the constant-bank holds (level,
//! a quarter, half or full bank either way, for 0 to [`HOLD_STEPS`] steps, flown with the
//! kernel), each followed by a straight glide to the ground and the roll. A hold counts when
//! every step of it passes above the obstacles and the glide that follows touches down and
//! stops in the target field, clear: the end check the IS-MCTS planner's cost uses
//! ([`crate::collision::glide::clear_stop`]: the roll on obstacle-free grass of the field,
//! the final glide above every obstacle it crosses). Of those, the one whose stop lies nearest the
//! goal is flown, and the search runs again at every step. The field, not the strip, is what a
//! trial is judged by, so a landing across the field is a landing.
//!
//! Once started it stays on; at a step where no hold ends clear, path guidance's own bank is
//! flown. A hold never leaves the map (the trial would end out of bounds). What it leaves
//! out: holds longer than [`HOLD_STEPS`] (at full bank and 1 s steps, two thirds of an
//! orbit); and paths short of the margin by less than [`super::path::LOST_M`], which path
//! guidance still flies. Its cost, at most 240 kernel steps and as many end checks a
//! decision, is below one decision of path guidance (about 50 path plans).

use crate::aircraft::dynamics::{GlideParams, GliderState, Phase, step};
use crate::collision::glide::{clear_stop, step_clear};
use crate::terrain::MapGrid;
use glam::Vec2;

/// The banks of the holds searched, as fractions of the bank limit (a level hold ends where
/// the straight glide from its start does, which is searched first; the first of equal stops
/// wins).
const BANKS: [f32; 6] = [0.25, -0.25, 0.5, -0.5, 1.0, -1.0];

/// The longest hold searched, steps.
pub const HOLD_STEPS: u32 = 40;

/// The bank that lands the aircraft in state `s` in the target field `field` (its goal at
/// `goal`) on map `grid`, with steps of `dt` s: the first of the best hold's steps (see the
/// module docs); `None` when no hold ends in a clear stop in the field.
pub fn land_ahead(
    s: &GliderState,
    p: &GlideParams,
    grid: &MapGrid,
    goal: Vec2,
    field: u32,
    dt: f32,
) -> Option<f32> {
    if s.phase != Phase::Flying {
        return None;
    }
    let ends = |st: &GliderState| stop_from(st, p, grid, goal, field);
    // Straight on from here: the level hold of no steps.
    let mut best: Option<(f32, f32)> = ends(s).map(|c| (c, 0.0));
    for frac in BANKS {
        let bank = frac * p.bank_limit;
        let mut st = *s;
        for _ in 0..HOLD_STEPS {
            let next = step(&st, bank, p, 1.0, dt);
            if next.phase != Phase::Flying
                || !grid.contains(next.pos.x, next.pos.y)
                || !step_clear(
                    grid, st.pos.x, st.pos.y, st.pos.z, next.pos.x, next.pos.y, next.pos.z,
                )
            {
                break;
            }
            st = next;
            if let Some(c) = ends(&st)
                && best.is_none_or(|(b, _)| c < b)
            {
                best = Some((c, bank));
            }
        }
    }
    best.map(|(_, bank)| bank)
}

/// Whether the straight glide from `s` ends clear in the target field (see [`land_ahead`]).
pub fn straight_ends_clear(
    s: &GliderState,
    p: &GlideParams,
    grid: &MapGrid,
    goal: Vec2,
    field: u32,
) -> bool {
    stop_from(s, p, grid, goal, field).is_some()
}

/// The distance from `goal` of the stop of the straight glide from `s` when it ends clear in
/// the field ([`clear_stop`]).
fn stop_from(
    s: &GliderState,
    p: &GlideParams,
    grid: &MapGrid,
    goal: Vec2,
    field: u32,
) -> Option<f32> {
    clear_stop(
        p, grid, goal, field, s.pos.x, s.pos.y, s.pos.z, s.dir.x, s.dir.y,
    )
}
