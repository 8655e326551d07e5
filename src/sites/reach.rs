//! Reachability: can an aircraft in a given state still glide to a landing site?
//!
//! The glide is worked out in the air mass, where a steady wind vanishes and the ground (with
//! the site) drifts at −wind. The aircraft flies the shortest Dubins path (a
//! `dubins_paths::f32::DubinsPath`, found by [`super::dubins::shortest`]) at
//! [`ReachOptions::radius_factor`] × its full-bank turn radius to a gate
//! [`ReachOptions::final_m`] before a touchdown point, on the landing course, then the
//! straight final. The touchdown must happen at time `t` = air path / airspeed, and by then
//! the site has drifted by −wind × t; a fixed-point iteration on `t` finds the meeting (it
//! contracts by |wind| / airspeed per round). It starts from the straight line to the
//! drifting gate (a quadratic in `t`), jumps every second round to Aitken's extrapolation of
//! the last three times (Steffensen), and stops when the time moves by less than 0.25 s.
//! The height this costs is the sink × `t` (with a bank-dependent sink, the turns at the bank
//! limit sink faster). The touchdown point may lie anywhere from the strip's threshold to the
//! last point from which the ground roll in this wind (`(V + wind · course)² / 2a`) still
//! stops on the strip; the threshold is tried, and for an aircraft already past it that last
//! point too, and the better kept.
//!
//! Bounds keep it cheap, and none changes a verdict: the margin on the straight line at the
//! fastest ground speed is an upper bound of the true one, so a site short of the margin on it
//! is out of reach without a path (its margin is then that bound), the far touchdown point is
//! worked out only when its bound beats the threshold's margin, and a final of the too-high
//! test (below) only when its bound leaves the margin (a proptest holds these three to the
//! model without them). Beyond four radii only the CSC words are tried (a CCC word is never
//! shortest there: a proptest in `sites::dubins` checks it with the crate), and the CCC
//! words only when the best CSC word is longer than half a circle of the radius (a CCC
//! word's middle arc alone is that long).
//! What one aircraft's verdicts share (heading, radius, sink factor, the map) is worked out
//! once ([`Aircraft`], [`reach_from`]).
//!
//! **The map's edge.** On a known map ([`Aircraft::on_map`]; [`super::reach_all`] and
//! [`super::choose`] take it from the catalogue) the path's drifting ground track must keep
//! [`ReachOptions::edge_m`] inside the edge, sampled every 50 m ([`track_on_map`], the check
//! path guidance flies by). When the shortest path leaves the map, the other Dubins words
//! are tried, as path guidance does, and the best that stays on gives the margin; when none
//! does, the site is out of reach ([`Reach::off_map`]).
//!
//! **Too high.** A site is reachable when the height to spare is at least
//! [`ReachOptions::margin_m`], unless it is too high to lose: its excess is less than one
//! orbit at the path radius (which would burn it), more than S-turns on the way
//! ([`ReachOptions::weave_gain`] × the straight-line distance) and a long landing (half the
//! strip's slack, as far as path guidance lands long) can take, and no final of ¼, ½, ¾ or
//! all of the room the map leaves ([`Site::final_room_m`]) needs a height within that reach
//! either. Above that an aircraft can always orbit its excess away. Close to a site the
//! lengths of the paths a glider can fly to it have a gap: a turn radius of over 300 m
//! leaves no way between the straight-in (with what S-turns add) and a loop round, which
//! costs nearly an orbit. On `anywhere.ron` most of the scripted controller's failures were
//! such sites, chosen because the earlier test let S-turns take the whole straight-line
//! distance again and a long landing the whole slack.
//!
//! [`air_path`] is public: the scripted controller's path guidance
//! (`plugins/scripted/path.rs`) flies the very paths this model measures.
//!
//! What this leaves out, on purpose: obstacles along the way (the catalogue checks the
//! approach of each strip), and the controller's own flying (the test against the full
//! simulation in `tests/sites.rs` measures how far that matters).

use super::Site;
use super::dubins;
use crate::aircraft::dynamics::{GlideParams, GliderState, SinkModel};
use dubins_paths::f32::DubinsPath;
use dubins_paths::{PathType, SegmentType};
use glam::Vec2;
use serde::{Deserialize, Serialize};

