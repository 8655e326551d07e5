//! MBOP-TrajOpt (PAPER §6, Algorithm 4) for many aircraft at once.
//!
//! For B aircraft, N trajectories each, horizon H: the B · N trajectories are rolled out in
//! chunks of about [`CHUNK`] rows (at least two), each through all H steps, so the activations
//! stay a few MB and are reused from cache. Chunks run in parallel on the rayon pool, and at
//! every horizon step the policy and the dynamics run once on the whole chunk: their hidden
//! layers as one product per chunk, the others in blocks of [`BLOCK`] rows (so a trajectory's
//! numbers do not depend on the chunking, the number of aircraft or the thread count; see
//! [`Net`]). The small per-row work (noise, mixing,
//! clipping, the state update) is plain Rust between the batched layers. With normalised
//! actions (bank / bank limit):
//!
//! ```text
//! a_t = clip((1 − β) (π(s_t, a_{t−1}) + σ ε) + β τ'_t, −1, 1),  τ'_t = τ_{min(t+1, H−1)}
//! (Δs, r) = f(s_t, a_t);  s_{t+1} = s_t + Δs, made consistent (below)
//! R_n = Σ_t r_t + V(s_H, a_{H−1})
//! τ_new = Σ_n e^{κ (R_n − max R)} A_n / Σ_n e^{κ (R_n − max R)}     (per aircraft)
//! ```
//!
//! **Consistent imagined states.** In v1 the next state is s_t + Δs with the heading wrapped
//! to (−π, π], sin θ, cos θ and the goal offsets recomputed from the new x, y, θ, and the
//! previous-bank entry set to a_t exactly: an imagined state is always one the observation
//! builder could give. In v2 ([`trajopt_v2`]) the dynamics predicts the kinematic change in
//! the aircraft's frame and the next observation is *rebuilt* from the imagined kinematic
//! state by [`crate::observation::v2::observation`], terrain patch included.
//!
//! **Ensembles.** As in MBOP, trajectory n is rolled out by dynamics member n mod K for its
//! whole horizon (a head per trajectory), so the spread of the ensemble becomes spread of the
//! candidates; the value is the mean of its members. With [`MbopParams::policy_heads`] the
//! policy's proposals come from member n mod K alone too (MBOP's ensemble of
//! behaviour-cloning heads); without it, from the members' mean.
//!
//! The caller executes `τ_new[0]` and keeps τ_new for the next decision. The noise ε comes
//! from the caller (each aircraft's own random stream), so a decision does not depend on how
//! aircraft are batched or on the thread count. An aircraft whose returns or actions are not
//! finite gets no plan (`false` in the result) and the others are unaffected.

use super::{BLOCK, LearnError, Net, Scratch};
use crate::observation::{OBS_DIM, v2};

/// Trajectories rolled out together (see [`trajopt`]).
pub const CHUNK: usize = 4096;
use serde::{Deserialize, Serialize};

/// TrajOpt parameters (PAPER §6 names).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MbopParams {
    /// Trajectories per aircraft, N.
    #[serde(default = "d_n")]
    pub n: usize,
    /// Horizon, H steps.
    #[serde(default = "d_h")]
    pub horizon: usize,
    /// Action noise σ (normalised actions).
    #[serde(default = "d_sigma")]
    pub sigma: f32,
    /// Mixing weight β of the previous plan.
    #[serde(default = "d_beta")]
    pub beta: f32,
    /// Return temperature κ.
    #[serde(default = "d_kappa")]
    pub kappa: f32,
    /// Propose trajectory n with policy member n mod K alone, as MBOP's ensemble of
    /// behaviour-cloning heads does (false: every trajectory from the members' mean).
    #[serde(default)]
    pub policy_heads: bool,
}

fn d_n() -> usize {
    100
}
fn d_h() -> usize {
    10
}
fn d_sigma() -> f32 {
    0.1
}
fn d_beta() -> f32 {
    0.6
}
fn d_kappa() -> f32 {
    0.9
}

impl Default for MbopParams {
    fn default() -> Self {
        MbopParams {
            n: d_n(),
            horizon: d_h(),
            sigma: d_sigma(),
            beta: d_beta(),
            kappa: d_kappa(),
            policy_heads: false,
        }
    }
}

impl MbopParams {
    /// FLOPs of one decision for `b` aircraft with these models.
    pub fn flops(&self, b: usize, policy: &Net, dynamics: &Net, value: &Net) -> u64 {
        (b * self.n) as u64
            * (self.horizon as u64 * (policy.flops_per_row() + dynamics.flops_per_row())
                + value.flops_per_row())
    }
}

