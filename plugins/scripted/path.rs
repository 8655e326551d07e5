//! Path guidance: the scripted controller's wind-aware way of flying to a landing strip.
//!
//! Everything is planned in the air mass, the frame in which a steady wind vanishes and the
//! bank alone sets the turn. Each decision re-plans the shortest Dubins path
//! ([`crate::sites::reach::air_path`], the very model that judges a site reachable) from the
//! aircraft to the gate of a straight final on the strip's course, at the place the gate will
//! have drifted to when the aircraft gets there, and flies its chords: the bank turns the
//! heading by the path's turn between half a step and one and a half steps ahead, because
//! each kernel step moves along its old heading and turns at its end.
//!
//! **Which path.** A ladder of finals runs from [`ScriptedConfig::path_final_m`] to the
//! room the map leaves, at [`ScriptedConfig::path_radius_factor`] × the full-bank radius,
//! with a 60 m final at full bank as the fallback. Of these, the path that stays on the map
//! (sampled every 50 m of its drifting ground track; the other Dubins words are tried when
//! every shortest path leaves it) and leaves closest to [`ScriptedConfig::path_margin_m`] of
//! spare height is flown. The final being flown is kept while its spare height stays in a
//! 10 m band above the margin, so the gate does not jump about.
//!
//! **Too high.** With more than an orbit's excess (about 230 m here) it orbits at full bank,
//! on the side whose circle stays on the map. With less, a one-step look-ahead compares
//! following the path with turning away at full bank to either side, and takes the command
//! after which the best path keeps closest to the band's middle, on the map first and never
//! below the margin; a turn away is held while it keeps burning. Turning away lengthens the
//! path continuously, so excess height is burnt where it arises.
//!
//! **The final** is flown as the reach model flies it: on the course in the air mass,
//! drifting across the centreline by the crosswind and meeting it at the threshold. The roll
//! then starts along the strip. A little excess is taken by landing long on half the strip's
//! slack; the rest is burnt with S-turns that stop 300 m short of the threshold.
//!
//! What it leaves out: obstacles and water along the way (the catalogue clears only each
//! strip's approach), which is where most of its failures on `anywhere.ron` come from.

use super::{ScriptedConfig, steer, wrap};
use crate::aircraft::dynamics::{GlideParams, GliderState, step};
use crate::sites::reach::{air_path, roll_m, turn_sink_factor};
use dubins_paths::PathType;
use dubins_paths::SegmentType;
use glam::Vec2;

/// What path guidance is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PathMode {
    /// Flying the Dubins path to the final's gate.
    #[default]
    Approach,
    /// Turning off the path at full bank to burn excess height.
    Burn,
    /// Orbiting at full bank to burn a large excess.
    Orbit,
    /// On the final, tracking the centreline.
    Final,
}

/// The strip path guidance lands on, and its state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathGuide {
    /// First touchdown point, m.
    pub threshold: Vec2,
    /// Unit landing course.
    pub course: Vec2,
    /// Usable length from the threshold, m.
    pub length_m: f32,
    /// Room for a straight final before the threshold, m.
    pub room_m: f32,
    /// Surface friction factor of the roll.
    pub friction: f32,
    /// Length of the final being flown, m.
    pub final_m: f32,
    /// What it is doing.
    pub mode: PathMode,
    /// Side of the S-turns and orbits (+1 left, −1 right).
    pub side: f32,
    /// Side of the square map, m (paths are kept inside it).
    pub extent: f32,
    /// Turn radius of the path being flown, m.
    pub rho_m: f32,
    /// Spare height of the path last planned, m.
    pub spare_m: f32,
}

impl PathGuide {
    /// A guide to the strip from `threshold` along `course`.
    pub fn new(
        threshold: Vec2,
        course: Vec2,
        length_m: f32,
        room_m: f32,
        friction: f32,
        side: f32,
        extent: f32,
    ) -> Self {
        PathGuide {
            threshold,
            course,
            length_m,
            room_m,
            friction,
            final_m: 0.0,
            mode: PathMode::Approach,
            side,
            extent,
            rho_m: 0.0,
            spare_m: 0.0,
        }
    }
}

