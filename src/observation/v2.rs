//! Observation v2: egocentric, goal-relative and terrain-aware, with no absolute x, y or θ,
//! so that a policy trained on some maps and goals reads the same kind of numbers on others.
//!
//! [`DIM`] float32 values ([`LAYOUT`]), all in the aircraft's frame (forward along the
//! heading, left to its left):
//!
//! | entries | what |
//! |---|---|
//! | 0 | range to the goal, m |
//! | 1, 2 | sin and cos of the goal's bearing relative to the heading |
//! | 3 | height above the ground, m |
//! | 4 | height margin: height less the still-air glide height needed to reach the goal, m |
//! | 5, 6 | wind along the heading and to the left, m/s |
//! | 7 | previous applied bank, rad |
//! | 8–11 | target field geometry: how far the field runs from the goal forward, left, back and right (heading-aligned, obstacle-free grass of the target field, capped at [`RUN_CAP_M`]) |
//! | 12–15 | how far the map's edge lies forward, left, back and right of the aircraft, capped at [`EDGE_CAP_M`] (leaving the map ends a trial) |
//! | 12– | a heading-aligned [`PATCH`] × [`PATCH`] patch around the aircraft: at each point the map's clearance to the nearest tile that is not obstacle-free grass, capped at [`CLEAR_CAP_M`] and divided by it (0 off the map or on anything unlandable) |
//!
//! The patch points lie [`PATCH_STEP_M`] apart, from [`PATCH_BACK_M`] behind the aircraft
//! forward, and symmetric left and right. Everything is a function of the aircraft's state
//! (x, y, z, θ, previous bank) and its [`Context`], so MBOP can rebuild the observation of an
//! imagined state exactly ([`crate::learn::mbop`]).

use crate::terrain::MapGrid;
use glam::Vec2;

/// Patch points per side.
pub const PATCH: usize = 8;
/// Distance between patch points, m.
pub const PATCH_STEP_M: f32 = 40.0;
/// The first patch row lies this far behind the aircraft, m.
pub const PATCH_BACK_M: f32 = 60.0;
/// Clearance cap of a patch entry, m.
pub const CLEAR_CAP_M: f32 = 80.0;
/// Cap of a field run, m.
pub const RUN_CAP_M: f32 = 480.0;
/// Cap of an edge distance, m.
pub const EDGE_CAP_M: f32 = 3000.0;
/// Entries before the patch.
pub const HEAD: usize = 16;
/// Observation size.
pub const DIM: usize = HEAD + PATCH * PATCH;

/// Names of the entries before the patch (the patch entries are `patch_<row>_<col>`, row 0
/// the rearmost, column 0 the leftmost).
pub const HEAD_LAYOUT: [&str; HEAD] = [
    "range_m",
    "sin_bearing",
    "cos_bearing",
    "height_m",
    "height_margin_m",
    "wind_along_mps",
    "wind_left_mps",
    "prev_bank_rad",
    "field_forward_m",
    "field_left_m",
    "field_back_m",
    "field_right_m",
    "edge_forward_m",
    "edge_left_m",
    "edge_back_m",
    "edge_right_m",
];

/// All entry names, in order.
pub fn layout() -> Vec<String> {
    let mut v: Vec<String> = HEAD_LAYOUT.iter().map(|s| s.to_string()).collect();
    for r in 0..PATCH {
        for c in 0..PATCH {
            v.push(format!("patch_{r}_{c}"));
        }
    }
    v
}

/// What an observation needs besides the aircraft's state: its map, goal, target field and
/// aircraft.
#[derive(Clone, Copy, Debug)]
pub struct Context<'a> {
    /// The aircraft's map.
    pub grid: &'a MapGrid,
    /// The goal, m.
    pub goal: Vec2,
    /// The target field's id.
    pub field: u32,
    /// Steady wind (east, north), m/s.
    pub wind: Vec2,
    /// Still-air glide slope: sink rate / airspeed.
    pub slope: f32,
    /// The aircraft's parameters (observation v3's reach margin).
    pub params: crate::aircraft::dynamics::GlideParams,
    /// The landing strip observation v3 describes ([`crate::sites::goal_site`], or the chosen
    /// site); `None` in v2, or when the goal has no strip.
    pub strip: Option<crate::sites::Site>,
}