/// One decision for B aircraft (see the module docs).
///
/// * `obs`: B observations, row-major (`OBS_DIM` each);
/// * `plans`: B plans of H normalised actions, updated in place;
/// * `noise`: B · N · H standard normals (aircraft-major, then trajectory, then step);
/// * `scale`: bank limit of a normalised action, rad.
///
/// Returns, per aircraft, whether it got a finite plan.
#[allow(clippy::too_many_arguments)]
pub fn trajopt(
    policy: &Net,
    dynamics: &Net,
    value: &Net,
    p: &MbopParams,
    scale: f32,
    obs: &[f32],
    plans: &mut [f32],
    noise: &[f32],
) -> Result<Vec<bool>, LearnError> {
    let (n, h) = (p.n, p.horizon);
    let b = obs.len() / OBS_DIM;
    if b == 0 {
        return Ok(Vec::new());
    }
    assert_eq!(plans.len(), b * h, "plans: B x H");
    assert_eq!(noise.len(), b * n * h, "noise: B x N x H");
    let (d_pi, d_f) = (OBS_DIM + 1, OBS_DIM + 2);
    let roll = |c0: usize, c1: usize, acts: &mut [f32], rets: &mut [f32]| {
        let m = c1 - c0;
        // The state lives in the policy's input rows [s, 1]; the dynamics' rows are [s, a, 1].
        let mut x_pi = vec![1f32; m * d_pi];
        for (k, r) in (c0..c1).enumerate() {
            let o = &obs[(r / n) * OBS_DIM..(r / n + 1) * OBS_DIM];
            x_pi[k * d_pi..k * d_pi + OBS_DIM].copy_from_slice(o);
        }
        // Each aircraft's goal: its position plus its goal offset.
        let goal = |r: usize| {
            let o = &obs[(r / n) * OBS_DIM..(r / n + 1) * OBS_DIM];
            (o[0] + o[4], o[1] + o[5])
        };
        let mut x_f = vec![1f32; m * d_f];
        let (mut pi, mut out, mut v) = (Vec::new(), Vec::new(), Vec::new());
        let mut s = Scratch::default();
        for t in 0..h {
            proposals(policy, p, n, c0, &x_pi, &mut pi, &mut s)?;
            propose(p, plans, noise, &pi, c0, t, OBS_DIM, &x_pi, &mut x_f, acts);
            heads(dynamics, n, c0, &x_f, &mut out, &mut s)?;
            for (k, r) in (c0..c1).enumerate() {
                let o = &out[k * (OBS_DIM + 1)..(k + 1) * (OBS_DIM + 1)];
                let st = &mut x_pi[k * d_pi..k * d_pi + OBS_DIM];
                let (x, y) = (st[0] + o[0], st[1] + o[1]);
                let th = super::data::wrap_pi(st[3] + o[3]);
                let (gx, gy) = goal(r);
                let prev = acts[(r - c0) * h + t] * scale;
                st.copy_from_slice(&crate::observation::observation(
                    x,
                    y,
                    st[2] + o[2],
                    th,
                    [gx, gy],
                    prev,
                ));
                rets[r - c0] += o[OBS_DIM];
            }
        }
        value.predict_aug_into(&x_pi, &mut v, &mut s)?;
        for (k, r) in (c0..c1).enumerate() {
            rets[r - c0] += v[k];
        }
        Ok(())
    };
    let (actions, ret) = roll_chunks(b * n, h, roll)?;
    Ok(combine(p, b, &ret, &actions, plans))
}

/// Rolls `rows` independent trajectories of `h` steps out in chunks of about [`CHUNK`] rows,
/// each through all `h` steps so that the activations stay small and are reused from cache.
/// Chunks run in parallel, each single-threaded: `roll(c0, c1, actions, returns)` fills the
/// actions (`(c1 − c0)` × `h`) and returns of rows `c0..c1`. Returns all actions and returns.
fn roll_chunks(
    rows: usize,
    h: usize,
    roll: impl Fn(usize, usize, &mut [f32], &mut [f32]) -> Result<(), LearnError> + Sync,
) -> Result<(Vec<f32>, Vec<f32>), LearnError> {
    use rayon::prelude::*;
    let mut actions = vec![0f32; rows * h];
    let mut ret = vec![0f32; rows];
    let per = chunk_rows(rows);
    actions
        .par_chunks_mut(per * h)
        .zip(ret.par_chunks_mut(per))
        .enumerate()
        .try_for_each(|(ci, (acts, rets))| {
            let c0 = ci * per;
            roll(c0, (c0 + per).min(rows), acts, rets)
        })?;
    Ok((actions, ret))
}

