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
//! spare height is flown; on a strip too short to carry that spare (landing long on half its
//! slack takes less), closest to what that takes ([`want_m`]). The final being flown is kept
//! while its spare height stays in a 10 m band above the margin, so the gate does not jump
//! about.
//!
//! **Aim points.** On a landing site's strip ([`PathGuide::aim_beyond`]), an aircraft
//! already past the threshold may touch down further on, at
//! half or all of what the final's long landing takes (half the strip's slack), which saves
//! part of the turn back, as the reach model's far touchdown point does.
//!
//! **Far too high.** More than an orbit's excess (about 230 m here) is orbited away at full
//! bank first, on the side whose circle stays on the map, down to half an orbit's excess.
//!
//! **Too high, or no path with room to correct.** A search over the manoeuvres flown before
//! a path: a constant bank (level, half or full, either way) held for 1 to 64 steps, flown
//! with the kernel itself and kept on the map. After each (at 18 lengths) the best path is
//! planned, and the manoeuvre whose path is on the map, robust (the guidance radius, no
//! height short), not short of the margin and closest to the band's middle wins; following
//! the path at once is its first option, and the manoeuvre being flown stays on offer (so a
//! plan made a step ago is not lost between two lengths). A manoeuvre that still leads to
//! its planned path is flown on without a new search, and a search that found nothing but an
//! unrobust path waits a few steps before the next. Turning away or holding a course
//! lengthens the path continuously, so excess height is burnt where it arises, and a path
//! at full bank, which a 1 s kernel step cannot hold (each step moves along its old
//! heading), is left for one with room to correct. On `anywhere.ron` most of the scripted
//! controller's failures were such paths lost a step later to a whole extra orbit.
//!
//! **A step ahead.** A path is followed only if the path planned a kernel step later (the
//! bank it commands, flown with the kernel) has lost no more than [`LOOKAHEAD_LOSS`] of its
//! spare height. Close to the gate a step off the path can wrap one of its arcs round, and the
//! next plan then needs a whole orbit more, which a low aircraft does not have; when that is
//! ahead, following the path is judged by the plan a step later and the manoeuvre search
//! looks for a bank that keeps a path.
//!
//! **The final** is joined from the path, or from anywhere within [`CAPTURE_M`] of the aim
//! point lined up with the course (40 m, 15°) where the straight glide reaches it with spare
//! height in the band, so a path that would be lost on short final is not flown. It is
//! flown as the reach model flies it: on the course in the air mass,
//! drifting across the centreline by the crosswind and meeting it at the threshold. The roll
//! then starts along the strip. A little excess is taken by landing long on half the strip's
//! slack; the rest is burnt with S-turns that stop 300 m short of the threshold.
//!
//! **Lost.** A path more than [`LOST_M`] short is lost: the controller tries the other
//! strips of the site's field ([`other_strip`]), then lands ahead in the field
//! ([`super::ahead`]).
//!
//! What it leaves out: obstacles and water along the way (the catalogue clears only each
//! strip's approach; landing ahead sees them, once the path is lost or on the final). On `anywhere.ron`'s
//! 2 000-start copy, landing ahead took the paths lost near the strip (an aircraft beside or
//! past it, too high to land straight on and too low for the loop round) from the first of
//! its failures to a few; what is left is mostly landings outside the field and trees and
//! water on the way.

use super::{ScriptedConfig, steer, wrap};
use crate::aircraft::dynamics::{GlideParams, GliderState, Phase, step};
use crate::sites::reach::{air_path, inside, roll_m, track_on_map, turn_sink_factor};
use dubins_paths::PathType;
use dubins_paths::SegmentType;
use glam::Vec2;