/// How reachability is judged.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReachOptions {
    /// Height that must be left over at the site, m.
    pub margin_m: f32,
    /// Straight final flown on the landing course before touchdown, m (air distance).
    pub final_m: f32,
    /// Turn radius of the paths as a multiple of the full-bank radius (≥ 1).
    pub radius_factor: f32,
    /// How much longer than the straight line to a site S-turns on the way can make the
    /// path, as a fraction of that line, in the too-high test (module docs). The default 0.2
    /// is what arcs at the bank limit weaving ±60° across the track add (their length is
    /// α / sin α ≈ 1.21 × the track's); tighter weaves need room a short approach lacks.
    pub weave_gain: f32,
    /// Distance the path's ground track must keep from the map's edge, m, where the map is
    /// known (the scripted controller keeps its paths as far inside:
    /// `ScriptedConfig::path_edge_m`).
    pub edge_m: f32,
    /// Turn radius, as a multiple of the full-bank radius, of the paths by which
    /// `BestReachable` prefers its site: of the reachable sites, those still reachable at
    /// this radius (with bank left to correct a path, which a controller flying with one-second
    /// steps needs) are ranked first, and the others only when none is. Feasibility is still
    /// judged at [`Self::radius_factor`]. The default 1.1 is the scripted controller's path
    /// radius (`ScriptedConfig::path_radius_factor`); equal to `radius_factor`, the rank
    /// alone chooses.
    pub prefer_radius_factor: f32,
}

impl Default for ReachOptions {
    fn default() -> Self {
        ReachOptions {
            margin_m: 10.0,
            final_m: 60.0,
            radius_factor: 1.0,
            weave_gain: 0.2,
            edge_m: 60.0,
            prefer_radius_factor: 1.1,
        }
    }
}

impl ReachOptions {
    /// Checks the values; the error is `(field, message)`.
    #[allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)]
    pub fn validate(&self) -> Result<(), (String, String)> {
        if !self.margin_m.is_finite() {
            return Err((
                "margin_m".into(),
                "must be a finite number of metres".into(),
            ));
        }
        if !(self.final_m.is_finite() && self.final_m >= 0.0) {
            return Err(("final_m".into(), "must be a finite number ≥ 0".into()));
        }
        if !(self.radius_factor.is_finite() && self.radius_factor >= 1.0) {
            return Err(("radius_factor".into(), "must be a finite number ≥ 1".into()));
        }
        if !(self.prefer_radius_factor.is_finite()
            && self.prefer_radius_factor >= self.radius_factor)
        {
            return Err((
                "prefer_radius_factor".into(),
                "must be a finite number ≥ radius_factor".into(),
            ));
        }
        if !(self.weave_gain.is_finite() && self.weave_gain >= 0.0) {
            return Err(("weave_gain".into(), "must be a finite number ≥ 0".into()));
        }
        if !(self.edge_m.is_finite() && self.edge_m >= 0.0) {
            return Err((
                "edge_m".into(),
                "must be a finite number of metres ≥ 0".into(),
            ));
        }
        Ok(())
    }
}

/// The verdict for one (aircraft, site).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reach {
    /// Height to spare on arrival, m (negative: short by that much).
    pub margin_m: f32,
    /// `margin_m ≥ ReachOptions::margin_m`, on the map, and not too high (below).
    pub reachable: bool,
    /// Every path the model tries with the margin leaves the map (its edge less
    /// `ReachOptions::edge_m`): not reachable. A site short of the margin is not checked.
    pub off_map: bool,
    /// Too high to lose the excess: more height than the longest final the map leaves room
    /// for needs, yet less than one more orbit would burn.
    pub too_high: bool,
    /// The touchdown point that needs least height, m.
    pub touchdown: Vec2,
}

/// The air-mass path to touchdown at the ground point `x_rel` (relative to the aircraft) on
/// course `u` with a straight final of `f` m, from heading `theta` at radius `rho`: the
/// shortest Dubins path to the final's gate where the gate will be when the aircraft gets
/// there (the fixed point in the module docs).
#[derive(Clone, Copy, Debug)]
pub struct AirPath {
    /// The Dubins path to the gate, in the air mass, starting at the aircraft (origin).
    pub path: DubinsPath,
    /// Air-path time to touchdown (path and final), s.
    pub t: f32,
    /// The part of it spent turning, s.
    pub t_arc: f32,
    /// The gate, relative to the aircraft in the air mass (the path's end), m.
    pub gate: Vec2,
    /// The landing course there (the path's final heading).
    pub course: Vec2,
    /// The heading at the start, as a unit vector.
    pub heading: Vec2,
}

impl AirPath {
    /// Height this path costs with sink rate `sink` and the turn sink factor `turn_sink`.
    pub fn height(&self, sink: f32, turn_sink: f32) -> f32 {
        sink * (self.t + self.t_arc * (turn_sink - 1.0))
    }
}

