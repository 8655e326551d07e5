//! The end of a straight glide, judged by the collision pass's rule: where a wings-level
//! glide from a state touches down and stops ([`glide_stop`], with the wind's drift), whether
//! its roll and its final glide are clear ([`end_clear`]), whether one glide step passes above
//! the obstacles ([`step_clear`]), and whether it ends clear in a target field
//! ([`clear_stop`]). The IS-MCTS planner's cost and landing ahead (the scripted controller's
//! last resort) both judge a glide by these, so they agree with each other and with
//! [`super::detect_collisions`].

use crate::aircraft::dynamics::GlideParams;
use crate::terrain::{MapGrid, TerrainKind};
use glam::Vec2;

/// Whether tile `cell` of `grid` is grass of field `field`.
#[inline(always)]
pub fn field_grass(grid: &MapGrid, field: u32, cell: usize) -> bool {
    grid.data.fields[cell] == field && grid.data.kinds[cell] == TerrainKind::Grass as u8
}

/// Whether point `q` is on the map, on grass of field `field`.
#[inline(always)]
pub fn in_field(grid: &MapGrid, field: u32, q: Vec2) -> bool {
    grid.contains(q.x, q.y) && field_grass(grid, field, grid.cell_clamped(q.x, q.y))
}

/// The end of the straight glide from (x, y, z) on heading (cx, sy): the distance from
/// `goal` to its stop, the stop, and whether it ends in field `field` (touchdown and stop on
/// the field's grass, both within `radius` of the goal: a caller that knows no farther point
/// is in the field skips their look-ups; and with `clear`, the roll and the final glide clear
/// by [`end_clear`]). The one end of the planner's cost and of [`clear_stop`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn glide_end(
    prm: &GlideParams,
    grid: &MapGrid,
    goal: Vec2,
    field: u32,
    radius: f32,
    clear: bool,
    x: f32,
    y: f32,
    z: f32,
    cx: f32,
    sy: f32,
) -> (f32, Vec2, bool) {
    let (d, d_touchdown, touchdown, stop) = glide_stop(prm, goal, x, y, z, cx, sy);
    let ok = d <= radius
        && d_touchdown <= radius
        && in_field(grid, field, stop)
        && in_field(grid, field, touchdown)
        && (!clear || {
            let (track, ratio) = glide_track(prm, cx, sy);
            end_clear(grid, touchdown, stop, track, ratio, |c| {
                field_grass(grid, field, c)
            })
        });
    (d, stop, ok)
}

/// The distance from `goal` to the stop of the straight glide from (x, y, z) on heading
/// (cx, sy) when that glide ends clear in field `field` ([`glide_end`] with the end's tile
/// walk); `None` when it does not. The planner's `state_cost` with the same end.
#[allow(clippy::too_many_arguments)]
pub fn clear_stop(
    prm: &GlideParams,
    grid: &MapGrid,
    goal: Vec2,
    field: u32,
    x: f32,
    y: f32,
    z: f32,
    cx: f32,
    sy: f32,
) -> Option<f32> {
    let (d, _, ok) = glide_end(prm, grid, goal, field, f32::INFINITY, true, x, y, z, cx, sy);
    ok.then_some(d)
}

/// Where the straight glide from a state ends: the distances from the goal to the stopping
/// point and to the touchdown, and the two points. The one formula of the planner's scalar and
/// lockstep roll-outs (so both round alike) and of landing ahead.
///
/// The aircraft moves at its airspeed along its heading plus the wind, as the kernel steps
/// it: the touchdown lies `z / sink` seconds along that ground track, so a crosswind drifts
/// it sideways (the wind across the heading times the time to the ground); the roll then
/// runs along the heading at the along-heading ground speed, as the simulation rolls it.
/// (Drawing the touchdown along the heading alone put it up to 500 m from where the
/// simulation lands in a 9 m/s crosswind.)
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn glide_stop(
    prm: &GlideParams,
    goal: Vec2,
    x: f32,
    y: f32,
    z: f32,
    cx: f32,
    sy: f32,
) -> (f32, f32, Vec2, Vec2) {
    let along = prm.wind.x * cx + prm.wind.y * sy;
    // Positive: a scenario's wind is slower than the airspeed (validated at load).
    let ground_speed = prm.airspeed + along;
    let glide = z.max(0.0) * ground_speed / prm.sink_rate;
    let time = z.max(0.0) / prm.sink_rate;
    let dir = Vec2::new(cx, sy);
    // The wind across the heading (exactly zero in still air, so still-air plans keep
    // their bits).
    let drift = (prm.wind - dir * along) * time;
    let touchdown = Vec2::new(x, y) + dir * glide + drift;
    let stop = touchdown + dir * (ground_speed * ground_speed / (2.0 * prm.roll_decel));
    (
        stop.distance(goal),
        touchdown.distance(goal),
        touchdown,
        stop,
    )
}

