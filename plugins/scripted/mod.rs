//! The scripted glide controller: the baseline the learned controllers must beat.
//!
//! [`ScriptedPlugin`] plans, once per (map, goal, aircraft type), an approach into the target
//! field ([`plan_approach`]): of 32 landing directions it takes the one whose straight run
//! through the goal, inside the target field and clear of obstacles, best holds the ground
//! roll, with a final approach that stays on the map and clears the obstacles under the glide
//! path. The touchdown point is placed so that the aircraft stops as close to the goal as that
//! run allows.
//!
//! Each step it flies to that strip by one of two guidances ([`ScriptedConfig::guidance`]):
//!
//! **Path guidance** (`Path`, the default; [`path`]) plans in the air mass, so it holds in a
//! wind: each step it re-plans the shortest Dubins path to a final on the strip's course (the
//! model that judges a landing site reachable) and manages energy by the final's length, by
//! turning away and by orbits. An aircraft with a chosen landing site (`BestReachable`,
//! [`crate::sites::LandingSite`]) lands on that site's strip instead of the plan's. When its
//! path is lost it tries the field's other strips, then lands ahead in the field, clear of
//! obstacles ([`ahead`]: constant-bank holds judged by the planner's end check); so does a
//! final whose straight glide would not stop clear in the field.
//!
//! **The traffic pattern** (`Pattern`, [`scripted_bank`]) is the still-air pattern with
//! continuous energy management:
//! * **Enter**: head for the downwind leg (a line parallel to the final approach, two turn
//!   radii to the side, flown away from the field), joining it at a shallow angle. If the
//!   height in excess of the shortest pattern is more than the downwind leg can absorb,
//!   first **Orbit** at full bank (each orbit burns a fixed height).
//! * **Downwind**: track the leg away from the field; the pattern's length grows by V per
//!   second while the height falls by Ż, so the moment to turn is exact: turn **Base** (a 180°
//!   turn at the pattern radius) when the height left equals the base turn plus the final
//!   back to touchdown over the glide ratio, plus a margin.
//! * **Final**: track the centreline to touchdown; small residual excess is burnt with S-turns
//!   that stop short of touchdown, so the roll starts aligned with the field.
//!
//! With the pattern, an aircraft with a chosen landing site lands on the site's course.
//!
//! Steering turns a desired heading into bank with a first-order heading loop
//! (bank = heading error / (τ c_φ), clamped).
//!
//! The settings are [`ScriptedConfig`] (`config.rs`, with their checks); an aircraft that gets
//! one is set up by this plugin's observer.

pub mod ahead;
pub mod config;
pub mod path;

pub use config::{Guidance, ScriptedConfig};
pub use path::{PathGuide, PathMode};

use crate::aircraft::{AircraftId, KinematicsQuery, glider_state};
use crate::prelude::*;
use crate::sites::LandingSite;
use std::collections::HashMap;

/// A planned landing: touchdown point and landing course.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ApproachPlan {
    /// Where the wheels should touch, m.
    pub touchdown: Vec2,
    /// Unit landing direction.
    pub course: Vec2,
    /// Expected stopping point, m.
    pub stop: Vec2,
    /// Length of clear run available through the goal along the course, m.
    pub clear_run: f32,
    /// Side of the downwind leg: +1 left of the course (a left-hand pattern), −1 right.
    pub side: f32,
}

/// Pattern mode of one aircraft.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Mode {
    /// Heading for the downwind leg.
    #[default]
    Enter,
    /// Orbiting at full bank to burn a large excess.
    Orbit,
    /// On the downwind leg, flying away from the field.
    Downwind,
    /// In the 180° turn from downwind to final.
    Base,
    /// On the centreline.
    Final,
}

/// Per-aircraft state of the scripted controller.
#[derive(Component, Clone, Debug)]
pub struct ScriptedGlide {
    /// Settings.
    pub cfg: ScriptedConfig,
    /// The landing plan.
    pub plan: ApproachPlan,
    /// Current mode.
    pub mode: Mode,
    /// Side of the current S-turn or offset (+1 left, −1 right).
    pub side: f32,
    /// Path guidance ([`path`]), when it flies this aircraft instead of the pattern.
    pub path: Option<PathGuide>,
    /// Whether path guidance lands ahead in the field ([`ahead`]: its path was lost, or its
    /// final would not stop clear in the field); once set, it stays (a step where no hold
    /// ends clear flies path guidance's bank).
    pub ahead: bool,
}