/// Ground roll from a touchdown at ground speed `v_td` to rest on a surface of roll-friction
/// factor `friction`, m (0 for a touchdown at no speed).
pub fn roll_m(v_td: f32, p: &GlideParams, friction: f32) -> f32 {
    if v_td > 0.0 {
        v_td * v_td / (2.0 * (p.roll_decel * friction).max(1e-6))
    } else {
        0.0
    }
}

/// The sink factor at the bank limit (1 with a constant sink).
pub fn turn_sink_factor(p: &GlideParams) -> f32 {
    match p.sink_model {
        SinkModel::Constant => 1.0,
        SinkModel::LoadFactor => {
            let c = p.bank_limit.cos().max(1e-3);
            1.0 / (c * c.sqrt())
        }
    }
}

/// See [`AirPath`]: the path of one Dubins word (`Some`), or the shortest of all (`None`);
/// `None` when that word has no path (the shortest always exists for a valid radius), or
/// when the wind's drift does not settle: eight steps of the time iteration leave the path's
/// time more than 0.25 s from the one its gate was placed for.
pub fn air_path(
    theta: f32,
    x_rel: Vec2,
    u: Vec2,
    p: &GlideParams,
    rho: f32,
    f: f32,
    word: Option<PathType>,
) -> Option<AirPath> {
    air_path_from(theta, Vec2::from_angle(theta), x_rel, u, p, rho, f, word)
}

/// [`air_path`] with the heading's unit vector `h` worked out by the caller.
#[allow(clippy::too_many_arguments)]
fn air_path_from(
    theta: f32,
    h: Vec2,
    x_rel: Vec2,
    u: Vec2,
    p: &GlideParams,
    rho: f32,
    f: f32,
    word: Option<PathType>,
) -> Option<AirPath> {
    let v = p.airspeed;
    let calm = p.wind == Vec2::ZERO;
    // First guess: the straight line to the drifting gate, |x − u·f − w·t| + f = v·t (the
    // still-air straight line when that has no root).
    let mut t = (x_rel.length() + f) / v;
    if !calm {
        let a = x_rel - u * f;
        let qa = v * v - p.wind.length_squared();
        let qb = 2.0 * (a.dot(p.wind) - v * f);
        let qc = f * f - a.length_squared();
        let disc = qb * qb - 4.0 * qa * qc;
        if qa > 0.0 && disc >= 0.0 {
            let root = (-qb + disc.sqrt()) / (2.0 * qa);
            if root * v >= f {
                t = root;
            }
        }
    }
    // Steffensen: every second step jumps to the fixed point of the line through the last
    // three iterates (Aitken's extrapolation), which the contraction makes nearly linear.
    let mut prev: Option<f32> = None;
    for _ in 0..8 {
        // Gate in the air mass at the moment the final starts.
        let g = x_rel - p.wind * t - u * f;
        let words: &[PathType] = match &word {
            Some(w) => std::slice::from_ref(w),
            // Beyond four radii a CCC word is never the shortest.
            None if g.length() > 4.0 * rho => &PathType::CSC,
            None => &PathType::ALL,
        };
        let path = dubins::shortest(theta, h, g, u, rho, words)?;
        let len = path.length();
        let arcs = match path.path_type {
            PathType::LRL | PathType::RLR => len,
            _ => (path.param[0] + path.param[2]) * rho,
        };
        let t_new = (len + f) / v;
        let out = Some(AirPath {
            path,
            t: t_new,
            t_arc: arcs / v,
            gate: g,
            course: u,
            heading: h,
        });
        if calm || (t_new - t).abs() < 0.25 {
            return out;
        }
        t = match prev.take() {
            // t0, t and t_new are three iterates in a row.
            Some(t0) => {
                let (d1, d2) = (t - t0, t_new - t);
                let jump = t_new - d2 * d2 / (d2 - d1);
                if (d2 - d1).abs() > 1e-6 && jump.is_finite() && jump * v >= f {
                    jump
                } else {
                    t_new
                }
            }
            None => {
                prev = Some(t);
                t_new
            }
        };
    }
    // Not settled: the path found flies to where the gate was at another time than its
    // own, so its height says nothing (such paths called a low aircraft past the strip
    // 27 m to spare one step and -182 m the next, and path guidance followed them).
    // Sixteen or thirty-two steps settle none of them either.
    None
}

/// What the verdicts for one aircraft share, worked out once for all its sites.
#[derive(Clone, Copy, Debug)]
pub struct Aircraft {
    /// Ground position, m.
    pos: Vec2,
    /// Height, m.
    z: f32,
    /// Heading, rad, and its unit vector.
    theta: f32,
    h: Vec2,
    /// Path radius, m.
    rho: f32,
    /// The sink factor at the bank limit.
    turn_sink: f32,
    /// The fastest ground speed, m/s.
    fastest: f32,
    /// Side of the square map the paths must stay on, m (`None`: the edge is left out).
    extent: Option<f32>,
    /// Distance they keep from its edge, m.
    edge: f32,
}