/// One decision of path guidance: the bank command (and `g`'s next state) for an aircraft
/// in state `s`, with steps of `dt` s.
pub fn path_bank(
    s: &GliderState,
    g: &mut PathGuide,
    p: &GlideParams,
    cfg: &ScriptedConfig,
    dt: f32,
) -> f32 {
    let u = g.course;
    let n = Vec2::new(-u.y, u.x);
    let pos = s.pos.truncate();
    let theta = s.heading();
    let rel = pos - g.threshold;
    let to_go = -rel.dot(u);
    let vg = (p.airspeed + p.wind.dot(u)).max(1.0);
    // The final is flown as the reach model flies it, on the course in the air mass: it
    // drifts across the centreline by the crosswind and meets it at the threshold. `xt` is
    // the offset from that drifting line.
    let xt = rel.dot(n) + p.wind.dot(n) * (to_go.max(0.0) / vg);
    let track_err = wrap(theta - u.y.atan2(u.x));

    if g.mode != PathMode::Final
        && to_go > 0.0
        && to_go <= g.final_m + 150.0
        && xt.abs() < 40.0
        && track_err.abs() < 15f32.to_radians()
        && g.spare_m <= cfg.path_margin_m + BAND
    {
        g.mode = PathMode::Final;
    } else if g.mode == PathMode::Final && (xt.abs() > 250.0 || track_err.abs() > 2.0) {
        g.mode = PathMode::Approach;
    }

    if g.mode == PathMode::Final {
        return final_bank(s, g, p, cfg, to_go, xt, vg, dt);
    }

    let want = cfg.path_margin_m;
    let Some(plan) = best_plan(s, g, p, cfg) else {
        // No path (a degenerate radius): keep the wings level.
        return 0.0;
    };
    g.final_m = plan.f;
    g.rho_m = plan.rho;
    g.spare_m = plan.spare;
    let follow = first_bank(&plan, p, dt);
    if plan.spare <= want + BAND {
        g.mode = PathMode::Approach;
        return follow;
    }
    // Far too high: orbit at full bank, on the side whose circle stays on the map, until
    // half an orbit's excess is left.
    let orbit = std::f32::consts::TAU * p.min_turn_radius() / p.airspeed
        * p.sink_rate
        * turn_sink_factor(p);
    if g.mode != PathMode::Orbit && plan.spare > want + BAND + orbit {
        let r0 = p.min_turn_radius();
        let pos = s.pos.truncate();
        let fits = |side: f32| {
            let c = pos + Vec2::new(-s.dir.y, s.dir.x) * side * r0;
            inside(c, g.extent, r0 + cfg.path_edge_m)
        };
        if fits(g.side) || fits(-g.side) {
            g.mode = PathMode::Orbit;
            if !fits(g.side) {
                g.side = -g.side;
            }
        }
    } else if g.mode == PathMode::Orbit && plan.spare <= want + BAND + 0.5 * orbit {
        g.mode = PathMode::Burn;
    }
    if g.mode == PathMode::Orbit {
        return g.side * p.bank_limit;
    }
    // Too high for this path: of following it and turning away at full bank either way,
    // take the command after which the best path keeps closest to the margin (on the map
    // first, never below the margin). Turning away lengthens the path continuously, so the
    // excess is burnt where it arises instead of by whole orbits.
    let target = want + 0.5 * BAND;
    let plan_after = |bank: f32| best_plan(&step(s, bank, p, 1.0, dt), g, p, cfg);
    // A turn away is held while it keeps burning (it nets nothing if undone the next step);
    // when it is not, its look-ahead is reused below.
    let mut held = None;
    if g.mode == PathMode::Burn && plan.spare > target {
        let bank = g.side * p.bank_limit;
        let c = plan_after(bank);
        if c.as_ref()
            .is_some_and(|c| c.on_map && c.spare >= want && c.spare <= plan.spare + 1.0)
        {
            return bank;
        }
        held = Some((bank, c));
    }
    let mut best: Option<(f32, Candidate)> = None;
    for bank in [follow, p.bank_limit, -p.bank_limit] {
        let next = match held.take() {
            Some((b, c)) if b == bank => c,
            other => {
                held = other;
                plan_after(bank)
            }
        };
        let Some(c) = next else {
            continue;
        };
        let better = best.as_ref().is_none_or(|(_, b)| {
            if c.on_map != b.on_map {
                return c.on_map;
            }
            let (ok, okb) = (c.spare >= want, b.spare >= want);
            if ok != okb {
                return ok;
            }
            (c.spare - target).abs() < (b.spare - target).abs()
        });
        if better {
            best = Some((bank, c));
        }
    }
    let Some((bank, _)) = best else {
        return follow;
    };
    if bank == follow {
        g.mode = PathMode::Approach;
    } else {
        g.mode = PathMode::Burn;
        g.side = bank.signum();
    }
    bank
}

