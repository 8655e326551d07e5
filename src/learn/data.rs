//! The training data: a dataset's episodes split 90/10 by episode into training and
//! validation, and turned into each model's (input, target) tuples (see `train.rs` for the
//! targets).

use super::config::{Imitate, TrainConfig};
use super::{LearnError, ModelKind};
use crate::dataset::read_episode;
use crate::observation::ObsVersion;
use rand::{RngExt, SeedableRng};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Inputs and targets of one model, row-major.
#[derive(Clone, Debug, Default)]
pub struct Tuples {
    /// Inputs.
    pub x: Vec<f32>,
    /// Targets.
    pub y: Vec<f32>,
}

/// The dataset split into training and validation tuples per model kind.
pub struct Split {
    /// Training tuples per kind.
    pub train: HashMap<ModelKind, Tuples>,
    /// Validation tuples per kind.
    pub val: HashMap<ModelKind, Tuples>,
    /// Action scale (bank limit), rad.
    pub action_scale: f32,
    /// Dataset id and folder.
    pub dataset: String,
    /// Observation version of the dataset's observations.
    pub obs: ObsVersion,
    /// Episodes (train, validation).
    pub episodes: (usize, usize),
}

/// Finds the `data` folder of a dataset given its root or the folder itself.
pub fn find_data_dir(path: &Path) -> Result<PathBuf, LearnError> {
    if path.join("metadata.json").exists() {
        return Ok(path.to_path_buf());
    }
    let ns = path.join("deadstick");
    if let Ok(rd) = std::fs::read_dir(&ns) {
        let mut found: Vec<PathBuf> = rd
            .filter_map(|e| e.ok())
            .map(|e| e.path().join("data"))
            .filter(|d| d.join("metadata.json").exists())
            .collect();
        found.sort();
        if found.len() == 1 {
            return Ok(found.remove(0));
        }
        if found.len() > 1 {
            return Err(LearnError::Input(format!(
                "{}: holds {} datasets; name one of their data folders",
                path.display(),
                found.len()
            )));
        }
    }
    Err(LearnError::Input(format!(
        "{}: no dataset here (no data/metadata.json; make one with `engine dataset`)",
        path.display()
    )))
}

/// An angle wrapped to (−π, π].
pub fn wrap_pi(a: f32) -> f32 {
    let t = std::f32::consts::TAU;
    let mut v = a % t;
    if v > std::f32::consts::PI {
        v -= t;
    } else if v <= -std::f32::consts::PI {
        v += t;
    }
    v
}