/// Registers the set-up observer and [`fly_scripted`] in `SimSystems::Control`.
pub struct ScriptedPlugin;

impl Plugin for ScriptedPlugin {
    fn build(&self, app: &mut App) {
        app.add_observer(setup_scripted);
        app.add_observer(replan_scripted);
        app.add_systems(SimSchedule, crate::sim::in_control(fly_scripted));
    }
}

/// (map, goal x and y bits, aircraft type, fixed course bits): one plan each.
type PlanKey = (u16, u32, u32, u16, Option<(u32, u32)>);

#[derive(Default)]
struct PlanCache(HashMap<PlanKey, ApproachPlan>);

/// What the set-up observer reads of a new scripted aircraft.
type SetupQuery<'a> = (
    &'a ScriptedConfig,
    &'a Goal,
    &'a MapId,
    &'a AircraftType,
    &'a AircraftId,
    Option<&'a LandingSite>,
);

/// Observer: plans the approach of a new `Scripted` aircraft.
fn setup_scripted(
    add: On<Add<ScriptedConfig>>,
    q: Query<SetupQuery>,
    maps: Query<(&MapId, &MapGrid)>,
    table: Res<AircraftTable>,
    mut cache: Local<PlanCache>,
    mut commands: Commands,
) {
    plan_scripted(add.entity, &q, &maps, &table, &mut cache, &mut commands);
}

/// Observer: plans again when a scripted aircraft's landing site is replaced in flight
/// (`BestReachable(recheck_s: …)`, [`crate::sites::rechoose_sites`]). At spawn the site
/// comes before the controller, and this finds no scripted aircraft yet.
fn replan_scripted(
    ins: On<Insert<LandingSite>>,
    q: Query<SetupQuery>,
    maps: Query<(&MapId, &MapGrid)>,
    table: Res<AircraftTable>,
    mut cache: Local<PlanCache>,
    mut commands: Commands,
) {
    plan_scripted(ins.entity, &q, &maps, &table, &mut cache, &mut commands);
}

/// Plans the approach of scripted aircraft `entity` to its goal (and its site, if any).
fn plan_scripted(
    entity: Entity,
    q: &Query<SetupQuery>,
    maps: &Query<(&MapId, &MapGrid)>,
    table: &AircraftTable,
    cache: &mut PlanCache,
    commands: &mut Commands,
) {
    let Ok((cfg, goal, map, ty, id, site)) = q.get(entity) else {
        return;
    };
    let Some((_, grid)) = maps.iter().find(|(m, _)| **m == *map) else {
        return;
    };
    let params = table.0[ty.0 as usize];
    // A chosen landing site fixes the course; otherwise the best of 32 is taken.
    let course = site.map(|s| s.0.dir());
    let key = (
        map.0,
        goal.pos.x.to_bits(),
        goal.pos.y.to_bits(),
        ty.0,
        course.map(|c| (c.x.to_bits(), c.y.to_bits())),
    );
    let plan = *cache
        .0
        .entry(key)
        .or_insert_with(|| plan_approach(grid, goal, &params, cfg, course));
    let side = if id.index % 2 == 0 { 1.0 } else { -1.0 };
    let path = (cfg.guidance == Guidance::Path).then(|| match site {
        Some(LandingSite(st)) => PathGuide {
            aim_beyond: true,
            ..PathGuide::new(
                st.threshold(),
                st.dir(),
                st.length_m,
                st.final_room_m,
                st.kind.roll_friction(),
                side,
                grid.extent,
            )
        },
        None => {
            // The plan's strip: its roll and the clear run beyond its stop.
            let ahead = clear_run(grid, goal, plan.stop, plan.course, 1000.0);
            PathGuide::new(
                plan.touchdown,
                plan.course,
                (plan.stop - plan.touchdown).length() + ahead,
                cfg.final_m,
                TerrainKind::Grass.roll_friction(),
                side,
                grid.extent,
            )
        }
    });
    commands.entity(entity).insert(ScriptedGlide {
        cfg: cfg.clone(),
        plan,
        mode: Mode::Enter,
        side,
        path,
        ahead: false,
    });
}