impl Aircraft {
    /// The shared part for state `s` with glide `p` and options `o`.
    pub fn new(s: &GliderState, p: &GlideParams, o: &ReachOptions) -> Self {
        let h = s.dir.try_normalize().unwrap_or(Vec2::X);
        Aircraft {
            pos: s.pos.truncate(),
            z: s.pos.z,
            theta: s.heading(),
            h,
            rho: o.radius_factor * p.min_turn_radius(),
            turn_sink: turn_sink_factor(p),
            fastest: p.airspeed + p.wind.length(),
            extent: None,
            edge: o.edge_m,
        }
    }

    /// The same, on a square map of side `extent_m`: its paths must keep
    /// [`ReachOptions::edge_m`] inside the edge.
    pub fn on_map(mut self, extent_m: f32) -> Self {
        self.extent = Some(extent_m);
        self
    }
}

/// Whether the aircraft in state `s` can reach `site` (see the module docs). `None` when the
/// strip cannot hold the ground roll in this wind, or when no path to it has a drift that
/// settles ([`air_path`]); callers count the site as out of reach.
/// `extent_m` is the side of the square map the path must stay on (`None`: the edge is left
/// out).
pub fn reach_site(
    s: &GliderState,
    site: &Site,
    p: &GlideParams,
    friction: f32,
    o: &ReachOptions,
    extent_m: Option<f32>,
) -> Option<Reach> {
    let mut a = Aircraft::new(s, p, o);
    a.extent = extent_m;
    reach_from(&a, site, p, friction, o)
}

/// [`reach_site`] for an aircraft already prepared (many sites, one aircraft).
pub fn reach_from(
    a: &Aircraft,
    site: &Site,
    p: &GlideParams,
    friction: f32,
    o: &ReachOptions,
) -> Option<Reach> {
    reach_pruned(a, site, p, friction, o, true)
}