/// Reads a dataset and builds every model's tuples (see the module docs).
pub fn load_split(data: &Path, cfg: &TrainConfig) -> Result<Split, LearnError> {
    let meta_path = data.join("metadata.json");
    let text = std::fs::read_to_string(&meta_path).map_err(|source| LearnError::Io {
        path: meta_path.clone(),
        source,
    })?;
    let meta: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| super::model_err(&meta_path, e))?;
    let n = meta["total_episodes"]
        .as_u64()
        .ok_or_else(|| super::model_err(&meta_path, "no total_episodes"))?;
    let n = cfg.max_episodes.map_or(n, |m| m.min(n));
    // Datasets written before the version was recorded hold observation v1.
    let number = meta["observation_version"].as_u64().unwrap_or(1);
    let obs = u32::try_from(number)
        .ok()
        .and_then(ObsVersion::from_number)
        .ok_or_else(|| {
            super::model_err(
                &meta_path,
                format!(
                    "holds observation version {number}, which this engine does not know (1, 2 or 3)"
                ),
            )
        })?;
    let act: serde_json::Value = meta["action_space"]
        .as_str()
        .and_then(|s| serde_json::from_str(s).ok())
        .ok_or_else(|| super::model_err(&meta_path, "no action_space"))?;
    let action_scale = act["high"][0]
        .as_f64()
        .ok_or_else(|| super::model_err(&meta_path, "action_space has no high bound"))?
        as f32;
    if n < 2 {
        return Err(LearnError::Input(format!(
            "{}: {n} episode(s); training needs at least 2 (one for validation)",
            data.display()
        )));
    }
    let mut ids: Vec<u64> = (0..n).collect();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(cfg.seed ^ SPLIT_SALT);
    for i in (1..ids.len()).rev() {
        let j = rng.random_range(0..=i);
        ids.swap(i, j);
    }
    let n_val = ((n as f32 * cfg.val_fraction).ceil() as usize).clamp(1, n as usize - 1);
    let (val_ids, train_ids) = ids.split_at(n_val);
    let mut train = HashMap::new();
    let mut val = HashMap::new();
    for (ids, out) in [(train_ids, &mut train), (val_ids, &mut val)] {
        let mut sorted = ids.to_vec();
        sorted.sort_unstable();
        // Only the models to train get tuples: the dynamics' and the value's hold a row per
        // step, the policy's one per demonstration step.
        for &k in &cfg.models {
            out.insert(k, Tuples::default());
        }
        let target = match cfg.value_discount {
            Some(g) => ValueTarget::Discounted(g),
            None => ValueTarget::Horizon(cfg.value_horizon),
        };
        for id in sorted {
            let ep = read_episode(data, id).map_err(|e| LearnError::Input(e.to_string()))?;
            if ep.obs_dim != obs.dim() {
                return Err(LearnError::Input(format!(
                    "{}: episode {id} holds observations of size {}, the metadata's version {} has {}",
                    data.display(),
                    ep.obs_dim,
                    obs.number(),
                    obs.dim()
                )));
            }
            if obs.egocentric() && ep.states.len() != ep.actions.len() + 1 {
                return Err(LearnError::Input(format!(
                    "{}: episode {id} has no `infos.state` column (observation v{} needs the states)",
                    data.display(),
                    obs.number()
                )));
            }
            append_episode(&ep, action_scale, obs, target, cfg.imitate, out);
        }
    }
    let dataset = format!(
        "{} ({})",
        meta["dataset_id"].as_str().unwrap_or("?"),
        data.display()
    );
    Ok(Split {
        obs,
        train,
        val,
        action_scale,
        dataset,
        episodes: (train_ids.len(), val_ids.len()),
    })
}

/// Mixed into the split seed, so the split and the minibatch stream differ.
const SPLIT_SALT: u64 = 0x5eed_5011_7000_0001;

/// What the value learns (see `train.rs`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum ValueTarget {
    /// The sum of the next H rewards (PAPER §6).
    Horizon(usize),
    /// The discounted return to the episode's end.
    Discounted(f64),
}

/// The kinematic change from state `a` to state `b` ((x, y, z, θ) each) in `a`'s frame:
/// forward, left, up, and the heading change wrapped to (−π, π].
pub fn body_delta(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
    let (s, c) = a[3].sin_cos();
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    [
        dx * c + dy * s,
        -dx * s + dy * c,
        b[2] - a[2],
        wrap_pi(b[3] - a[3]),
    ]
}

