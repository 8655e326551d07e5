//! MBOP-TrajOpt (PAPER §6, Algorithm 4) for many aircraft at once.
//!
//! For B aircraft, N trajectories each, horizon H: the B · N trajectories are rolled out in
//! chunks of about [`CHUNK`] rows (at least two), each through all H steps, so the activations
//! stay a few MB and are reused from cache. Chunks run in parallel on the rayon pool, and at
//! every horizon step the policy and the dynamics run once on the whole chunk, in blocks of
//! [`BLOCK`] rows (so a trajectory's numbers do not depend on the chunking, the number of
//! aircraft or the thread count). The small per-row work (noise, mixing,
//! clipping, the state update) is plain Rust between the batched layers. With normalised
//! actions (bank / bank limit):
//!
//! ```text
//! a_t = clip((1 − β) (π(s_t, a_{t−1}) + σ ε) + β τ'_t, −1, 1),  τ'_t = τ_{min(t+1, H−1)}
//! (Δs, r) = f(s_t, a_t);  s_{t+1} = s_t + Δs (its previous-bank entry set to a_t exactly)
//! R_n = Σ_t r_t + V(s_H, a_{H−1})
//! τ_new = Σ_n e^{κ (R_n − max R)} A_n / Σ_n e^{κ (R_n − max R)}     (per aircraft)
//! ```
//!
//! The caller executes `τ_new[0]` and keeps τ_new for the next decision. The noise ε comes
//! from the caller (each aircraft's own random stream), so a decision does not depend on how
//! aircraft are batched or on the thread count. An aircraft whose returns or actions are not
//! finite gets no plan (`false` in the result) and the others are unaffected.

use super::{BLOCK, LearnError, Net, Scratch};
use crate::observation::OBS_DIM;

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
    let rows = b * n;
    let mut actions = vec![0f32; rows * h];
    let mut ret = vec![0f32; rows];
    // Trajectories are independent: roll them out in chunks of about CHUNK rows, each
    // through all H steps, so the activations stay small and are reused from cache.
    // At least two chunks when there are enough rows (one decision for one aircraft is only
    // N = 100 rows), so both cores work. The layout never depends on the thread count.
    let chunks = rows.div_ceil(CHUNK).max((rows / 48).clamp(1, 2));
    // Whole inference blocks per chunk, so no chunk but the last pads a block.
    let per = rows.div_ceil(chunks).next_multiple_of(BLOCK);
    let (d_pi, d_f) = (OBS_DIM + 1, OBS_DIM + 2);
    // Chunks run in parallel; each is single-threaded.
    let roll = |ci: usize, acts: &mut [f32], rets: &mut [f32]| -> Result<(), LearnError> {
        let c0 = ci * per;
        let c1 = (c0 + per).min(rows);
        let m = c1 - c0;
        // The state lives in the policy's input rows [s, 1]; the dynamics' rows are [s, a, 1].
        let mut x_pi = vec![1f32; m * d_pi];
        for (k, r) in (c0..c1).enumerate() {
            let o = &obs[(r / n) * OBS_DIM..(r / n + 1) * OBS_DIM];
            x_pi[k * d_pi..k * d_pi + OBS_DIM].copy_from_slice(o);
        }
        let mut x_f = vec![1f32; m * d_f];
        let (mut pi, mut out, mut v) = (Vec::new(), Vec::new(), Vec::new());
        let mut s = Scratch::default();
        for t in 0..h {
            policy.predict_aug_into(&x_pi, &mut pi, &mut s)?;
            for (k, r) in (c0..c1).enumerate() {
                let plan = &plans[(r / n) * h..(r / n + 1) * h];
                let mix = p.beta * plan[(t + 1).min(h - 1)];
                let a =
                    ((pi[k] + p.sigma * noise[r * h + t]) * (1.0 - p.beta) + mix).clamp(-1.0, 1.0);
                acts[(r - c0) * h + t] = a;
                x_f[k * d_f..k * d_f + OBS_DIM]
                    .copy_from_slice(&x_pi[k * d_pi..k * d_pi + OBS_DIM]);
                x_f[k * d_f + OBS_DIM] = a;
            }
            dynamics.predict_aug_into(&x_f, &mut out, &mut s)?;
            for (k, r) in (c0..c1).enumerate() {
                let o = &out[k * (OBS_DIM + 1)..(k + 1) * (OBS_DIM + 1)];
                let st = &mut x_pi[k * d_pi..k * d_pi + OBS_DIM];
                for (v, d) in st.iter_mut().zip(&o[..OBS_DIM]) {
                    *v += d;
                }
                // The previous-bank entry is known exactly.
                st[OBS_DIM - 1] = acts[(r - c0) * h + t] * scale;
                rets[r - c0] += o[OBS_DIM];
            }
        }
        value.predict_aug_into(&x_pi, &mut v, &mut s)?;
        for (k, r) in (c0..c1).enumerate() {
            rets[r - c0] += v[k];
        }
        Ok(())
    };
    use rayon::prelude::*;
    actions
        .par_chunks_mut(per * h)
        .zip(ret.par_chunks_mut(per))
        .enumerate()
        .try_for_each(|(ci, (acts, rets))| roll(ci, acts, rets))?;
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
    Ok(ok)
}
