//! The 3D Dubins glide kernel (PAPER §2) as pure functions on plain data.
//!
//! `x += V cos θ δt; y += V sin θ δt; z -= Ż δt; θ += c_φ φ δt`, with the bank φ clamped to
//! the aircraft's limit. The heading is kept as a unit vector `dir = (cos θ, sin θ)` that is
//! rotated by the small per-step turn angle `c_φ φ δt`: the rotation uses a short polynomial
//! for sin/cos of that small angle (exact to f32 precision for |Δθ| ≤ 0.5 rad, the std
//! functions beyond), so the step has no libm call and vectorises. Position uses the heading
//! at the start of the step, then the heading turns, exactly as the paper's Euler step.
//!
//! Two optional effects, both off by default so the default is the paper's model: a steady
//! wind (ground track = air vector + wind) and a bank-dependent sink (load factor
//! n = 1 / cos φ, sink × n^1.5, the steady-turn polar at constant lift coefficient).
//!
//! On the ground (z reaches 0) the aircraft touches down at the interpolated point, then
//! rolls along its heading decelerating at `roll_decel × surface friction` until it stops.

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// Flight phase of an aircraft.
#[derive(
    bevy_ecs::component::Component,
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    Serialize,
    Deserialize,
    Default,
)]
#[repr(u8)]
pub enum Phase {
    /// Airborne, gliding.
    #[default]
    Flying = 0,
    /// On the ground, decelerating.
    Rolling = 1,
    /// On the ground at rest.
    Stopped = 2,
}

/// How the sink rate depends on bank.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum SinkModel {
    /// Fixed sink rate (the paper).
    #[default]
    Constant,
    /// Sink × n^1.5 with load factor n = 1 / cos φ.
    LoadFactor,
}

/// Parameters of one aircraft type (SI units).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GlideParams {
    /// Airspeed V, m/s.
    pub airspeed: f32,
    /// Sink rate Ż in wings-level glide, m/s.
    pub sink_rate: f32,
    /// Turn-rate gain c_φ, 1/s (turn rate = c_φ φ).
    pub c_phi: f32,
    /// Bank limit, rad.
    pub bank_limit: f32,
    /// Steady wind (east, north), m/s.
    pub wind: Vec2,
    /// Sink model.
    pub sink_model: SinkModel,
    /// Rolling deceleration on grass, m/s².
    pub roll_decel: f32,
}

impl Default for GlideParams {
    fn default() -> Self {
        GlideParams {
            airspeed: 35.0,
            sink_rate: 3.85,
            c_phi: 0.2,
            bank_limit: 30f32.to_radians(),
            wind: Vec2::ZERO,
            sink_model: SinkModel::Constant,
            roll_decel: 2.5,
        }
    }
}

impl GlideParams {
    /// Still-air glide ratio V / Ż.
    pub fn glide_ratio(&self) -> f32 {
        self.airspeed / self.sink_rate
    }

    /// Turn radius at full bank, m.
    pub fn min_turn_radius(&self) -> f32 {
        self.airspeed / (self.c_phi * self.bank_limit)
    }

    /// Ground roll from touchdown at airspeed to rest on grass in still air, m.
    pub fn roll_distance(&self) -> f32 {
        self.airspeed * self.airspeed / (2.0 * self.roll_decel)
    }
}

/// Kinematic state of one aircraft: the kernel's data. In the ECS it is spread over
/// struct-of-arrays columns (see [`crate::aircraft`]); [`crate::aircraft::glider_state`]
/// assembles it back.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[repr(C)]
pub struct GliderState {
    /// Position (east, north, up), m.
    pub pos: Vec3,
    /// Unit heading vector (cos θ, sin θ).
    pub dir: Vec2,
    /// Position at the start of the last step (the swept segment for collisions).
    pub prev: Vec3,
    /// Bank applied during the last step, rad.
    pub bank: f32,
    /// Ground speed along the heading while rolling, m/s.
    pub speed: f32,
    /// Flight phase.
    pub phase: Phase,
}

impl GliderState {
    /// An airborne aircraft at `pos` with heading `theta` (rad, from +x towards +y).
    pub fn new(pos: Vec3, theta: f32) -> Self {
        GliderState {
            pos,
            dir: Vec2::new(theta.cos(), theta.sin()),
            prev: pos,
            bank: 0.0,
            speed: 0.0,
            phase: Phase::Flying,
        }
    }

    /// Heading θ in (-π, π].
    pub fn heading(&self) -> f32 {
        self.dir.y.atan2(self.dir.x)
    }
}

/// sin and cos of a small angle (|a| ≤ 0.5 rad: error below f32 rounding).
#[inline(always)]
pub fn sin_cos_small(a: f32) -> (f32, f32) {
    let a2 = a * a;
    let s = a * (1.0 - a2 * (1.0 / 6.0 - a2 * (1.0 / 120.0 - a2 * (1.0 / 5040.0))));
    let c = 1.0 - a2 * (0.5 - a2 * (1.0 / 24.0 - a2 * (1.0 / 720.0 - a2 * (1.0 / 40320.0))));
    (s, c)
}