/// [`reach_from`], with the three bounds here that skip paths (`prune`: the straight-line
/// bound that puts a site out of reach, the far touchdown point's, the too-high test's
/// finals') or without them (what a test holds them to). The CCC words' skips in
/// [`air_path`] and [`super::dubins::shortest`] stay either way (their own tests hold them to
/// the crate's paths).
fn reach_pruned(
    a: &Aircraft,
    site: &Site,
    p: &GlideParams,
    friction: f32,
    o: &ReachOptions,
    prune: bool,
) -> Option<Reach> {
    let u = site.dir();
    let roll = roll_m(p.airspeed + p.wind.dot(u), p, friction);
    let slack = site.length_m - roll;
    if slack < 0.0 {
        return None;
    }
    let Aircraft {
        pos,
        z,
        theta,
        h,
        rho,
        turn_sink,
        fastest,
        extent,
        edge,
    } = *a;
    // A lower bound first: the ground distance at the fastest ground speed. A site short
    // by more than the margin on it is out of reach without a Dubins path (its margin is then
    // that bound: an upper bound of the true one).
    let x0 = site.threshold();
    let ahead = (pos - x0).dot(u);
    let reach_x = x0 + u * ahead.clamp(0.0, slack);
    let d = (reach_x - pos).length();
    let bound = z - p.sink_rate * d / fastest;
    if prune && bound < o.margin_m {
        return Some(Reach {
            margin_m: bound,
            reachable: false,
            off_map: false,
            too_high: false,
            touchdown: reach_x,
        });
    }
    // An upper bound of the margin of a touchdown at `x_rel` (relative to the aircraft)
    // after a final of `f`: the air path is at least the straight line to the gate, which
    // drifts by at most |wind| × t, and the turns only sink faster. A metre more covers the
    // wind iteration's tolerance (0.25 s).
    let margin_bound =
        |x_rel: Vec2, f: f32| z + 1.0 - p.sink_rate * ((x_rel - u * f).length() + f) / fastest;
    // The margin of the shortest path and whether it stays on the map; when it leaves it,
    // the best of the other words that does not (turning the other way round, at the cost
    // of height), as path guidance flies them. Only a margin the verdict can use (`useful`)
    // is checked against the edge; any other counts as on the map, unchecked.
    let path_margin = |x_rel: Vec2, f: f32, useful: &dyn Fn(f32) -> bool| -> Option<Margin> {
        let a = air_path_from(theta, h, x_rel, u, p, rho, f, None)?;
        let m = z - a.height(p.sink_rate, turn_sink);
        let Some(ext) = extent.filter(|_| useful(m)) else {
            return Some(Margin { m, on_map: true });
        };
        if track_on_map(&a, pos, p, ext, edge) {
            return Some(Margin { m, on_map: true });
        }
        // Every track's first sample is the aircraft itself: outside, no word stays on.
        if !inside(pos, ext, edge) {
            return Some(Margin { m, on_map: false });
        }
        let other = PathType::ALL
            .into_iter()
            .filter(|&w| w != a.path.path_type)
            .filter_map(|w| air_path_from(theta, h, x_rel, u, p, rho, f, Some(w)))
            .map(|b| (z - b.height(p.sink_rate, turn_sink), b))
            .filter(|(mb, b)| useful(*mb) && track_on_map(b, pos, p, ext, edge))
            .map(|(mb, _)| mb)
            .reduce(f32::max);
        Some(match other {
            Some(m) => Margin { m, on_map: true },
            None => Margin { m, on_map: false },
        })
    };
    let enough = |m: f32| m >= o.margin_m;
    // The threshold first; the far touchdown point can only help an aircraft already past
    // it, and only when its bound beats the threshold's margin (or the threshold's paths
    // leave the map).
    let at_threshold = path_margin(x0 - pos, o.final_m, &enough);
    let mut best = at_threshold.map(|m| (m, x0));
    if ahead > 0.0 && slack > 0.0 {
        let x = x0 + u * slack;
        let may_beat = |b: &Margin| !b.on_map || margin_bound(x - pos, o.final_m) > b.m;
        if (!prune || best.is_none_or(|(b, _)| may_beat(&b)))
            && let Some(m) = path_margin(x - pos, o.final_m, &enough)
            && best.is_none_or(|(b, _)| m.beats(&b))
        {
            best = Some((m, x));
        }
    }
    // No path whose drift settles, to either touchdown point: no verdict, as for a strip
    // too short (a margin would mislead the choice among unreachable sites).
    let (margin, touchdown) = best?;
    let mut r = Reach {
        margin_m: margin.m,
        reachable: margin.on_map && margin.m >= o.margin_m,
        off_map: !margin.on_map,
        too_high: false,
        touchdown,
    };
    // Too high: below one orbit's excess, some final of a few lengths up to the room the map
    // leaves must need between the height less the margin and that less what S-turns on the
    // way (`weave_gain` × the straight-line distance) and a long landing (half the strip's
    // slack, as far as path guidance lands long) can take. The shortest final at the
    // threshold is the path already worked out above, and a final whose bound leaves less
    // than the margin needs no path.
    let orbit = std::f32::consts::TAU * rho / p.airspeed * p.sink_rate * turn_sink;
    if r.reachable && r.margin_m < orbit {
        let x_rel = x0 - pos;
        let absorb = (o.weave_gain * x_rel.length() + 0.5 * slack) * p.sink_rate / p.airspeed;
        let room = site.final_room_m.max(o.final_m);
        let window = |m: f32| (0.0..=absorb).contains(&(m - o.margin_m));
        let spare_fits = |m: Margin| m.on_map && window(m.m);
        let fits = |f: f32| {
            if f == o.final_m {
                at_threshold.is_some_and(spare_fits)
            } else {
                (!prune || margin_bound(x_rel, f) >= o.margin_m)
                    && path_margin(x_rel, f, &enough).is_some_and(spare_fits)
            }
        };
        let finals = [o.final_m, 0.25 * room, 0.5 * room, 0.75 * room, room];
        if r.margin_m - o.margin_m > absorb && !finals.iter().any(|&f| fits(f)) {
            r.too_high = true;
            r.reachable = false;
        }
    }
    Some(r)
}

/// A path's height to spare and whether its track stays on the map.
#[derive(Clone, Copy)]
struct Margin {
    m: f32,
    on_map: bool,
}

impl Margin {
    /// On the map first, then more height to spare.
    fn beats(&self, b: &Margin) -> bool {
        if self.on_map != b.on_map {
            return self.on_map;
        }
        self.m > b.m
    }
}