/// Length of clear run from `from` along `dir` inside the goal's field (grass, no obstacle,
/// on the map), sampled every 4 m, up to `cap`.
fn clear_run(grid: &MapGrid, goal: &Goal, from: Vec2, dir: Vec2, cap: f32) -> f32 {
    let mut d = 0.0;
    while d < cap {
        let p = from + dir * (d + 4.0);
        if !grid.contains(p.x, p.y) {
            break;
        }
        let cell = grid.cell_clamped(p.x, p.y);
        if grid.data.kinds[cell] != TerrainKind::Grass as u8
            || grid.data.fields[cell] != goal.field
            || grid.obstacle_in(cell).is_some()
        {
            break;
        }
        d += 4.0;
    }
    d
}

/// Radius of the pattern's turns: 1.25 × the full-bank radius, leaving bank for corrections.
pub fn pattern_radius(p: &GlideParams) -> f32 {
    1.25 * p.min_turn_radius()
}

/// Shortest final approach after the base turn, m.
const FINAL_MIN: f32 = 400.0;

/// Chooses the landing direction (of 32, or the given `course`), touchdown point and pattern
/// side (see the module docs).
pub fn plan_approach(
    grid: &MapGrid,
    goal: &Goal,
    p: &GlideParams,
    cfg: &ScriptedConfig,
    course: Option<Vec2>,
) -> ApproachPlan {
    let roll = p.roll_distance();
    let ratio = p.glide_ratio();
    let r = pattern_radius(p);
    let margin = 24.0;
    let mut best: Option<(f32, ApproachPlan)> = None;
    let edge = 120.0;
    let on_map =
        |q: Vec2| q.x > edge && q.y > edge && q.x < grid.extent - edge && q.y < grid.extent - edge;
    let courses: Vec<Vec2> = match course {
        Some(u) => vec![u],
        None => (0..32)
            .map(|k| {
                let a = k as f32 * std::f32::consts::TAU / 32.0;
                Vec2::new(a.cos(), a.sin())
            })
            .collect(),
    };
    for u in courses {
        let n = Vec2::new(-u.y, u.x);
        let fwd = clear_run(grid, goal, goal.pos, u, 3000.0);
        let back = clear_run(grid, goal, goal.pos, -u, 3000.0);
        // Stop point s along u (goal = 0): roll occupies [s - roll, s], inside [-back, fwd].
        let lo = -back + margin + roll;
        let hi = fwd - margin;
        let (stop_s, slack) = if lo <= hi {
            (0f32.clamp(lo, hi), hi - lo)
        } else {
            ((lo + hi) * 0.5, hi - lo)
        };
        let touchdown = goal.pos + u * (stop_s - roll);
        let stop = goal.pos + u * stop_s;
        // Obstacles above the glide path before touchdown.
        let mut blocked = 0.0;
        let mut x = 0.0;
        while x < 400.0 {
            let q = touchdown - u * x;
            if let Some(o) = grid.cell(q.x, q.y).and_then(|c| grid.obstacle_in(c))
                && o.height + 3.0 > x / ratio
            {
                blocked += 1.0;
            }
            x += 8.0;
        }
        // The pattern (final, downwind leg and its extension) must stay on the map.
        let far = touchdown - u * (FINAL_MIN + cfg.final_m);
        for side in [1.0f32, -1.0] {
            let pts = [
                far,
                touchdown - u * FINAL_MIN,
                touchdown + n * side * 2.0 * r - u * FINAL_MIN,
                far + n * side * 2.0 * r,
                far + n * side * 3.0 * r,
            ];
            let off_map = pts.iter().filter(|q| !on_map(**q)).count() as f32;
            let score = slack.min(400.0) - 200.0 * blocked - stop_s.abs() * 0.5 - 5000.0 * off_map;
            let plan = ApproachPlan {
                touchdown,
                course: u,
                stop,
                clear_run: fwd + back,
                side,
            };
            if best.as_ref().is_none_or(|(s, _)| score > *s) {
                best = Some((score, plan));
            }
        }
    }
    best.map(|b| b.1).unwrap_or(ApproachPlan {
        touchdown: goal.pos,
        course: Vec2::X,
        stop: goal.pos,
        clear_run: 0.0,
        side: 1.0,
    })
}