/// Spare height above the margin that path guidance leaves to the final, m.
const BAND: f32 = 10.0;

/// The path to fly from state `s`: of the ladder of finals (at the guidance radius from
/// [`ScriptedConfig::path_final_m`] to the room, then at full bank with a 60 m final as a
/// fallback), the one whose spare height is closest to the margin; the final being flown
/// is kept while its spare height stays in the band.
fn best_plan(
    s: &GliderState,
    g: &PathGuide,
    p: &GlideParams,
    cfg: &ScriptedConfig,
) -> Option<Candidate> {
    let u = g.course;
    let pos = s.pos.truncate();
    let z = s.pos.z;
    let theta = s.heading();
    let ts = turn_sink_factor(p);
    let f_min = cfg.path_final_m;
    let room = g.room_m.max(f_min);
    let want = cfg.path_margin_m;
    // Staying on the map is checked only for the candidates that could be flown, best first.
    let eval = |f: f32, rho: f32, word: Option<PathType>| {
        air_path(theta, g.threshold - pos, u, p, rho, f, word).map(|a| Candidate {
            fallback: rho < cfg.path_radius_factor * p.min_turn_radius(),
            f,
            rho,
            spare: z - a.height(p.sink_rate, ts),
            on_map: true,
            a,
        })
    };
    let first_on_map = |mut cands: Vec<Candidate>| -> Result<Candidate, Vec<Candidate>> {
        cands.sort_by(|a, b| {
            if a.better_than(b, want) {
                std::cmp::Ordering::Less
            } else if b.better_than(a, want) {
                std::cmp::Ordering::Greater
            } else {
                std::cmp::Ordering::Equal
            }
        });
        match cands
            .iter()
            .position(|c| on_map(&c.a.path, pos, p, g.extent, cfg.path_edge_m))
        {
            Some(i) => Ok(cands.swap_remove(i)),
            None => Err(cands),
        }
    };
    let rho = cfg.path_radius_factor * p.min_turn_radius();
    if g.final_m >= f_min.min(60.0)
        && g.final_m <= room
        && g.rho_m >= p.min_turn_radius()
        && let Some(c) = eval(g.final_m, g.rho_m, None)
        && (0.5 * want..=want + BAND).contains(&c.spare)
        && on_map(&c.a.path, pos, p, g.extent, cfg.path_edge_m)
    {
        return Some(c);
    }
    let mut f = f_min;
    let mut ladder = Vec::with_capacity(10);
    loop {
        ladder.push((f, rho));
        if f >= room {
            break;
        }
        f = (f * 1.5).min(room);
    }
    ladder.push((f_min.min(60.0), p.min_turn_radius()));
    let shortest: Vec<Candidate> = ladder
        .iter()
        .filter_map(|&(f, r)| eval(f, r, None))
        .collect();
    let off = match first_on_map(shortest) {
        Ok(c) => return Some(c),
        Err(off) => off,
    };
    // When every shortest path leaves the map, the other words may not (turning the other
    // way round, at the cost of height).
    let words: Vec<Candidate> = ladder
        .iter()
        .flat_map(|&(f, r)| PathType::ALL.map(|w| eval(f, r, Some(w))))
        .flatten()
        .collect();
    match first_on_map(words) {
        Ok(c) => Some(c),
        Err(_) => off.into_iter().next().map(|mut c| {
            c.on_map = false;
            c
        }),
    }
}

/// The bank that flies a path with the kernel's steps: each step moves along the heading it
/// starts with and turns at its end, so the heading should follow the path's chords. The
/// turn commanded is the path's turn between half a step and one and a half steps ahead
/// (exact on a circle; on a straight it starts the next arc half a step early, which a
/// full-bank path needs, since a late turn cannot be made up).
fn first_bank(c: &Candidate, p: &GlideParams, dt: f32) -> f32 {
    let step = p.airspeed * dt;
    let angle = path_angle(c, 1.5 * step) - path_angle(c, 0.5 * step);
    (angle / (p.c_phi * dt)).clamp(-p.bank_limit, p.bank_limit)
}