impl<'a> Context<'a> {
    /// The context of an aircraft with these parameters flying to `goal`.
    pub fn new(
        grid: &'a MapGrid,
        goal: Vec2,
        field: u32,
        params: &crate::aircraft::dynamics::GlideParams,
    ) -> Self {
        Context {
            grid,
            goal,
            field,
            wind: params.wind,
            slope: params.sink_rate / params.airspeed.max(1e-3),
            params: *params,
            strip: None,
        }
    }

    /// The same context describing `strip` (observation v3).
    pub fn with_strip(mut self, strip: Option<crate::sites::Site>) -> Self {
        self.strip = strip;
        self
    }

    /// How far obstacle-free grass of the target field runs from the goal along `dir`, m.
    fn run(&self, dir: Vec2) -> f32 {
        let g = self.grid;
        let step = 0.5 * g.tile_m;
        let mut d = 0.0;
        while d < RUN_CAP_M {
            let q = self.goal + dir * (d + step);
            let Some(c) = g.cell(q.x, q.y) else {
                break;
            };
            if g.data.fields[c] != self.field
                || g.data.kinds[c] != crate::terrain::TerrainKind::Grass as u8
                || g.obstacle_in(c).is_some()
            {
                break;
            }
            d += step;
        }
        d.min(RUN_CAP_M)
    }
}

/// The observation at position (x, y, z) with heading θ (rad) and the previous applied bank.
pub fn observation(
    ctx: &Context,
    x: f32,
    y: f32,
    z: f32,
    theta: f32,
    prev_bank: f32,
) -> [f32; DIM] {
    let mut o = [0f32; DIM];
    let (s, c) = theta.sin_cos();
    let fwd = Vec2::new(c, s);
    let left = Vec2::new(-s, c);
    let p = Vec2::new(x, y);
    let to_goal = ctx.goal - p;
    let range = to_goal.length();
    // Bearing of the goal in the aircraft's frame.
    let (gf, gl) = (to_goal.dot(fwd), to_goal.dot(left));
    let (sb, cb) = if range > 1e-3 {
        (gl / range, gf / range)
    } else {
        (0.0, 1.0)
    };
    o[0] = range;
    o[1] = sb;
    o[2] = cb;
    o[3] = z;
    o[4] = z - range * ctx.slope;
    o[5] = ctx.wind.dot(fwd);
    o[6] = ctx.wind.dot(left);
    o[7] = prev_bank;
    o[8] = ctx.run(fwd);
    o[9] = ctx.run(left);
    o[10] = ctx.run(-fwd);
    o[11] = ctx.run(-left);
    let g = ctx.grid;
    for (k, d) in [fwd, left, -fwd, -left].into_iter().enumerate() {
        o[12 + k] = edge_distance(p, d, g.extent);
    }
    let ground = &g.clearance().ground_m;
    let half = (PATCH as f32 - 1.0) * 0.5 * PATCH_STEP_M;
    for r in 0..PATCH {
        let f = -PATCH_BACK_M + r as f32 * PATCH_STEP_M;
        for col in 0..PATCH {
            let l = half - col as f32 * PATCH_STEP_M;
            let q = p + fwd * f + left * l;
            o[HEAD + r * PATCH + col] = match g.cell(q.x, q.y) {
                Some(cell) => ground[cell].min(CLEAR_CAP_M) / CLEAR_CAP_M,
                None => 0.0,
            };
        }
    }
    o
}

/// Distance from `p` along the unit vector `d` to the edge of the square [0, extent]², capped
/// at [`EDGE_CAP_M`]; 0 outside it.
fn edge_distance(p: Vec2, d: Vec2, extent: f32) -> f32 {
    if !(0.0..=extent).contains(&p.x) || !(0.0..=extent).contains(&p.y) {
        return 0.0;
    }
    let along = |x: f32, dx: f32| {
        if dx > 1e-6 {
            (extent - x) / dx
        } else if dx < -1e-6 {
            -x / dx
        } else {
            f32::INFINITY
        }
    };
    along(p.x, d.x).min(along(p.y, d.y)).min(EDGE_CAP_M)
}