/// Clamps a commanded bank to the limit; NaN counts as wings level (branch-free).
#[inline(always)]
pub fn clamp_bank(cmd: f32, limit: f32) -> f32 {
    let c = cmd.max(-limit).min(limit);
    if cmd.is_nan() { 0.0 } else { c }
}

/// One airborne step on scalars. Returns the new (x, y, z, dir_x, dir_y) for an already
/// clamped bank. Dispatches to [`fly_small`] when it applies, so both give identical results.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn fly(
    x: f32,
    y: f32,
    z: f32,
    cx: f32,
    sy: f32,
    bank: f32,
    p: &GlideParams,
    dt: f32,
) -> (f32, f32, f32, f32, f32) {
    let turn = p.c_phi * bank * dt;
    if p.sink_model == SinkModel::Constant && turn.abs() <= 0.5 {
        return fly_small(x, y, z, cx, sy, bank, p, dt);
    }
    let sink = match p.sink_model {
        SinkModel::Constant => p.sink_rate,
        SinkModel::LoadFactor => {
            let c = bank.cos().max(1e-3);
            p.sink_rate / (c * c.sqrt())
        }
    };
    let (s, c) = if turn.abs() <= 0.5 {
        sin_cos_small(turn)
    } else {
        turn.sin_cos()
    };
    rotate_and_move(x, y, z, cx, sy, sink, s, c, p, dt)
}

/// The airborne step for the common case — constant sink, per-step turn of at most 0.5 rad —
/// with no branch and no libm call, so a loop of it vectorises.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn fly_small(
    x: f32,
    y: f32,
    z: f32,
    cx: f32,
    sy: f32,
    bank: f32,
    p: &GlideParams,
    dt: f32,
) -> (f32, f32, f32, f32, f32) {
    let (s, c) = sin_cos_small(p.c_phi * bank * dt);
    rotate_and_move(x, y, z, cx, sy, p.sink_rate, s, c, p, dt)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn rotate_and_move(
    x: f32,
    y: f32,
    z: f32,
    cx: f32,
    sy: f32,
    sink: f32,
    s: f32,
    c: f32,
    p: &GlideParams,
    dt: f32,
) -> (f32, f32, f32, f32, f32) {
    let nx = x + (p.airspeed * cx + p.wind.x) * dt;
    let ny = y + (p.airspeed * sy + p.wind.y) * dt;
    let nz = z - sink * dt;
    let rx = cx * c - sy * s;
    let ry = sy * c + cx * s;
    // One Newton step towards unit length keeps the heading vector normalised.
    let k = 1.5 - 0.5 * (rx * rx + ry * ry);
    (nx, ny, nz, rx * k, ry * k)
}

/// Advances one aircraft by `dt`. `cmd_bank` is the controller's command (rad, clamped here);
/// `friction` is the roll-deceleration multiplier of the surface under the aircraft.
#[inline]
pub fn step(
    s: &GliderState,
    cmd_bank: f32,
    p: &GlideParams,
    friction: f32,
    dt: f32,
) -> GliderState {
    let mut n = *s;
    n.prev = s.pos;
    match s.phase {
        Phase::Flying => {
            let bank = clamp_bank(cmd_bank, p.bank_limit);
            let (x, y, z, cx, sy) = fly(s.pos.x, s.pos.y, s.pos.z, s.dir.x, s.dir.y, bank, p, dt);
            n.bank = bank;
            n.dir = Vec2::new(cx, sy);
            if z > 0.0 {
                n.pos = Vec3::new(x, y, z);
            } else {
                // Touch down where the descent crosses z = 0; roll from the next step on.
                let f = if s.pos.z > z {
                    s.pos.z / (s.pos.z - z)
                } else {
                    1.0
                };
                n.pos = Vec3::new(
                    s.pos.x + (x - s.pos.x) * f,
                    s.pos.y + (y - s.pos.y) * f,
                    0.0,
                );
                let ground = Vec2::new(
                    p.airspeed * s.dir.x + p.wind.x,
                    p.airspeed * s.dir.y + p.wind.y,
                );
                n.dir = s.dir;
                n.speed = ground.dot(s.dir).max(0.0);
                n.bank = 0.0;
                n.phase = if n.speed > 0.0 {
                    Phase::Rolling
                } else {
                    Phase::Stopped
                };
            }
        }
        Phase::Rolling => {
            let a = (p.roll_decel * friction).max(1e-6);
            let v = s.speed;
            let v1 = v - a * dt;
            let dist = if v1 > 0.0 {
                0.5 * (v + v1) * dt
            } else {
                0.5 * v * v / a
            };
            n.pos = Vec3::new(s.pos.x + s.dir.x * dist, s.pos.y + s.dir.y * dist, 0.0);
            n.bank = 0.0;
            if v1 > 0.0 {
                n.speed = v1;
            } else {
                n.speed = 0.0;
                n.phase = Phase::Stopped;
            }
        }
        Phase::Stopped => {}
    }
    n
}