/// What path guidance is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PathMode {
    /// Flying the Dubins path to the final's gate.
    #[default]
    Approach,
    /// Flying a manoeuvre before the path, to burn excess height or find a path with room
    /// to correct.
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
    /// How far beyond the threshold that path touches down, m.
    pub aim_m: f32,
    /// Whether aim points beyond the threshold may be taken (a landing site's strip; not
    /// the approach plan's, whose touchdown is placed to stop at the goal).
    pub aim_beyond: bool,
    /// The manoeuvre being flown before the path, if any.
    pub commit: Option<Prefix>,
    /// Steps left before the manoeuvre search runs again, after one that found nothing
    /// better than an unrobust path.
    pub idle: u32,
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
            aim_m: 0.0,
            aim_beyond: false,
            commit: None,
            idle: 0,
        }
    }

    /// The same strip with none of the guide's flight state, on side `side`: what
    /// [`PathGuide::new`] gives at spawn.
    pub fn afresh(&self, side: f32) -> Self {
        PathGuide {
            aim_beyond: self.aim_beyond,
            ..PathGuide::new(
                self.threshold,
                self.course,
                self.length_m,
                self.room_m,
                self.friction,
                side,
                self.extent,
            )
        }
    }

    /// The ground speed along the course in `p`'s wind (at least 1 m/s), m/s.
    fn ground_speed(&self, p: &GlideParams) -> f32 {
        (p.airspeed + p.wind.dot(self.course)).max(1.0)
    }

    /// What the final's long landing may take at ground speed `vg`: half the strip's length
    /// beyond the roll, m.
    fn slack_m(&self, vg: f32, p: &GlideParams) -> f32 {
        0.5 * (self.length_m - roll_m(vg, p, self.friction)).max(0.0)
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
    // Distance still to go to the aim point of the path being flown.
    let to_aim = to_go + g.aim_m;
    let vg = g.ground_speed(p);
    // The final is flown as the reach model flies it, on the course in the air mass: it
    // drifts across the centreline by the crosswind and meets it at the threshold. `xt` is
    // the offset from that drifting line.
    let xt = rel.dot(n) + p.wind.dot(n) * (to_aim.max(0.0) / vg);
    let track_err = wrap(theta - u.y.atan2(u.x));

    // The final starts from the path itself, not from a manoeuvre before it (whose planned
    // spare height is that left after the manoeuvre).
    let want = want_m(g, p, cfg);
    let straight_in = s.pos.z - to_aim * p.sink_rate / vg;
    let on_path = g.commit.is_none()
        && to_aim <= g.final_m + 150.0
        && g.spare_m <= want + BAND
        // The path being flown is the straight-in itself, not a loop back to it.
        && straight_in <= g.spare_m + 30.0;
    let captured = to_aim <= CAPTURE_M && (0.0..=want + BAND).contains(&straight_in);
    if g.mode != PathMode::Final
        && to_aim > 0.0
        && xt.abs() < 40.0
        && track_err.abs() < 15f32.to_radians()
        && (on_path || captured)
    {
        g.mode = PathMode::Final;
    } else if g.mode == PathMode::Final && (xt.abs() > 250.0 || track_err.abs() > 2.0) {
        g.mode = PathMode::Approach;
    }

    if g.mode == PathMode::Final {
        return final_bank(s, g, p, cfg, to_go, xt, vg, dt);
    }

    let Some(plan) = best_plan(s, g, p, cfg) else {
        // No path (a degenerate radius): keep the wings level.
        return 0.0;
    };
    // In the band with a path that leaves bank for corrections: follow it.
    // The path must still be there a step later: a kernel step off the path can cost a
    // whole orbit where one of its arcs wraps round ([`LOOKAHEAD_LOSS`]). `lost` is what
    // following it leaves a step later when that is worse; the search then looks for a bank
    // that keeps it.
    let bank = first_bank(&plan, p, dt);
    let lost = match after(s, bank, 1, g, p, cfg, dt) {
        Some(c) if c.on_map == plan.on_map && c.spare >= plan.spare - LOOKAHEAD_LOSS => None,
        next => Some(next.unwrap_or(Candidate {
            on_map: false,
            ..plan
        })),
    };
    if plan.spare <= want + BAND && plan.robust() && plan.on_map && lost.is_none() {
        return take(g, &plan, PathMode::Approach, None, bank);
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
        let side = g.side;
        return take(g, &plan, PathMode::Orbit, None, side * p.bank_limit);
    }
    // Too high, or no path with room to correct: search the manoeuvres that come before a
    // path (a constant bank held for a number of steps, flown with the kernel itself), and
    // take the one after which the best path is on the map, robust and closest to the
    // band's middle. Following the path now is the search's first option. The search costs
    // about 50 path plans, so it is skipped where it would find what it found a step ago:
    // for SEARCH_IDLE steps after one that found nothing better than an unrobust path to
    // follow (such states seldom change in a step), and while a manoeuvre being flown
    // still leads to the path planned with it (on the map, robust, its spare height within
    // a metre of the plan's; one plan checks that).
    if g.commit.is_none() && g.idle > 0 && lost.is_none() {
        g.idle -= 1;
        return take(g, &plan, PathMode::Approach, None, bank);
    }
    let commit = g.commit.take();
    if let Some(c) = commit
        && c.steps > 1
        && let Some(cc) = after(s, c.bank, c.steps - 1, g, p, cfg, dt)
        && cc.on_map
        && cc.robust()
        && (cc.spare - g.spare_m).abs() < 1.0
    {
        let rest = Prefix {
            bank: c.bank,
            steps: c.steps - 1,
        };
        return take(g, &cc, PathMode::Burn, Some(rest), c.bank);
    }
    // Following the path is judged by what it leaves a step later when that was found
    // worse.
    let mut best = (Prefix::FOLLOW, lost.unwrap_or(plan));
    for frac in PREFIX_BANKS {
        let bank = frac * p.bank_limit;
        let mut st = *s;
        for k in 1..=PREFIX_STEPS {
            st = step(&st, bank, p, 1.0, dt);
            if !manoeuvre_goes_on(&st, g, cfg) {
                break;
            }
            let committed = commit.is_some_and(|c: Prefix| c.bank == bank && c.steps == k + 1);
            if !committed && !PREFIX_CHECKS.contains(&k) {
                continue;
            }
            let Some(c) = best_plan(&st, g, p, cfg) else {
                continue;
            };
            if c.ranks_above(&best.1, want) {
                best = (Prefix { bank, steps: k }, c);
            }
        }
    }
    let (prefix, c) = best;
    if prefix == Prefix::FOLLOW {
        if !plan.robust() {
            g.idle = SEARCH_IDLE;
        }
        return take(g, &plan, PathMode::Approach, None, bank);
    }
    take(g, &c, PathMode::Burn, Some(prefix), prefix.bank)
}