/// The bank that turns the heading from `theta` towards `desired` with time constant `tau`
/// s (bank = heading error / (τ c_φ)), clamped to the limit: both guidances steer with it.
pub(crate) fn steer(theta: f32, desired: f32, tau: f32, p: &GlideParams) -> f32 {
    (wrap(desired - theta) / (tau * p.c_phi)).clamp(-p.bank_limit, p.bank_limit)
}

pub(crate) fn wrap(a: f32) -> f32 {
    let t = std::f32::consts::TAU;
    a - t * ((a + std::f32::consts::PI) / t).floor()
}

fn heading_of(v: Vec2) -> f32 {
    v.y.atan2(v.x)
}

/// One decision: the bank command and the next mode / side.
pub fn scripted_bank(s: &GliderState, c: &ScriptedGlide, p: &GlideParams) -> (f32, Mode, f32) {
    let cfg = &c.cfg;
    let plan = &c.plan;
    let pos = s.pos.truncate();
    let z = s.pos.z;
    let ratio = p.glide_ratio();
    let u = plan.course;
    let n = Vec2::new(-u.y, u.x) * plan.side; // towards the downwind leg
    let w = -u; // downwind direction
    let r = pattern_radius(p);
    let theta = s.heading();
    let mut mode = c.mode;
    let side = c.side;
    let rel = pos - plan.touchdown;
    let along = rel.dot(u); // negative before touchdown
    let xt = rel.dot(n); // towards the downwind side
    let steer = |desired: f32| steer(theta, desired, cfg.steer_tau_s, p);
    let base_turn = std::f32::consts::PI * r;
    let orbit_loss = std::f32::consts::TAU * p.min_turn_radius() / ratio;
    let burnable = 2.0 * cfg.final_m / ratio;

    // Downwind-leg coordinates: origin abeam the shortest final, direction w.
    let d0 = plan.touchdown - u * FINAL_MIN + n * 2.0 * r;
    let s_dw = (pos - d0).dot(w);
    let l_dw = (pos - d0).dot(n); // positive: outside the leg (away from the centreline)

    if matches!(mode, Mode::Enter | Mode::Orbit) {
        let join = d0 + w * (s_dw.max(0.0) + 500.0);
        let to_join = join - pos;
        let need =
            (to_join.length() + base_turn + FINAL_MIN + s_dw.max(0.0)) / ratio + cfg.margin_m;
        let excess = z - need;
        if mode == Mode::Enter && excess > burnable + 0.2 * orbit_loss {
            mode = Mode::Orbit;
        } else if mode == Mode::Orbit && excess < burnable - 0.2 * orbit_loss {
            mode = Mode::Enter;
        }
        if excess < -cfg.margin_m {
            // Too low for any pattern: go straight for the centreline.
            mode = Mode::Final;
        } else if mode == Mode::Orbit {
            return (p.bank_limit * side, mode, side);
        } else {
            if l_dw.abs() < 150.0 && wrap(theta - heading_of(w)).abs() < 50f32.to_radians() {
                mode = Mode::Downwind;
            } else {
                return (steer(heading_of(to_join)), mode, side);
            }
        }
    }
    if mode == Mode::Downwind {
        let need = (base_turn + (-along).max(0.0)) / ratio + cfg.margin_m;
        if z <= need && -along >= FINAL_MIN - 50.0 {
            mode = Mode::Base;
        } else {
            let h = heading_of(w) + (-l_dw / 150.0).atan().clamp(-0.8, 0.8);
            return (steer(h), mode, side);
        }
    }
    if mode == Mode::Base {
        if wrap(theta - heading_of(u)).abs() < 20f32.to_radians() {
            mode = Mode::Final;
        } else {
            // Turn towards the centreline at the pattern radius.
            let turn_dir = plan.side;
            let bank = (p.airspeed / (r * p.c_phi)).min(p.bank_limit);
            let _ = xt;
            return (turn_dir * bank, mode, side);
        }
    }
    let (h, side) = final_heading(rel, u, z, ratio, side, cfg);
    (steer(h), mode, side)
}