/// Appends an episode's tuples to those of every model kind `out` holds (see the module
/// docs); kinds it does not hold are skipped.
pub(crate) fn append_episode(
    ep: &crate::dataset::Episode,
    scale: f32,
    v: ObsVersion,
    target: ValueTarget,
    imitate: Imitate,
    out: &mut HashMap<ModelKind, Tuples>,
) {
    let t_len = ep.actions.len();
    // Discounted returns, from the end.
    let mut to_go = vec![0f32; t_len];
    if let ValueTarget::Discounted(g) = target {
        let mut acc = 0f64;
        for t in (0..t_len).rev() {
            acc = ep.rewards[t] + g * acc;
            to_go[t] = acc as f32;
        }
    }
    // Only the teacher's own banks are imitated, and of those the flights `imitate` names.
    let imitated = if ep.perturbed {
        0
    } else {
        imitate.steps(ep.success, ep.from_learner)
    };
    for (t, &g) in to_go.iter().enumerate() {
        let s = ep.obs(t);
        let s1 = ep.obs(t + 1);
        let a = ep.actions[t] / scale;
        if t < imitated
            && let Some(p) = out.get_mut(&ModelKind::Policy)
        {
            p.x.extend_from_slice(s);
            p.y.push(a);
        }
        if let Some(d) = out.get_mut(&ModelKind::Dynamics) {
            d.x.extend_from_slice(s);
            d.x.push(a);
            match v {
                ObsVersion::V1 => {
                    for i in 0..s.len() {
                        let mut dv = s1[i] - s[i];
                        if i == 3 {
                            dv = wrap_pi(dv);
                        }
                        d.y.push(dv);
                    }
                }
                ObsVersion::V2 | ObsVersion::V3 => {
                    d.y.extend_from_slice(&body_delta(ep.states[t], ep.states[t + 1]))
                }
            }
            d.y.push(ep.rewards[t] as f32);
        }
        if let Some(val) = out.get_mut(&ModelKind::Value) {
            val.x.extend_from_slice(s);
            val.y.push(match target {
                ValueTarget::Horizon(h) => {
                    let end = (t + h).min(t_len);
                    ep.rewards[t..end].iter().sum::<f64>() as f32
                }
                ValueTarget::Discounted(_) => g,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::OBS_DIM;

    /// An unperturbed episode of `t` steps and `dim`-wide observations (all zero, no states,
    /// no rewards) that the tests fill in.
    fn episode(t: usize, dim: usize, success: bool) -> crate::dataset::Episode {
        crate::dataset::Episode {
            id: 0,
            attempt: 0,
            seed: 0,
            start: [0.0; 4],
            goal: [0.0; 2],
            map: ("m".into(), 0),
            field: 0,
            wind: [0.0; 2],
            success,
            perturbed: false,
            from_learner: false,
            obs_dim: dim,
            observations: vec![0.0; (t + 1) * dim],
            states: Vec::new(),
            actions: vec![0.0; t],
            rewards: vec![0.0; t],
            terminations: vec![false; t],
            truncations: vec![false; t],
        }
    }

    #[test]
    fn value_targets_sum_the_next_h_rewards_and_stop_at_the_episode_end() {
        let t = 5;
        let ep = crate::dataset::Episode {
            observations: (0..=t).flat_map(|i| [i as f32; OBS_DIM]).collect(),
            actions: vec![0.26; t],
            rewards: vec![0.0, 0.0, 0.0, 0.0, 1.0],
            terminations: vec![false, false, false, false, true],
            ..episode(t, OBS_DIM, true)
        };
        let mut out = HashMap::new();
        for k in ModelKind::ALL {
            out.insert(k, Tuples::default());
        }
        let h = ValueTarget::Horizon(3);
        append_episode(&ep, 0.52, ObsVersion::V1, h, Imitate::Successes, &mut out);
        append_episode(&ep, 0.52, ObsVersion::V1, h, Imitate::Successes, &mut out);
        // Two episodes back to back: the second's rewards never leak into the first.
        assert_eq!(
            out[&ModelKind::Value].y,
            vec![0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0]
        );
        assert_eq!(out[&ModelKind::Policy].y, vec![0.5; 10]);
        let d = &out[&ModelKind::Dynamics];
        assert_eq!(d.x.len(), 10 * (OBS_DIM + 1));
        assert_eq!(d.y[..OBS_DIM], [1.0; OBS_DIM]);
        assert_eq!(
            d.y[4 * (OBS_DIM + 1) + OBS_DIM],
            1.0,
            "reward of the last step"
        );
    }

    #[test]
    fn failures_and_perturbed_replays_teach_the_value_and_dynamics_but_not_the_policy() {
        let t = 4;
        let mk = |success: bool, perturbed: bool| crate::dataset::Episode {
            perturbed,
            observations: vec![0.5; (t + 1) * crate::observation::v2::DIM],
            states: (0..=t)
                .map(|i| [10.0 * i as f32, 0.0, 100.0 - i as f32, 0.0])
                .collect(),
            rewards: vec![0.0, 0.0, 0.0, if success { 1.0 } else { 0.0 }],
            terminations: vec![false, false, false, true],
            ..episode(t, crate::observation::v2::DIM, success)
        };
        let mut out = HashMap::new();
        for k in ModelKind::ALL {
            out.insert(k, Tuples::default());
        }
        let g = ValueTarget::Discounted(0.5);
        append_episode(
            &mk(true, false),
            0.5,
            ObsVersion::V2,
            g,
            Imitate::Successes,
            &mut out,
        );
        append_episode(
            &mk(false, false),
            0.5,
            ObsVersion::V2,
            g,
            Imitate::Successes,
            &mut out,
        );
        append_episode(
            &mk(true, true),
            0.5,
            ObsVersion::V2,
            g,
            Imitate::Successes,
            &mut out,
        );
        assert_eq!(
            out[&ModelKind::Policy].y.len(),
            t,
            "one demonstration imitated"
        );
        assert_eq!(out[&ModelKind::Value].y.len(), 3 * t);
        assert_eq!(
            out[&ModelKind::Value].y,
            vec![
                0.125, 0.25, 0.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.125, 0.25, 0.5, 1.0
            ]
        );
        // Dynamics: body-frame deltas (10 m forward, 1 m down, no turn) and the reward.
        assert_eq!(
            out[&ModelKind::Dynamics].y[..5],
            [10.0, 0.0, -1.0, 0.0, 0.0]
        );
    }

    #[test]
    fn learner_states_imitates_every_flight_from_a_dagger_state_and_nothing_perturbed() {
        let t = 3;
        // Each episode's banks say which it is, so the imitated rows can be told apart.
        let mk = |bank: f32, success: bool, perturbed: bool, from_learner: bool| {
            crate::dataset::Episode {
                perturbed,
                from_learner,
                actions: vec![bank; t],
                ..episode(t, OBS_DIM, success)
            }
        };
        let eps = [
            mk(0.1, true, false, false),  // a demonstration
            mk(0.2, false, false, false), // the teacher failed from the attempt's start
            mk(0.3, false, false, true),  // the teacher failed from a learner's state
            mk(0.4, true, false, true),   // the teacher saved a learner's state
            mk(0.5, false, true, true),   // a perturbed replay
        ];
        // The banks of the policy's rows, one per imitated step.
        let rows = |imitate: Imitate| {
            let mut out = HashMap::from([(ModelKind::Policy, Tuples::default())]);
            for ep in &eps {
                let (v, h) = (ObsVersion::V1, ValueTarget::Horizon(1));
                append_episode(ep, 1.0, v, h, imitate, &mut out);
            }
            out.remove(&ModelKind::Policy).expect("policy rows").y
        };
        let imitated = |imitate: Imitate| {
            let mut banks = rows(imitate);
            banks.dedup();
            banks
        };
        assert_eq!(imitated(Imitate::Successes), vec![0.1, 0.4]);
        assert_eq!(imitated(Imitate::LearnerStates), vec![0.1, 0.3, 0.4]);
        assert_eq!(
            rows(Imitate::LearnerStarts(2)),
            vec![0.1, 0.1, 0.1, 0.3, 0.3, 0.4, 0.4, 0.4],
            "the first two steps of the failed flight from a learner's state"
        );
    }

    #[test]
    fn body_deltas_are_in_the_aircraft_frame() {
        let h = std::f32::consts::FRAC_PI_2;
        let d = body_delta([0.0, 0.0, 10.0, h], [0.0, 5.0, 9.0, h + 0.1]);
        assert!((d[0] - 5.0).abs() < 1e-5 && d[1].abs() < 1e-5, "{d:?}");
        let d = body_delta([0.0, 0.0, 0.0, 0.0], [0.0, 3.0, 0.0, 0.0]);
        assert!((d[1] - 3.0).abs() < 1e-6, "left is +y when heading east");
    }

    #[test]
    fn heading_differences_are_wrapped() {
        assert!((wrap_pi(6.2) - (6.2 - std::f32::consts::TAU)).abs() < 1e-6);
        assert!((wrap_pi(-6.2) - (-6.2 + std::f32::consts::TAU)).abs() < 1e-6);
        assert_eq!(wrap_pi(0.5), 0.5);
    }
}