/// Spare height below which the path to the strip being flown counts as lost, m.
pub const LOST_M: f32 = -20.0;

/// Another strip when the path to the one being flown is lost: its best path short of the
/// margin by more than [`LOST_M`] (an aircraft beside or past the strip, too high to land
/// straight in and too low for the loop round), not on the final. Of `strips` (the other
/// strips of the same field, from the site catalogue), the one whose best path is on the
/// map and reaches it (a path with room to correct first, then the most spare height), as
/// a fresh guide; `None` when none reaches it, and the aircraft flies on as before. A pilot
/// whose approach is lost picks another landing direction in the same field.
pub fn other_strip<'a>(
    s: &GliderState,
    g: &PathGuide,
    strips: impl Iterator<Item = &'a crate::sites::Site>,
    p: &GlideParams,
    cfg: &ScriptedConfig,
) -> Option<PathGuide> {
    if g.mode == PathMode::Final || g.commit.is_some() || g.spare_m >= LOST_M {
        return None;
    }
    let mut best: Option<((bool, f32), PathGuide)> = None;
    for st in strips {
        let base = PathGuide::new(
            st.threshold(),
            st.dir(),
            st.length_m,
            st.final_room_m,
            st.kind.roll_friction(),
            g.side,
            g.extent,
        );
        // Touching down further along the strip, with the roll still on it.
        let roll = roll_m(base.ground_speed(p), p, base.friction);
        let room = base.length_m - roll - ROLL_SPARE_M;
        for frac in TOUCHDOWN_FRACTIONS {
            let d = frac * room;
            if frac > 0.0 && d < 20.0 {
                break;
            }
            let ng = PathGuide {
                threshold: base.threshold + base.course * d,
                length_m: base.length_m - d,
                room_m: base.room_m + d,
                ..base
            };
            if ng.threshold == g.threshold && ng.course == g.course {
                continue;
            }
            let Some(c) = best_plan(s, &ng, p, cfg) else {
                continue;
            };
            if !c.on_map || c.spare < 0.0 {
                continue;
            }
            let key = (c.robust(), c.spare);
            if best
                .as_ref()
                .is_none_or(|(k, _)| (key.0 && !k.0) || (key.0 == k.0 && key.1 > k.1))
            {
                best = Some((key, ng));
            }
        }
    }
    best.map(|b| b.1)
}