/// Final: the heading that tracks the centreline through the touchdown point (`rel` is the
/// aircraft's position relative to it), with S-turns that burn residual height and stop
/// 350 m short of touchdown; and the S-turn side.
fn final_heading(
    rel: Vec2,
    u: Vec2,
    z: f32,
    ratio: f32,
    mut side: f32,
    cfg: &ScriptedConfig,
) -> (f32, f32) {
    let along = rel.dot(u);
    let to_go = (-along).max(0.0);
    let need = to_go / ratio;
    let excess = z - need;
    let xt_c = rel.dot(Vec2::new(-u.y, u.x));
    let mut h = heading_of(u) + (-xt_c / 120.0).atan().clamp(-1.2, 1.2);
    if excess > 4.0 && to_go > 350.0 {
        if xt_c * side > cfg.weave_m {
            side = -side;
        }
        let avail = ratio * z;
        let cos_off = (to_go / avail.max(1.0)).clamp(cfg.max_offset_deg.to_radians().cos(), 1.0);
        h += side * cos_off.acos();
    }
    (h, side)
}

/// What [`fly_scripted`] reads and writes of an aircraft: its landing site and its map's
/// catalogue when it has one.
type FlyQuery<'a> = (
    KinematicsQuery,
    &'a AircraftType,
    &'a mut ScriptedGlide,
    &'a mut ControlInput,
    &'a MapId,
    &'a Goal,
    Option<(&'a LandingSite, &'a crate::sites::Catalogue)>,
);

/// Writes the bank command of every active scripted aircraft (in parallel).
pub fn fly_scripted(
    table: Res<AircraftTable>,
    clock: Res<crate::sim::SimClock>,
    mut q: Query<FlyQuery, With<crate::aircraft::Active>>,
    maps: Query<(&MapId, &MapGrid)>,
) {
    let table = &table.0;
    q.par_iter_mut()
        .for_each(|(k, ty, mut c, mut input, map, goal, site)| {
            let s = glider_state(k);
            if s.phase != Phase::Flying {
                return;
            }
            let p = &table[ty.0 as usize];
            if let Some(mut g) = c.path {
                if c.cfg.memoryless {
                    // The side it was spawned with (the pattern alone changes `c.side`).
                    g = g.afresh(c.side);
                    c.ahead = false;
                }
                input.bank = path::path_bank(&s, &mut g, p, &c.cfg, clock.dt);
                // A lost path: another strip of the site's field, if one is reachable (the
                // site, its field and the trial's goal stay as chosen).
                if c.cfg.switch_strips
                    && let Some((LandingSite(site), cat)) = site
                    && let Some(mut other) = path::other_strip(
                        &s,
                        &g,
                        cat.0.sites.iter().filter(|x| x.field == site.field),
                        p,
                        &c.cfg,
                    )
                {
                    input.bank = path::path_bank(&s, &mut other, p, &c.cfg, clock.dt);
                    g = other;
                }
                // Land ahead in the field, if a hold there ends clear: when the path is
                // still lost, or on the final when the straight glide from here would not
                // stop clear in the field (a long landing off a short strip's end, a roll
                // into an obstacle). Once landing ahead, it stays so.
                if c.cfg.land_ahead
                    && let Some((_, grid)) = maps.iter().find(|(m, _)| *m == map)
                    && (c.ahead
                        || (g.mode != PathMode::Final && g.spare_m < path::LOST_M)
                        || (g.mode == PathMode::Final
                            && !ahead::straight_ends_clear(&s, p, grid, goal.pos, goal.field)))
                    && let Some(bank) =
                        ahead::land_ahead(&s, p, grid, goal.pos, goal.field, clock.dt)
                {
                    input.bank = bank;
                    if !c.ahead {
                        c.ahead = true;
                    }
                }
                if c.path != Some(g) {
                    c.path = Some(g);
                }
                return;
            }
            let (bank, mode, side) = scripted_bank(&s, &c, p);
            input.bank = bank;
            if c.mode != mode || c.side != side {
                c.mode = mode;
                c.side = side;
            }
        });
}
