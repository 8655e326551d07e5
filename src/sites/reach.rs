//! Reachability: can an aircraft in a given state still glide to a landing site?
//!
//! The glide is worked out in the air mass, where a steady wind vanishes and the ground (with
//! the site) drifts at −wind. The aircraft flies the shortest Dubins path (from the
//! `dubins_paths` crate) at [`ReachOptions::radius_factor`] × its full-bank turn radius to a
//! gate [`ReachOptions::final_m`] before a touchdown point, on the landing course, then the
//! straight final. The touchdown must happen at time `t` = air path / airspeed, and by then
//! the site has drifted by −wind × t; a fixed-point iteration on `t` finds the meeting (it
//! contracts by |wind| / airspeed per round). The height this costs is the sink × `t` (with a
//! bank-dependent sink, the turns at the bank limit sink faster). The touchdown point may lie
//! anywhere from the strip's threshold to the last point from which the ground roll in this
//! wind (`(V + wind · course)² / 2a`) still stops on the strip; the threshold is tried, and
//! for an aircraft already past it that last point too, and the better kept. Two shortcuts
//! keep it cheap: a site short of height even along the straight line at the fastest ground
//! speed is out of reach without a path (its margin is then that bound); and beyond four
//! radii only the CSC words are tried (a CCC word is never shortest there). The wind's
//! fixed-point iteration stops when the time moves by less than 0.25 s. A site is reachable when the height to spare is
//! at least [`ReachOptions::margin_m`], unless it is too high to lose: its excess is less than
//! one orbit at the path radius (which would burn it), more than S-turns on the way (about the
//! straight-line distance again) and a long landing (the strip's slack) can take, and no
//! final of ¼, ½, ¾ or all of the room the map leaves ([`Site::final_room_m`]) needs a height
//! within that reach either. Above that an aircraft can always orbit its excess away.
//!
//! [`air_path`] is public: the scripted controller's path guidance
//! (`plugins/scripted/path.rs`) flies the very paths this model measures.
//!
//! What this leaves out, on purpose: obstacles and the map's edge along the way (the
//! catalogue checks the approach of each strip), and the controller's own flying (the test
//! against the full simulation in `tests/sites.rs` measures how far that matters).

use super::Site;
use crate::aircraft::dynamics::{GlideParams, GliderState, SinkModel};
use dubins_paths::PathType;
use dubins_paths::f32::{DubinsPath, PosRot};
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
}