/// The signed turn of a candidate's path over its first `upto` metres.
fn path_angle(c: &Candidate, upto: f32) -> f32 {
    let mut left = upto;
    let mut angle = 0.0;
    let path = &c.a.path;
    for (i, seg) in path.path_type.to_segment_types().iter().enumerate() {
        let d = (path.param[i] * c.rho).min(left);
        angle += match seg {
            SegmentType::L => d / c.rho,
            SegmentType::R => -d / c.rho,
            SegmentType::S => 0.0,
        };
        left -= d;
        if left <= 0.0 {
            break;
        }
    }
    angle
}

/// One planned path to the final's gate.
struct Candidate {
    /// The full-bank fallback, with no bank left for corrections.
    fallback: bool,
    f: f32,
    rho: f32,
    spare: f32,
    /// Stays on the map; set only once checked (candidates are ranked before the check).
    on_map: bool,
    a: crate::sites::reach::AirPath,
}

impl Candidate {
    /// Flown at the guidance radius (not the full-bank fallback) with no height short.
    fn robust(&self) -> bool {
        !self.fallback && self.spare >= 0.0
    }

    /// On the map first; then a path with room to correct (the guidance radius and no
    /// height short); then the spare height closest to `want`, or of those short of it the
    /// least short.
    fn better_than(&self, b: &Candidate, want: f32) -> bool {
        if self.on_map != b.on_map {
            return self.on_map;
        }
        let (r, rb) = (self.robust(), b.robust());
        if r != rb {
            return r;
        }
        let (e, eb) = (self.spare - want, b.spare - want);
        if e < 0.0 && eb < 0.0 {
            e > eb
        } else {
            e.abs() < eb.abs()
        }
    }
}

/// Whether the ground track of the air-mass `path` from `pos` (drifting with the wind)
/// stays `edge` m inside a map of side `extent`, sampled every 50 m.
fn on_map(
    path: &dubins_paths::f32::DubinsPath,
    pos: Vec2,
    p: &GlideParams,
    extent: f32,
    edge: f32,
) -> bool {
    let len = path.length();
    let mut t = 0.0;
    while t < len {
        let q = path.sample(t);
        if !inside(
            pos + Vec2::new(q.x(), q.y()) + p.wind * (t / p.airspeed),
            extent,
            edge,
        ) {
            return false;
        }
        t += 50.0;
    }
    true
}

/// Whether `q` lies more than `edge` m inside a square map of side `extent`.
fn inside(q: Vec2, extent: f32, edge: f32) -> bool {
    q.x > edge && q.y > edge && q.x < extent - edge && q.y < extent - edge
}

/// The final: track the centreline over the ground, land long on the strip's slack, burn the
/// rest with S-turns.
#[allow(clippy::too_many_arguments)]
fn final_bank(
    s: &GliderState,
    g: &mut PathGuide,
    p: &GlideParams,
    cfg: &ScriptedConfig,
    to_go: f32,
    xt: f32,
    vg: f32,
    dt: f32,
) -> f32 {
    let u = g.course;
    let roll = roll_m(vg, p, g.friction);
    let slack = 0.5 * (g.length_m - roll).max(0.0);
    let z = s.pos.z;
    let excess = z - to_go.max(0.0) * p.sink_rate / vg;
    // Land long by what the slack takes of the excess.
    let long = ((excess - 2.0) * vg / p.sink_rate).clamp(0.0, slack);
    let aim_to_go = to_go + long;
    let left = z - aim_to_go.max(0.0) * p.sink_rate / vg;
    let mut off = (-xt / 100.0).atan().clamp(-0.9, 0.9);
    if left > 4.0 && to_go > 300.0 {
        if xt * g.side > cfg.weave_m {
            g.side = -g.side;
        }
        let avail = z * vg / p.sink_rate;
        let c = (aim_to_go / avail.max(1.0)).clamp(cfg.max_offset_deg.to_radians().cos(), 1.0);
        off += g.side * c.acos();
    }
    // The roll runs along the heading of the touchdown step: align it just before.
    if z <= 2.0 * p.sink_rate * dt {
        return steer(s.heading(), u.y.atan2(u.x), dt, p);
    }
    let d = Vec2::from_angle(off).rotate(u);
    steer(s.heading(), d.y.atan2(d.x), cfg.steer_tau_s, p)
}