/// Finite bounds of every entry on a map of side `extent` (m), ceiling `z_max` (m), with the
/// bank limit (rad) and the largest wind (m/s) the data may hold. The wind entries span at
/// least ±1 m/s, so that a calm world's space is not a degenerate box.
pub fn bounds(extent: f32, z_max: f32, bank_limit: f32, wind_max: f32) -> (Vec<f32>, Vec<f32>) {
    let diag = extent * std::f32::consts::SQRT_2 + 2.0 * extent;
    let wind_max = wind_max.max(1.0);
    let mut low = vec![
        0.0,
        -1.0,
        -1.0,
        0.0,
        -diag,
        -wind_max,
        -wind_max,
        -bank_limit,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ];
    let mut high = vec![
        diag, 1.0, 1.0, z_max, z_max, wind_max, wind_max, bank_limit, RUN_CAP_M, RUN_CAP_M,
        RUN_CAP_M, RUN_CAP_M, EDGE_CAP_M, EDGE_CAP_M, EDGE_CAP_M, EDGE_CAP_M,
    ];
    low.resize(DIM, 0.0);
    high.resize(DIM, 1.0);
    (low, high)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::terrain::{TerrainParams, generate};

    fn grid() -> MapGrid {
        let p = TerrainParams::default();
        MapGrid::new("t", 7, &p, generate(&p, 7))
    }

    #[test]
    fn the_observation_does_not_change_when_the_world_is_moved_and_turned_with_the_aircraft() {
        // Same relative geometry, other absolute position: the goal-relative head entries are
        // the same (the patch and the field runs read the map, which did not move).
        let g = grid();
        let params = crate::aircraft::dynamics::GlideParams::default();
        let goal = Vec2::new(2000.0, 2000.0);
        let ctx = Context::new(&g, goal, g.field_at(goal.x, goal.y), &params);
        let a = observation(&ctx, 1000.0, 2000.0, 500.0, 0.0, 0.1);
        // The aircraft 1000 m south of the goal, heading north: the goal is dead ahead.
        let b = observation(
            &ctx,
            2000.0,
            1000.0,
            500.0,
            std::f32::consts::FRAC_PI_2,
            0.1,
        );
        for i in 0..8 {
            assert!(
                (a[i] - b[i]).abs() < 1e-3,
                "entry {i}: {} vs {}",
                a[i],
                b[i]
            );
        }
        assert!((a[0] - 1000.0).abs() < 1e-3);
        assert!(
            a[1].abs() < 1e-6 && (a[2] - 1.0).abs() < 1e-6,
            "goal dead ahead"
        );
        assert!((a[4] - (500.0 - 1000.0 * 3.85 / 35.0)).abs() < 1e-2);
        // Goal to the left: bearing sine +1.
        let c = observation(&ctx, 2000.0, 1000.0, 500.0, 0.0, 0.0);
        assert!((c[1] - 1.0).abs() < 1e-6 && c[2].abs() < 1e-6);
        // Heading east from (2000, 1000) on a 4096 m map: the edge is 2096 m ahead, 3096 m
        // (capped at 3000) to the left (north), 2000 m behind, 1000 m to the right.
        assert_eq!(c[12..16], [2096.0, 3000.0, 2000.0, 1000.0]);
    }

    #[test]
    fn the_patch_sees_landable_grass_and_nothing_off_the_map() {
        let g = grid();
        let params = crate::aircraft::dynamics::GlideParams::default();
        let goal = g.tile_centre(128, 128);
        let ctx = Context::new(&g, goal, g.field_at(goal.x, goal.y), &params);
        // Far off the map: every patch entry is 0.
        let o = observation(&ctx, -5000.0, -5000.0, 300.0, 0.3, 0.0);
        assert!(o[HEAD..].iter().all(|&v| v == 0.0));
        // Over the goal (the PoI of a grass field): the patch holds clear grass.
        let poi = crate::scenario::resolve_goal(&g, &crate::scenario::GoalSpec::Poi).unwrap();
        let ctx = Context::new(&g, poi.pos, poi.field, &params);
        let o = observation(&ctx, poi.pos.x, poi.pos.y, 300.0, 0.3, 0.0);
        assert!(
            o[HEAD..].iter().any(|&v| v > 0.5),
            "clear grass around the PoI"
        );
        assert!(
            o[8..12].iter().all(|&r| r > 0.0),
            "the field runs every way from its PoI"
        );
        assert!(o.iter().all(|v| v.is_finite()));
        let (lo, hi) = bounds(g.extent, 1024.0, 0.52, 10.0);
        for i in 0..DIM {
            assert!(
                o[i] >= lo[i] && o[i] <= hi[i],
                "entry {i} = {} outside bounds",
                o[i]
            );
        }
    }
}