/// Step `t` of the chunk's trajectories from row `c0` on: each action mixes the policy's
/// proposal `pi` with its noise and the previous plan, clipped (see the module docs), goes
/// into `acts`, and the dynamics' input rows `x_f` become the policy's rows `x_pi` (states of
/// `dim`, a trailing one) with the action.
#[allow(clippy::too_many_arguments)]
fn propose(
    p: &MbopParams,
    plans: &[f32],
    noise: &[f32],
    pi: &[f32],
    c0: usize,
    t: usize,
    dim: usize,
    x_pi: &[f32],
    x_f: &mut [f32],
    acts: &mut [f32],
) {
    let (n, h) = (p.n, p.horizon);
    let (d_pi, d_f) = (dim + 1, dim + 2);
    for (k, &proposal) in pi.iter().enumerate() {
        let r = c0 + k;
        let plan = &plans[(r / n) * h..(r / n + 1) * h];
        let mix = p.beta * plan[(t + 1).min(h - 1)];
        let a = ((proposal + p.sigma * noise[r * h + t]) * (1.0 - p.beta) + mix).clamp(-1.0, 1.0);
        acts[k * h + t] = a;
        x_f[k * d_f..k * d_f + dim].copy_from_slice(&x_pi[k * d_pi..k * d_pi + dim]);
        x_f[k * d_f + dim] = a;
    }
}

/// Rows per trajectory chunk for `rows` trajectories: at least two chunks when there are
/// enough rows (one decision for one aircraft is only N = 100 rows), so both cores work, and
/// whole inference blocks per chunk, so no chunk but the last pads a block. The layout never
/// depends on the thread count.
fn chunk_rows(rows: usize) -> usize {
    let chunks = rows.div_ceil(CHUNK).max((rows / 48).clamp(1, 2));
    rows.div_ceil(chunks).next_multiple_of(BLOCK)
}

/// The policy's outputs for the rows `x_pi` (chunk rows from `c0` on, `n` trajectories an
/// aircraft): each trajectory's own member's with [`MbopParams::policy_heads`] ([`heads`]),
/// else the members' mean.
fn proposals(
    policy: &Net,
    p: &MbopParams,
    n: usize,
    c0: usize,
    x_pi: &[f32],
    pi: &mut Vec<f32>,
    s: &mut Scratch,
) -> Result<(), LearnError> {
    if p.policy_heads {
        heads(policy, n, c0, x_pi, pi, s)
    } else {
        policy.predict_aug_into(x_pi, pi, s)
    }
}

/// Outputs of `net` (the dynamics, or the policy with [`MbopParams::policy_heads`]) for the
/// rows `x_f` (chunk rows from `c0` on, `n` trajectories an aircraft), each by its own head:
/// trajectory j of an aircraft by member j mod K.
fn heads(
    net: &Net,
    n: usize,
    c0: usize,
    x_f: &[f32],
    out: &mut Vec<f32>,
    s: &mut Scratch,
) -> Result<(), LearnError> {
    let k = net.members();
    if k == 1 {
        return net.predict_aug_into(x_f, out, s);
    }
    let d = net.in_dim() + 1;
    let o = net.out_dim();
    let m = x_f.len() / d;
    out.clear();
    out.resize(m * o, 0.0);
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for member in 0..k {
        xs.clear();
        let rows: Vec<usize> = (0..m).filter(|&i| ((c0 + i) % n) % k == member).collect();
        if rows.is_empty() {
            continue;
        }
        for &i in &rows {
            xs.extend_from_slice(&x_f[i * d..(i + 1) * d]);
        }
        net.predict_member_aug_into(member, &xs, &mut ys, s)?;
        for (j, &i) in rows.iter().enumerate() {
            out[i * o..(i + 1) * o].copy_from_slice(&ys[j * o..(j + 1) * o]);
        }
    }
    Ok(())
}

/// The new plans from the returns and actions of every trajectory (the weighted mean), and
/// which aircraft got a finite one.
fn combine(p: &MbopParams, b: usize, ret: &[f32], actions: &[f32], plans: &mut [f32]) -> Vec<bool> {
    let (n, h) = (p.n, p.horizon);
    let mut ok = vec![true; b];
    for ai in 0..b {
        let rs = &ret[ai * n..(ai + 1) * n];
        let acts = &actions[ai * n * h..(ai + 1) * n * h];
        if !rs.iter().chain(acts).all(|v| v.is_finite()) {
            ok[ai] = false;
            continue;
        }
        let m = rs.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut wsum = 0f64;
        let mut acc = vec![0f64; h];
        for (j, &r) in rs.iter().enumerate() {
            let w = ((p.kappa * (r - m)) as f64).exp();
            wsum += w;
            for (t, acc_t) in acc.iter_mut().enumerate() {
                *acc_t += w * acts[j * h + t] as f64;
            }
        }
        for (t, v) in acc.iter().enumerate() {
            plans[ai * h + t] = (v / wsum) as f32;
        }
    }
    ok
}