impl Default for ReachOptions {
    fn default() -> Self {
        ReachOptions {
            margin_m: 10.0,
            final_m: 60.0,
            radius_factor: 1.0,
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
        Ok(())
    }
}

/// The verdict for one (aircraft, site).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reach {
    /// Height to spare on arrival, m (negative: short by that much).
    pub margin_m: f32,
    /// `margin_m ≥ ReachOptions::margin_m`, and not too high (below).
    pub reachable: bool,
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
/// `None` when that word has no path (the shortest always exists for a valid radius).
pub fn air_path(
    theta: f32,
    x_rel: Vec2,
    u: Vec2,
    p: &GlideParams,
    rho: f32,
    f: f32,
    word: Option<PathType>,
) -> Option<AirPath> {
    let v = p.airspeed;
    let course = u.y.atan2(u.x);
    let q0 = PosRot::from_floats(0.0, 0.0, theta);
    let calm = p.wind == Vec2::ZERO;
    // First guess: the straight line in still air.
    let mut t = (x_rel.length() + f) / v;
    let mut out = None;
    for _ in 0..8 {
        // Gate in the air mass at the moment the final starts.
        let g = x_rel - p.wind * t - u * f;
        let q1 = PosRot::from_floats(g.x, g.y, course);
        let path = match word {
            Some(w) => DubinsPath::new(q0, q1, rho, w).ok()?,
            // Beyond four radii a CCC word is never the shortest.
            None if g.length() > 4.0 * rho => {
                DubinsPath::shortest_in(q0, q1, rho, &PathType::CSC).ok()?
            }
            None => DubinsPath::shortest_in(q0, q1, rho, &PathType::ALL).ok()?,
        };
        let len = path.length();
        let arcs = match path.path_type {
            PathType::LRL | PathType::RLR => len,
            _ => (path.param[0] + path.param[2]) * rho,
        };
        let t_new = (len + f) / v;
        out = Some(AirPath {
            path,
            t: t_new,
            t_arc: arcs / v,
        });
        let done = calm || (t_new - t).abs() < 0.25;
        t = t_new;
        if done {
            break;
        }
    }
    out
}

/// Whether the aircraft in state `s` can reach `site` (see the module docs). `None` when the
/// strip cannot hold the ground roll in this wind.
pub fn reach_site(
    s: &GliderState,
    site: &Site,
    p: &GlideParams,
    friction: f32,
    o: &ReachOptions,
) -> Option<Reach> {
    let u = site.dir();
    let roll = roll_m(p.airspeed + p.wind.dot(u), p, friction);
    let slack = site.length_m - roll;
    if slack < 0.0 {
        return None;
    }
    let rho = o.radius_factor * p.min_turn_radius();
    let pos = s.pos.truncate();
    let theta = s.heading();
    let turn_sink = turn_sink_factor(p);
    // A lower bound first: the ground distance at the fastest ground speed. A site short
    // by more than the margin on it is out of reach without a Dubins path (its margin is then
    // that bound: an upper bound of the true one).
    let x0 = site.threshold();
    let ahead = (pos - x0).dot(u);
    let reach_x = x0 + u * ahead.clamp(0.0, slack);
    let d = (reach_x - pos).length();
    let bound = s.pos.z - p.sink_rate * d / (p.airspeed + p.wind.length());
    if bound < o.margin_m {
        return Some(Reach {
            margin_m: bound,
            reachable: false,
            too_high: false,
            touchdown: reach_x,
        });
    }
    let mut best: Option<Reach> = None;
    // The far touchdown point can only help an aircraft already past the threshold.
    let offsets: &[f32] = if ahead > 0.0 && slack > 0.0 {
        &[0.0, slack]
    } else {
        &[0.0]
    };
    for &offset in offsets {
        let x = x0 + u * offset;
        let Some(a) = air_path(theta, x - pos, u, p, rho, o.final_m, None) else {
            continue;
        };
        let margin = s.pos.z - a.height(p.sink_rate, turn_sink);
        if best.is_none_or(|b| margin > b.margin_m) {
            best = Some(Reach {
                margin_m: margin,
                reachable: margin >= o.margin_m,
                too_high: false,
                touchdown: x,
            });
        }
    }
    // Too high: below one orbit's excess, some final of a few lengths up to the room the map
    // leaves must need between the height less the margin and that less what S-turns on the
    // way (about the straight-line distance again) and a long landing (the strip's slack)
    // can take.
    let mut r = best?;
    let orbit = std::f32::consts::TAU * rho / p.airspeed * p.sink_rate * turn_sink;
    if r.reachable && r.margin_m < orbit {
        let x = site.threshold();
        let absorb = ((x - pos).length() + slack) * p.sink_rate / p.airspeed;
        let room = site.final_room_m.max(o.final_m);
        let fits = |f: f32| {
            air_path(theta, x - pos, u, p, rho, f, None).is_some_and(|a| {
                let spare = s.pos.z - a.height(p.sink_rate, turn_sink) - o.margin_m;
                (0.0..=absorb).contains(&spare)
            })
        };
        let finals = [o.final_m, 0.25 * room, 0.5 * room, 0.75 * room, room];
        if r.margin_m - o.margin_m > absorb && !finals.iter().any(|&f| fits(f)) {
            r.too_high = true;
            r.reachable = false;
        }
    }
    Some(r)
}