/// Whether the ground track of the air-mass path `a` from `pos` (drifting with the wind)
/// stays `edge` m inside a square map of side `extent`, sampled every [`TRACK_STEP_M`] m of
/// path from its start. Bounds come first, and each accepts without sampling: every point
/// lies within the path's length (stretched by the drift) of `pos`; a CSC word lies in the
/// box of its two full circles, stretched by the whole drift; and each of the path's three
/// segments lies in its own box (an arc's box holds its ends and the points of its
/// circle that face along the axes within its sweep, a straight's its ends), stretched by
/// the drift over that segment's time. Only a segment whose box leaves the map is sampled:
/// a straight's samples lie on a line (drift and all), and the inside of the map is convex,
/// so its first and last samples decide; an arc's samples are walked by one rotation each.
/// The verdict is the samples' (a test holds it to sampling the whole path with
/// `dubins_paths`).
pub fn track_on_map(a: &AirPath, pos: Vec2, p: &GlideParams, extent: f32, edge: f32) -> bool {
    let path = &a.path;
    let len = path.length();
    if inside(
        pos,
        extent,
        edge + len * (1.0 + p.wind.length() / p.airspeed),
    ) {
        return true;
    }
    // A CSC word lies in the hull of its two full circles (centred a radius to the side of
    // the start and of the gate: no angle needed), stretched by the whole drift.
    let segs = path.path_type.to_segment_types();
    if segs[1] == SegmentType::S {
        let rho = path.rho;
        let c1 = turn_centre(segs[0], a.heading, rho);
        let c2 = a.gate + turn_centre(segs[2], a.course, rho);
        let drift = p.wind * (len / p.airspeed);
        let lo = pos + c1.min(c2) - Vec2::splat(rho) + drift.min(Vec2::ZERO);
        let hi = pos + c1.max(c2) + Vec2::splat(rho) + drift.max(Vec2::ZERO);
        if inside(lo, extent, edge) && inside(hi, extent, edge) {
            return true;
        }
    }
    segments_on_map(path, pos, p, extent, edge)
}

/// The spacing of [`track_on_map`]'s samples along the path, m.
pub const TRACK_STEP_M: f32 = 50.0;

/// The track of `path` from `pos`, drifting with the wind, sampled every [`TRACK_STEP_M`] m
/// with `dubins_paths`: whether every sample lies `edge` m inside the map. The reference
/// [`track_on_map`] is held to.
#[cfg(test)]
fn track_sampled(path: &DubinsPath, pos: Vec2, p: &GlideParams, extent: f32, edge: f32) -> bool {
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
        t += TRACK_STEP_M;
    }
    true
}

/// The segment walk of [`track_on_map`]: from the path's start, an arc turns the radius
/// vector by its sweep about its centre; each segment's box is checked, and a segment whose
/// box leaves the map has its own samples (the multiples of [`TRACK_STEP_M`] within its
/// stretch of the path) checked.
fn segments_on_map(path: &DubinsPath, pos: Vec2, p: &GlideParams, extent: f32, edge: f32) -> bool {
    let rho = path.rho;
    let len = path.length();
    let mut at = Vec2::new(path.qi.x(), path.qi.y());
    let mut h = Vec2::from_angle(path.qi.rot());
    let mut dist = 0.0;
    let drift_per_m = p.wind / p.airspeed;
    let on = |q: Vec2, t: f32| inside(pos + q + drift_per_m * t, extent, edge);
    for (i, seg) in path.path_type.to_segment_types().iter().enumerate() {
        let sweep = path.param[i];
        let l = sweep * rho;
        // This segment's stretch of the path and its samples, `first` + k × step < `end`.
        let end = if i == 2 { len } else { dist + l };
        let first = (dist / TRACK_STEP_M).ceil() * TRACK_STEP_M;
        let count = if first < end {
            ((end - first) / TRACK_STEP_M).ceil() as u32
        } else {
            0
        };
        let last = first + (count.max(1) - 1) as f32 * TRACK_STEP_M;
        let from = at;
        // The segment's box in the air mass, and for an arc its centre, start radius and turn.
        let (mut lo, mut hi, arc) = match seg {
            SegmentType::S => {
                at += h * l;
                (from.min(at), from.max(at), None)
            }
            SegmentType::L | SegmentType::R => {
                let left = *seg == SegmentType::L;
                let c = at + turn_centre(*seg, h, rho);
                let sign = if left { 1.0 } else { -1.0 };
                let turn = Vec2::from_angle(sign * sweep);
                let r0 = at - c;
                let r1 = turn.rotate(r0);
                at = c + r1;
                h = turn.rotate(h);
                let (mut lo, mut hi) = (from.min(at), from.max(at));
                // The arc runs counter-clockwise from `a0` to `a1` (a right turn is the
                // left turn from its end back to its start).
                let (a0, a1) = if left { (r0, r1) } else { (r1, r0) };
                let minor =
                    |a: Vec2, b: Vec2, e: Vec2| a.perp_dot(e) >= 0.0 && e.perp_dot(b) >= 0.0;
                for e in [Vec2::X, Vec2::Y, Vec2::NEG_X, Vec2::NEG_Y] {
                    let on_arc = if sweep <= std::f32::consts::PI {
                        minor(a0, a1, e)
                    } else {
                        !minor(a1, a0, e) || a1.perp_dot(e) == 0.0 || e.perp_dot(a0) == 0.0
                    };
                    if on_arc {
                        let q = c + rho * e;
                        lo = lo.min(q);
                        hi = hi.max(q);
                    }
                }
                (lo, hi, Some((c, r0, sign)))
            }
        };
        // Stretched by the drift over the segment's time.
        let (d0, d1) = (drift_per_m * dist, drift_per_m * (dist + l));
        lo = pos + lo + d0.min(d1);
        hi = pos + hi + d0.max(d1);
        if !(inside(lo, extent, edge) && inside(hi, extent, edge)) && count > 0 {
            let samples_on = match arc {
                // On a line: the first and last samples decide.
                None => on(from + h * (first - dist), first) && on(from + h * (last - dist), last),
                Some((c, r0, sign)) => {
                    let step = Vec2::from_angle(sign * TRACK_STEP_M / rho);
                    let mut r = Vec2::from_angle(sign * (first - dist) / rho).rotate(r0);
                    let mut t = first;
                    let mut all = true;
                    for _ in 0..count {
                        if !on(c + r, t) {
                            all = false;
                            break;
                        }
                        r = step.rotate(r);
                        t += TRACK_STEP_M;
                    }
                    all
                }
            };
            if !samples_on {
                return false;
            }
        }
        dist += l;
    }
    true
}