/// An aircraft's kinematic state for [`trajopt_v2`]: x, y, z (m), θ (rad), previous bank
/// (rad).
pub type Kinematics = [f32; 5];

/// One decision for B aircraft reading observation v2: as [`trajopt`], but each aircraft is
/// given by its kinematic state and its [`v2::Context`] (map, goal, wind), the dynamics
/// predicts the kinematic change in the aircraft's frame and the reward, and every imagined
/// observation is rebuilt from the imagined state. An imagined aircraft that reaches the
/// ground stays there (no more change, no more reward).
#[allow(clippy::too_many_arguments)]
pub fn trajopt_v2(
    policy: &Net,
    dynamics: &Net,
    value: &Net,
    p: &MbopParams,
    scale: f32,
    kin: &[Kinematics],
    ctx: &[v2::Context],
    plans: &mut [f32],
    noise: &[f32],
) -> Result<Vec<bool>, LearnError> {
    let (n, h) = (p.n, p.horizon);
    let b = kin.len();
    if b == 0 {
        return Ok(Vec::new());
    }
    assert_eq!(ctx.len(), b, "a context per aircraft");
    assert_eq!(plans.len(), b * h, "plans: B x H");
    assert_eq!(noise.len(), b * n * h, "noise: B x N x H");
    // Version 2 or 3, by the policy's input size (v3 is v2 and the strip entries).
    let dim = policy.in_dim();
    let v3 = dim == crate::observation::v3::DIM;
    if !(dim == v2::DIM || v3) || dynamics.in_dim() != dim + 1 || dynamics.out_dim() != 5 {
        return Err(LearnError::Input(
            "trajopt_v2 needs models of observation version 2 or 3".into(),
        ));
    }
    let (d_pi, d_f) = (dim + 1, dim + 2);
    let roll = |c0: usize, c1: usize, acts: &mut [f32], rets: &mut [f32]| {
        let m = c1 - c0;
        let mut st: Vec<Kinematics> = (c0..c1).map(|r| kin[r / n]).collect();
        let mut x_pi = vec![1f32; m * d_pi];
        let mut x_f = vec![1f32; m * d_f];
        let (mut pi, mut out, mut v) = (Vec::new(), Vec::new(), Vec::new());
        let mut s = Scratch::default();
        let observe = |st: &[Kinematics], x: &mut [f32]| {
            for (k, r) in (c0..c1).enumerate() {
                let q = st[k];
                let (c, z) = (&ctx[r / n], q[2].max(0.0));
                let row = &mut x[k * d_pi..k * d_pi + dim];
                if v3 {
                    row.copy_from_slice(&crate::observation::v3::observation(
                        c, q[0], q[1], z, q[3], q[4],
                    ));
                } else {
                    row.copy_from_slice(&v2::observation(c, q[0], q[1], z, q[3], q[4]));
                }
            }
        };
        for t in 0..h {
            observe(&st, &mut x_pi);
            proposals(policy, p, n, c0, &x_pi, &mut pi, &mut s)?;
            propose(p, plans, noise, &pi, c0, t, dim, &x_pi, &mut x_f, acts);
            heads(dynamics, n, c0, &x_f, &mut out, &mut s)?;
            for (k, r) in (c0..c1).enumerate() {
                let q = &mut st[k];
                if q[2] <= 0.0 {
                    continue;
                }
                let o = &out[k * 5..(k + 1) * 5];
                let (sn, cs) = q[3].sin_cos();
                q[0] += o[0] * cs - o[1] * sn;
                q[1] += o[0] * sn + o[1] * cs;
                q[2] += o[2];
                q[3] = super::data::wrap_pi(q[3] + o[3]);
                q[4] = acts[(r - c0) * h + t] * scale;
                rets[r - c0] += o[4];
            }
        }
        observe(&st, &mut x_pi);
        value.predict_aug_into(&x_pi, &mut v, &mut s)?;
        for k in 0..m {
            rets[k] += v[k];
        }
        Ok(())
    };
    let (actions, ret) = roll_chunks(b * n, h, roll)?;
    Ok(combine(p, b, &ret, &actions, plans))
}