/// Where along a strip a lost aircraft may touch down, as fractions of the length the roll
/// leaves ([`other_strip`]).
const TOUCHDOWN_FRACTIONS: [f32; 4] = [0.0, 0.25, 0.5, 0.75];

/// Length kept beyond the roll when touching down further along a strip, m.
const ROLL_SPARE_M: f32 = 30.0;

/// The best path after holding `bank` for `steps` steps from `s` (flown with the kernel);
/// `None` when the manoeuvre leaves the air, the map or the margin first, or has no path.
fn after(
    s: &GliderState,
    bank: f32,
    steps: u32,
    g: &PathGuide,
    p: &GlideParams,
    cfg: &ScriptedConfig,
    dt: f32,
) -> Option<Candidate> {
    let mut st = *s;
    for _ in 0..steps {
        st = step(&st, bank, p, 1.0, dt);
        if !manoeuvre_goes_on(&st, g, cfg) {
            return None;
        }
    }
    best_plan(&st, g, p, cfg)
}

/// Whether a manoeuvre may go on from `st`: still flying, inside the map's margin and above
/// the height margin.
fn manoeuvre_goes_on(st: &GliderState, g: &PathGuide, cfg: &ScriptedConfig) -> bool {
    st.phase == Phase::Flying
        && inside(st.pos.truncate(), g.extent, cfg.path_edge_m)
        && st.pos.z >= cfg.path_margin_m
}

/// Records the path `c` (planned after the manoeuvre `commit`, if any) in `g` and returns
/// `bank`.
fn take(
    g: &mut PathGuide,
    c: &Candidate,
    mode: PathMode,
    commit: Option<Prefix>,
    bank: f32,
) -> f32 {
    g.final_m = c.f;
    g.rho_m = c.rho;
    g.spare_m = c.spare;
    g.aim_m = c.d;
    g.mode = mode;
    g.commit = commit;
    bank
}

/// A manoeuvre flown before the path: `bank` held for `steps` steps (none: follow the path).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prefix {
    /// Bank held, rad.
    pub bank: f32,
    /// Steps it is held for, this one included.
    pub steps: u32,
}

impl Prefix {
    /// Following the path at once.
    const FOLLOW: Prefix = Prefix {
        bank: 0.0,
        steps: 0,
    };
}

/// The banks of the manoeuvres searched, as fractions of the bank limit.
const PREFIX_BANKS: [f32; 5] = [0.0, 1.0, -1.0, 0.5, -0.5];

/// The longest manoeuvre searched, steps (at full bank about one orbit).
const PREFIX_STEPS: u32 = 64;

/// The manoeuvre lengths whose paths are evaluated (and the one a manoeuvre being flown
/// has left, so a plan made a step ago stays on offer).
const PREFIX_CHECKS: [u32; 18] = [
    1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 18, 22, 27, 33, 40, 48, 56, 64,
];

/// Steps the manoeuvre search waits after one that found nothing better than an unrobust
/// path.
const SEARCH_IDLE: u32 = 3;

/// Spare height above the margin that path guidance leaves to the final, m.
const BAND: f32 = 10.0;

/// Spare height a path may lose over one step before path guidance looks for a bank that
/// keeps it, m.
const LOOKAHEAD_LOSS: f32 = 30.0;