/// The centre of the turn `seg` (L or R) at radius `rho` entered on heading `h`, relative to
/// the point where it is entered.
fn turn_centre(seg: SegmentType, h: Vec2, rho: f32) -> Vec2 {
    if seg == SegmentType::L {
        rho * h.perp()
    } else {
        -rho * h.perp()
    }
}

/// Whether `q` lies more than `edge` m inside a square map of side `extent`.
pub fn inside(q: Vec2, extent: f32, edge: f32) -> bool {
    q.x > edge && q.y > edge && q.x < extent - edge && q.y < extent - edge
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]
        /// Every air path flies to where its gate will be when it gets there: the time its
        /// gate was placed for (read back from the gate's drift) is within the iteration's
        /// 0.25 s of the path's own. Strips close by, in winds up to 9 m/s, where the drift's
        /// iteration can cycle; a path that had not settled used to be returned anyway.
        #[test]
        fn every_air_path_meets_its_drifting_gate(
            theta in -3.2f32..3.2,
            gx in -800.0f32..800.0,
            gy in -800.0f32..800.0,
            course in -3.2f32..3.2,
            wind in 4.0f32..9.0,
            wdir in -3.2f32..3.2,
            f in 60.0f32..400.0,
        ) {
            let p = GlideParams { wind: Vec2::from_angle(wdir) * wind, ..Default::default() };
            let u = Vec2::from_angle(course);
            let x = Vec2::new(gx, gy);
            let rho = 1.1 * p.min_turn_radius();
            if let Some(a) = air_path(theta, x, u, &p, rho, f, None) {
                let t_gate = (x - u * f - a.gate).dot(p.wind) / p.wind.length_squared();
                prop_assert!((a.t - t_gate).abs() < 0.25 + 1e-3 * a.t, "{} s against {t_gate} s", a.t);
            } else {
                // No path only because the drift did not settle: in still air the shortest
                // word always exists.
                let calm = GlideParams::default();
                prop_assert!(air_path(theta, x, u, &calm, rho, f, None).is_some());
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3000))]
        /// The bounds that skip paths never change a verdict: without them ([`reach_pruned`]),
        /// the same sites are reachable, too high or off the map, with the same margin and
        /// touchdown, and a site the first bound puts out of reach has no more height to
        /// spare than that bound. Aircraft anywhere on a 4 096 m map at 30–700 m, strips of
        /// 200–900 m at any course up to 2.5 km away, in still air and in winds up to 12 m/s.
        #[test]
        fn the_bounds_that_skip_paths_never_change_a_verdict(
            x in 0.0f32..4096.0,
            y in 0.0f32..4096.0,
            z in 30.0f32..700.0,
            theta in -3.2f32..3.2,
            dx in -2500.0f32..2500.0,
            dy in -2500.0f32..2500.0,
            course in -3.2f32..3.2,
            length in 200.0f32..900.0,
            wind in 0.0f32..12.0,
            wdir in -3.2f32..3.2,
            calm in proptest::bool::weighted(0.2),
            lined in proptest::bool::weighted(0.5),
            along in -1500.0f32..900.0,
            lateral in -30.0f32..30.0,
            dh in -0.08f32..0.08,
        ) {
            let wind = if calm { Vec2::ZERO } else { Vec2::from_angle(wdir) * wind };
            let p = GlideParams { wind, ..Default::default() };
            let o = ReachOptions::default();
            let u = Vec2::from_angle(course);
            // Half the cases are lined up with the strip, low, before or past its threshold:
            // nearly straight paths, where the bounds are tight (the far touchdown point and
            // the too-high test's finals are skipped or not by a few metres).
            let (s, at) = if lined {
                let at = Vec2::new(x, y).clamp(Vec2::splat(1600.0), Vec2::splat(2496.0));
                let pos = at + u * along + u.perp() * lateral;
                let s = GliderState::new(pos.extend(20.0 + 0.33 * z), course + dh);
                (s, at)
            } else {
                let s = GliderState::new(glam::Vec3::new(x, y, z), theta);
                (s, Vec2::new(x + dx, y + dy).clamp(Vec2::splat(100.0), Vec2::splat(3996.0)))
            };
            let site = Site {
                field: 0,
                kind: crate::terrain::TerrainKind::Grass,
                touchdown: at.to_array(),
                course: u.to_array(),
                length_m: length,
                half_width_m: 60.0,
                final_room_m: 1500.0,
                quality: 1.0,
            };
            let a = Aircraft::new(&s, &p, &o).on_map(4096.0);
            let friction = site.kind.roll_friction();
            let fast = reach_pruned(&a, &site, &p, friction, &o, true);
            let full = reach_pruned(&a, &site, &p, friction, &o, false);
            let verdict = |r: &Option<Reach>| r.map(|r| (r.reachable, r.too_high, r.off_map));
            match (fast, full) {
                (Some(f), Some(g)) if verdict(&fast) == verdict(&full) => {
                    if f.reachable || f.too_high || f.off_map || f.margin_m == g.margin_m {
                        prop_assert_eq!(f.margin_m, g.margin_m);
                        prop_assert_eq!(f.touchdown, g.touchdown);
                    } else {
                        // Put out of reach by the first bound: its margin is that bound
                        // (to a millimetre: a straight-in path and the straight line round
                        // their kilometres apart by some 1e-5 m in f32).
                        prop_assert!(f.margin_m < o.margin_m);
                        prop_assert!(
                            g.margin_m <= f.margin_m + 1e-3,
                            "{} above its bound {}",
                            g.margin_m,
                            f.margin_m
                        );
                    }
                }
                // Out of reach by the first bound, where the full model finds no path whose
                // drift settles: out of reach both ways.
                (Some(f), None) => {
                    prop_assert!(f.margin_m < o.margin_m);
                    prop_assert!(!f.reachable && !f.too_high && !f.off_map);
                }
                _ => prop_assert_eq!(verdict(&fast), verdict(&full)),
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3000))]
        /// The segment walk gives the verdict of sampling the whole path with the crate:
        /// every word, calm and windy, starts anywhere on a 4 096 m map (the bounds, the
        /// straights' end samples and the arcs' rotations are all exercised).
        #[test]
        fn the_bounds_never_change_the_sampled_verdict(
            x in 0.0f32..4096.0,
            y in 0.0f32..4096.0,
            theta in -3.2f32..3.2,
            gx in -2500.0f32..2500.0,
            gy in -2500.0f32..2500.0,
            course in -3.2f32..3.2,
            wx in -9.0f32..9.0,
            wy in -9.0f32..9.0,
            word in 0usize..6,
        ) {
            let p = GlideParams { wind: Vec2::new(wx, wy), ..Default::default() };
            let u = Vec2::from_angle(course);
            let w = Some(PathType::ALL[word]);
            let rho = p.min_turn_radius();
            match air_path(theta, Vec2::new(gx, gy), u, &p, rho, 60.0, w) {
                Some(a) => {
                    let pos = Vec2::new(x, y);
                    let truth = track_sampled(&a.path, pos, &p, 4096.0, 60.0);
                    prop_assert_eq!(track_on_map(&a, pos, &p, 4096.0, 60.0), truth);
                }
                // LSL and RSR always have a path in still air (the others need room between
                // the circles); in a wind only a drift that does not settle takes it away.
                None => {
                    let calm = GlideParams::default();
                    let still = air_path(theta, Vec2::new(gx, gy), u, &calm, rho, 60.0, w);
                    prop_assert!(
                        !matches!(PathType::ALL[word], PathType::LSL | PathType::RSR)
                            || (p.wind != Vec2::ZERO && still.is_some())
                    );
                }
            }
        }
    }
}