/// Whether the end of a straight glide is clear, by the collision pass's own rule
/// ([`super::check_segment`]): every tile the ground roll from `touchdown` to
/// `stop` crosses is grass of the target field (`in_field(cell)`) with no obstacle, and
/// every tile the final glide crosses is left above its obstacle. The glide comes along the
/// ground track `track` (a unit vector): at `s` metres before the touchdown it is `s / ratio`
/// high, `ratio` being ground metres per metre of height, and it is walked tile by tile
/// from where it is above the tallest obstacle to the touchdown. The one check of the scalar
/// and the lockstep roll-outs.
#[inline(always)]
pub fn end_clear(
    grid: &MapGrid,
    touchdown: Vec2,
    stop: Vec2,
    track: Vec2,
    ratio: f32,
    in_field: impl Fn(usize) -> bool,
) -> bool {
    let obstacle = |cell: usize| grid.cell_obstacle_height(cell);
    let len = touchdown.distance(stop);
    // The map's clearance bounds at the touchdown (`MapGrid::clearance_at`). Inside a disc
    // free of non-grass and obstacles the roll needs no walk; inside an obstacle-free disc
    // as wide as the low part of the glide, the approach needs none.
    let clear = grid.clearance_at(touchdown);
    if clear.0 < len {
        let mut ok = true;
        super::traverse_cells(grid, touchdown, stop, |cell, _| {
            ok &= in_field(cell) && obstacle(cell) == 0.0;
        });
        if !ok {
            return false;
        }
    }
    let reach = grid.data.max_obstacle_height * ratio;
    if clear.1 >= reach {
        return true;
    }
    // A glide with no roll (zero ground speed) has no approach to check but its touchdown
    // tile.
    if !(len > 0.0 && ratio.is_finite()) {
        return grid.obstacle_height_at(touchdown) == 0.0;
    }
    // The approach, walked from where it is above the tallest obstacle down to the
    // touchdown: a tile is left at segment parameter t, (1 − t) · high above the ground.
    let from = touchdown - track * reach.min(4096.0 * grid.tile_m);
    let high = touchdown.distance(from) / ratio;
    let mut ok = true;
    super::traverse_cells(grid, from, touchdown, |cell, t| {
        ok &= high * (1.0 - t) >= obstacle(cell);
    });
    ok
}

/// Whether one glide step from (x0, y0, z0) to (x, y, z) passes above the obstacles, by the
/// collision pass's own rule ([`super::check_segment`]): every tile the step
/// crosses is left above the height of its obstacle. (Points sampled along the step let a
/// plan clip the corner of a tree's tile, or leave the tile lower than at the sample, and
/// crash where it predicted a landing.) A roll-out that fails it is dead: its vertices can
/// be neither drawn nor the plan's end, so a plan never flies through a tree on its way
/// down (the final glide's is [`end_clear`]). The one check of the scalar and the lockstep
/// roll-outs.
#[inline(always)]
pub fn step_clear(grid: &MapGrid, x0: f32, y0: f32, z0: f32, x: f32, y: f32, z: f32) -> bool {
    let top = grid.data.max_obstacle_height;
    if z > top && z0 > top {
        return true;
    }
    // No obstacle tile within the step's length of its start (the map's clearance bound):
    // no tile it crosses holds one, and the walk is not needed.
    let (dx, dy) = (x - x0, y - y0);
    let reach = grid.clearance_at(Vec2::new(x0, y0)).1;
    if reach * reach > dx * dx + dy * dy {
        return true;
    }
    // Lower all along than the tallest obstacle near its start: no tile it crosses holds a
    // taller one.
    let near = grid.top_reach_m();
    if dx * dx + dy * dy <= near * near && above_top(z0, z, grid.obstacle_top_near(x0, y0)) {
        return true;
    }
    step_walk_clear(grid, x0, y0, z0, x, y, z)
}

/// Whether a straight step from height `z0` to `z` stays above `top` everywhere by the tile
/// walk's own arithmetic: its height at a tile's exit, `z0 + (z − z0) · t` for t in [0, 1],
/// rounds to at most a few units in the last place below min(z0, z), and 1 mm covers that
/// for any height under 8 km.
#[inline(always)]
pub fn above_top(z0: f32, z: f32, top: f32) -> bool {
    z0.min(z) - 1e-3 > top
}

/// The tile walk of [`step_clear`] without its three bounds (a step above the tallest
/// obstacle, a step shorter than its start's distance to the nearest obstacle tile, a step
/// above the tallest obstacle near its start), which the lockstep roll-outs test in vector
/// lanes first.
#[inline]
pub fn step_walk_clear(grid: &MapGrid, x0: f32, y0: f32, z0: f32, x: f32, y: f32, z: f32) -> bool {
    let mut ok = true;
    super::traverse_cells(grid, Vec2::new(x0, y0), Vec2::new(x, y), |cell, t| {
        ok &= z0 + (z - z0) * t >= grid.cell_obstacle_height(cell);
    });
    ok
}

/// The ground track of a straight glide on heading (cx, sy) (a unit vector; the heading
/// where the wind stops the aircraft over the ground) and its ground metres per metre of
/// height.
#[inline(always)]
pub fn glide_track(prm: &GlideParams, cx: f32, sy: f32) -> (Vec2, f32) {
    let dir = Vec2::new(cx, sy);
    if prm.wind == Vec2::ZERO {
        // Still air: the heading and V / Ż exactly.
        return (dir, prm.airspeed / prm.sink_rate);
    }
    let ground = dir * prm.airspeed + prm.wind;
    let speed = ground.length();
    let track = if speed > 0.0 { ground / speed } else { dir };
    (track, speed / prm.sink_rate)
}