/// How far out an aircraft lined up with the final joins it when a straight glide reaches
/// the aim point with spare height in the band, m.
const CAPTURE_M: f32 = 800.0;

/// The spare height path guidance plans to arrive with: [`ScriptedConfig::path_margin_m`],
/// or on a strip too short for it what landing long on half its slack takes. A final
/// shorter than the S-turns need can lose the spare only by landing long, and on
/// `anywhere.ron`'s short strips the full margin was carried off the strip's end (73 of the
/// scripted controller's failures on its 2 000 starts; 25 with this).
fn want_m(g: &PathGuide, p: &GlideParams, cfg: &ScriptedConfig) -> f32 {
    let vg = g.ground_speed(p);
    cfg.path_margin_m.min(g.slack_m(vg, p) * p.sink_rate / vg)
}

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
    let want = want_m(g, p, cfg);
    // Staying on the map is checked only for the candidates that could be flown, best first.
    let eval = |f: f32, rho: f32, word: Option<PathType>, d: f32| {
        air_path(theta, g.threshold + u * d - pos, u, p, rho, f, word).map(|a| Candidate {
            fallback: rho < cfg.path_radius_factor * p.min_turn_radius(),
            f,
            rho,
            d,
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
            .position(|c| track_on_map(&c.a, pos, p, g.extent, cfg.path_edge_m))
        {
            Some(i) => Ok(cands.swap_remove(i)),
            None => Err(cands),
        }
    };
    let rho = cfg.path_radius_factor * p.min_turn_radius();
    if g.final_m >= f_min.min(60.0)
        && g.final_m <= room
        && g.rho_m >= p.min_turn_radius()
        && let Some(c) = eval(g.final_m, g.rho_m, None, g.aim_m)
        && (0.5 * want..=want + BAND).contains(&c.spare)
        && track_on_map(&c.a, pos, p, g.extent, cfg.path_edge_m)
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
    // The aim points: the threshold, and for an aircraft past it (which saves the turn back
    // by touching down further on) the middle and the end of what the final's long landing
    // takes (half the strip's slack), as the reach model's far touchdown point does.
    let slack = g.slack_m(g.ground_speed(p), p);
    let past = (pos - g.threshold).dot(u) > -g.final_m.max(f_min);
    let aims: &[f32] = if g.aim_beyond && past && slack > 0.0 {
        &[0.0, 0.5, 1.0]
    } else {
        &[0.0]
    };
    let shortest: Vec<Candidate> = aims
        .iter()
        .flat_map(|&a| {
            ladder
                .iter()
                .filter_map(move |&(f, r)| eval(f, r, None, a * slack))
        })
        .collect();
    let off = match first_on_map(shortest) {
        Ok(c) => return Some(c),
        Err(off) => off,
    };
    // When every shortest path leaves the map, the other words may not (turning the other
    // way round, at the cost of height).
    let words: Vec<Candidate> = ladder
        .iter()
        .flat_map(|&(f, r)| PathType::ALL.map(|w| eval(f, r, Some(w), 0.0)))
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
#[derive(Clone, Copy)]
struct Candidate {
    /// The full-bank fallback, with no bank left for corrections.
    fallback: bool,
    f: f32,
    rho: f32,
    /// Aim point beyond the threshold, m.
    d: f32,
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

    /// Whether the path planned after one manoeuvre is better than `b`, planned after
    /// another: on the map, then robust, then not short of `want`, then the spare closest
    /// to the band's middle (ties keep `b`, the shorter manoeuvre).
    fn ranks_above(&self, b: &Candidate, want: f32) -> bool {
        let key = |c: &Candidate| (c.on_map, c.robust(), c.spare >= want);
        let (k, kb) = (key(self), key(b));
        if k != kb {
            return k > kb;
        }
        let target = want + 0.5 * BAND;
        if !k.2 {
            return self.spare > b.spare;
        }
        (self.spare - target).abs() + 0.5 < (b.spare - target).abs()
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
    let slack = g.slack_m(vg, p);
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
