//! `engine train`: fits the policy, dynamics and value networks to a dataset.
//!
//! A training file (RON, [`TrainConfig`]) names the dataset and the output folder. Episodes are
//! split 90/10 into training and validation *by episode* (a deterministic shuffle of the
//! seed), so no validation tuple shares an episode with a training one. Each model is trained
//! with AdamW ([`super::fused::FusedTrainer`]) on minibatches drawn from a stream keyed by
//! (seed, step), the loss being the MSE of standardised outputs summed over ensemble members. Every `eval_every` steps the
//! validation loss is measured. The model (`<kind>.safetensors` + `<kind>.json`) is the last
//! weights under a cosine schedule and the weights of the best validation loss under a
//! constant rate (`keep`, [`Keep`]); training stops early after `patience` evaluations without
//! improvement.
//!
//! **Resume.** After every evaluation one checkpoint file, `<kind>.last.safetensors`, is
//! written atomically: the latest weights, AdamW's moments ([`super::fused`]) and, in its
//! metadata, the progress (step, best loss, history; also copied to `<kind>.state.json` for
//! people and plots). A new run with the same configuration continues from there exactly
//! (minibatches are keyed by step), so a run killed at any moment and resumed writes the same
//! bytes as an uninterrupted one. A finished model is not
//! trained again. A different configuration in the same folder is refused.
//!
//! **Losses** of every model go to `losses.csv` (model, step, train, validation) and
//! `losses.png` (the paper's Figure 8), rewritten after every evaluation.
//!
//! Targets per tuple (s_t, a_t, r_t, s_{t+1}) of an episode of T steps:
//! * policy: a_t / scale;
//! * dynamics: (s_{t+1} − s_t, with the heading difference wrapped to (−π, π], r_t);
//! * value: Σ r_k for k = t … min(t + H, T) − 1, never past the episode's end (the paper's);
//!   with `value_discount: Some(γ)`, Σ_{k ≥ t} γ^{k−t} r_k to the episode's end.
//!
//! Observation v2 (`crate::observation::v2`) changes the dynamics target: the kinematic
//! change in the aircraft's frame (forward, left, up, turn; from the episode's `state`
//! column) and the reward, from which MBOP rebuilds the next observation. The policy learns
//! from demonstrations only: successful, unperturbed episodes (a dataset with failures and
//! perturbed replays gives them to the dynamics and the value). `imitate` ([`Imitate`]) can
//! add the teacher's failed flights from DAgger states, whole or their first steps.

pub use super::config::{Imitate, Keep, LrSchedule, Select, TrainConfig};
pub use super::data::{Split, Tuples, find_data_dir, load_split};

use super::fused::FusedTrainer;
use super::{LearnError, ModelKind, ModelMeta, NetConfig, Normaliser, layer_dims};
use crate::observation::ObsVersion;
use candle_core::{DType, Device, Tensor};
use candle_nn::{Module, VarBuilder, VarMap};
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// Progress of one model's training, checkpointed after every evaluation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Steps done.
    pub step: u64,
    /// Best validation loss so far.
    pub best_val: f32,
    /// Step of the best weights.
    pub best_step: u64,
    /// Evaluations since the best.
    pub since_best: u32,
    /// (step, train loss, validation loss) at every evaluation.
    pub history: Vec<(u64, f32, f32)>,
    /// Training finished (step limit or early stop).
    pub done: bool,
    /// The configuration of the run, to refuse resuming another one.
    pub config: serde_json::Value,
    /// Policy only: the validation loss of "keep the previous bank" (the label noise a
    /// policy's loss should be read against: a policy must do better than repeating the last
    /// action, and the gap says how much of the labels is predictable).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_bank_val: Option<f32>,
    /// Policy under `select` only: (step, safe landings in the target field, trials) of every
    /// checkpoint flown.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub judged: Vec<(u64, u64, u64)>,
}

impl TrainState {
    /// Under `select`: the judged checkpoint that became the model (the most successes, the
    /// later of a tie), as (step, successes, trials).
    pub fn selected(&self) -> Option<(u64, u64, u64)> {
        // `max_by_key` returns the last of equal maxima.
        self.judged.iter().copied().max_by_key(|j| j.1)
    }
}

/// Flies a candidate policy closed loop for [`TrainConfig::select`]. `engine train` uses
/// [`crate::jobs::select::ScenarioJudge`]; tests may count anything.
pub trait Judge {
    /// Flies the policy in the model folder `dir` (`policy.safetensors` and `policy.json`)
    /// and returns (safe landings in the target field, trials).
    fn judge(&mut self, dir: &Path) -> Result<(u64, u64), LearnError>;
}

/// What training reports as it goes.
#[derive(Clone, Debug)]
pub enum TrainEvent {
    /// A model starts (or resumes) at `step` of `max_steps`.
    Start {
        /// Model.
        kind: ModelKind,
        /// First step.
        step: u64,
        /// Step limit.
        max_steps: u64,
        /// Training tuples.
        train: usize,
        /// Validation tuples.
        val: usize,
    },
    /// A training step finished.
    Step {
        /// Model.
        kind: ModelKind,
        /// Steps done.
        step: u64,
    },
    /// A validation pass finished.
    Eval {
        /// Model.
        kind: ModelKind,
        /// Steps done.
        step: u64,
        /// Mean training loss since the last evaluation.
        train: f32,
        /// Validation loss.
        val: f32,
    },
    /// Under `select`: a checkpoint of the policy was flown.
    Judged {
        /// Steps done.
        step: u64,
        /// Safe landings in the target field.
        success: u64,
        /// Trials flown.
        trials: u64,
        /// Whether it is the best so far (and so the model now).
        best: bool,
    },
    /// A model is finished (now or by an earlier run).
    Done {
        /// Model.
        kind: ModelKind,
        /// Its final state.
        state: TrainState,
    },
}

/// The trainable form of a network: candle-nn layers over a [`VarMap`].
pub struct TrainNet {
    /// Its variables.
    pub vars: VarMap,
    members: Vec<Vec<candle_nn::Linear>>,
    /// (in, out) of each layer, first to last (the same in every member).
    dims: Vec<(usize, usize)>,
}

impl TrainNet {
    /// A freshly initialised network of `kind` (candle-nn's Kaiming-normal weights).
    pub fn new(kind: ModelKind, net: &NetConfig, v: ObsVersion) -> Result<Self, LearnError> {
        let vars = VarMap::new();
        let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
        let dims = layer_dims(kind, net, v);
        let mut members = Vec::new();
        for m in 0..net.ensemble {
            let mut layers = Vec::new();
            for (l, &(i, o)) in dims.iter().enumerate() {
                layers.push(candle_nn::linear(
                    i,
                    o,
                    vb.pp(format!("m{m}")).pp(format!("l{l}")),
                )?);
            }
            members.push(layers);
        }
        Ok(TrainNet {
            vars,
            members,
            dims,
        })
    }

    /// (in, out) of each layer, first to last (the same in every member).
    pub fn layer_dims(&self) -> &[(usize, usize)] {
        &self.dims
    }

    /// Ensemble members.
    pub fn ensemble(&self) -> usize {
        self.members.len()
    }

    /// Outputs of every member for standardised inputs.
    pub fn forward_members(&self, x: &Tensor) -> Result<Vec<Tensor>, LearnError> {
        let mut outs = Vec::with_capacity(self.members.len());
        for layers in &self.members {
            let mut h = x.clone();
            for (l, lin) in layers.iter().enumerate() {
                h = lin.forward(&h)?;
                if l + 1 < layers.len() {
                    h = h.relu()?;
                }
            }
            outs.push(h);
        }
        Ok(outs)
    }

    /// The loss: MSE of standardised outputs, summed over members.
    pub fn loss(&self, x: &Tensor, y: &Tensor) -> Result<Tensor, LearnError> {
        let mut total: Option<Tensor> = None;
        for o in self.forward_members(x)? {
            let l = candle_nn::loss::mse(&o, y)?;
            total = Some(match total {
                None => l,
                Some(t) => (t + l)?,
            });
        }
        Ok(total.expect("at least one member"))
    }

    /// Current weights by name.
    pub fn tensors(&self) -> HashMap<String, Tensor> {
        let data = self.vars.data().lock().expect("varmap lock");
        data.iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect()
    }
}

/// Standardises rows with a normaliser.
fn standardise(rows: &[f32], n: &Normaliser) -> Vec<f32> {
    let d = n.mean.len();
    let mut out = rows.to_vec();
    for r in out.chunks_exact_mut(d) {
        for ((v, m), s) in r.iter_mut().zip(&n.mean).zip(&n.std) {
            *v = (*v - m) / s;
        }
    }
    out
}

fn save_tensors(
    tensors: &HashMap<String, Tensor>,
    meta: Option<&ModelMeta>,
    path: &Path,
) -> Result<(), LearnError> {
    let mut all = tensors.clone();
    if let Some(m) = meta {
        let dev = Device::Cpu;
        for (name, v) in [
            ("norm.in_mean", &m.input.mean),
            ("norm.in_std", &m.input.std),
            ("norm.out_mean", &m.output.mean),
            ("norm.out_std", &m.output.std),
        ] {
            all.insert(name.into(), Tensor::from_slice(v, v.len(), &dev)?);
        }
    }
    let bytes =
        safetensors::tensor::serialize(&all, None).map_err(|e| super::model_err(path, e))?;
    write_bytes(path, &bytes)
}

fn write_json(path: &Path, v: &impl Serialize) -> Result<(), LearnError> {
    let text = serde_json::to_string_pretty(v).expect("serialisable");
    crate::fsutil::write_atomic(path, text.as_bytes()).map_err(|source| LearnError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Mean standardised loss of `net` over all of `x`/`y`, in chunks.
fn eval_loss(
    net: &TrainNet,
    x: &[f32],
    y: &[f32],
    din: usize,
    dout: usize,
) -> Result<f32, LearnError> {
    let n = x.len() / din;
    let chunk = 8192;
    let mut sum = 0f64;
    for s in (0..n).step_by(chunk) {
        let e = (s + chunk).min(n);
        let xt = Tensor::from_slice(&x[s * din..e * din], (e - s, din), &Device::Cpu)?;
        let yt = Tensor::from_slice(&y[s * dout..e * dout], (e - s, dout), &Device::Cpu)?;
        let l = net.loss(&xt, &yt)?.to_scalar::<f32>()?;
        sum += l as f64 * (e - s) as f64;
    }
    Ok((sum / n.max(1) as f64) as f32)
}

/// Trains every model of `cfg` (paths relative to `base`), reporting through `events`.
/// Returns the state of each model trained. When `events` returns `false` after an
/// evaluation, training stops there as if interrupted (the checkpoint is written; a later run
/// resumes from it).
pub fn train(
    cfg: &TrainConfig,
    base: &Path,
    events: &mut dyn FnMut(TrainEvent) -> bool,
) -> Result<Vec<(ModelKind, TrainState)>, LearnError> {
    train_judged(cfg, base, events, None)
}

/// [`train`] with the judge that flies the policy's checkpoints when the configuration has
/// a `select` (which needs one).
pub fn train_judged(
    cfg: &TrainConfig,
    base: &Path,
    events: &mut dyn FnMut(TrainEvent) -> bool,
    mut judge: Option<&mut dyn Judge>,
) -> Result<Vec<(ModelKind, TrainState)>, LearnError> {
    cfg.validate().map_err(LearnError::Input)?;
    if cfg.select.is_some() && judge.is_none() {
        return Err(LearnError::Input(
            "field `select`: this caller has no judge to fly the policy's checkpoints; run `engine train`".into(),
        ));
    }
    let data = find_data_dir(&base.join(&cfg.dataset))?;
    let out = base.join(&cfg.out);
    std::fs::create_dir_all(&out).map_err(|source| LearnError::Io {
        path: out.clone(),
        source,
    })?;
    let split = load_split(&data, cfg)?;
    let config_json = serde_json::to_value(cfg).expect("serialisable");
    let mut results = Vec::new();
    for &kind in &cfg.models {
        let judge = match judge.as_mut() {
            Some(j) if kind == ModelKind::Policy => Some(&mut **j as &mut dyn Judge),
            _ => None,
        };
        let state = train_one(cfg, &config_json, kind, &split, &out, events, judge)?;
        let done = state.done;
        if done {
            events(TrainEvent::Done {
                kind,
                state: state.clone(),
            });
        }
        results.push((kind, state));
        if !done {
            break;
        }
    }
    // Written after every evaluation too; once more for models an earlier run finished.
    write_loss_outputs(&out, cfg)?;
    Ok(results)
}

fn train_one(
    cfg: &TrainConfig,
    config_json: &serde_json::Value,
    kind: ModelKind,
    split: &Split,
    out: &Path,
    events: &mut dyn FnMut(TrainEvent) -> bool,
    mut judge: Option<&mut dyn Judge>,
) -> Result<TrainState, LearnError> {
    let stem = kind.stem();
    let state_path = out.join(format!("{stem}.state.json"));
    let last_path = out.join(format!("{stem}.last.safetensors"));
    let net_cfg = cfg.net_of(kind).clone();
    let v = split.obs;
    let blanked;
    let tr = if kind == ModelKind::Policy && v == ObsVersion::V3 && cfg.blank_strip > 0.0 {
        blanked = with_blank_strips(&split.train[&kind], cfg.blank_strip, cfg.seed);
        &blanked
    } else {
        &split.train[&kind]
    };
    let va = &split.val[&kind];
    let (din, dout) = (kind.in_dim(v), kind.out_dim(v));
    let n_train = tr.x.len() / din;
    let n_val = va.x.len() / din;
    if n_train == 0 || n_val == 0 {
        return Err(LearnError::Input(format!(
            "{}: no {} tuples to train on",
            split.dataset,
            if n_train == 0 {
                "training"
            } else {
                "validation"
            }
        )));
    }
    let input = Normaliser::fit(&tr.x, din);
    let output = Normaliser::fit(&tr.y, dout);
    let xs = standardise(&tr.x, &input);
    let ys = standardise(&tr.y, &output);
    let xv = standardise(&va.x, &input);
    let yv = standardise(&va.y, &output);
    let net = TrainNet::new(kind, &net_cfg, v)?;
    // Initialisation is seeded through candle's own generator only on some devices; make it
    // reproducible by overwriting the weights from our stream.
    seed_weights(&net, cfg.seed ^ ((kind as u64 + 1) * 0x9e37_79b9))?;
    let mut opt = FusedTrainer::new(&net, cfg.lr, cfg.weight_decay)?;
    let mut state = TrainState {
        config: config_json.clone(),
        best_val: f32::INFINITY,
        keep_bank_val: (kind == ModelKind::Policy)
            .then(|| keep_bank_loss(&va.x, &yv, &output, split.action_scale, v)),
        ..Default::default()
    };
    if last_path.exists() {
        // The checkpoint holds the weights, the optimiser's moments and the progress in one
        // file written atomically, so they always belong together.
        let (tensors, old) = load_checkpoint(&last_path)?;
        if &old.config != config_json {
            return Err(LearnError::Input(format!(
                "{}: holds a training run with another configuration; use another `out` folder or delete it",
                out.display()
            )));
        }
        // The progress file is written after the checkpoint: bring it up to date.
        write_json(&state_path, &old)?;
        if old.done {
            return Ok(old);
        }
        opt.load_state(&tensors, old.step).map_err(|m| {
            super::model_err(
                &last_path,
                format!("cannot resume: {m}; delete the folder to train from the start"),
            )
        })?;
        state = old;
    } else if state_path.exists() {
        // Progress without a checkpoint: another configuration's, or an older engine's.
        let text = std::fs::read_to_string(&state_path).map_err(|source| LearnError::Io {
            path: state_path.clone(),
            source,
        })?;
        let old: TrainState =
            serde_json::from_str(&text).map_err(|e| super::model_err(&state_path, e))?;
        if &old.config != config_json {
            return Err(LearnError::Input(format!(
                "{}: holds a training run with another configuration; use another `out` folder or delete it",
                out.display()
            )));
        }
    }
    events(TrainEvent::Start {
        kind,
        step: state.step,
        max_steps: cfg.max_steps,
        train: n_train,
        val: n_val,
    });
    let batch = cfg.batch.min(n_train);
    let mut bx = vec![0f32; batch * din];
    let mut by = vec![0f32; batch * dout];
    let mut acc = (0f64, 0u64);
    while state.step < cfg.max_steps {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(
            cfg.seed.wrapping_mul(0x2545_f491_4f6c_dd1d) ^ state.step ^ ((kind as u64) << 56),
        );
        for r in 0..batch {
            let i = rng.random_range(0..n_train);
            bx[r * din..(r + 1) * din].copy_from_slice(&xs[i * din..(i + 1) * din]);
            by[r * dout..(r + 1) * dout].copy_from_slice(&ys[i * dout..(i + 1) * dout]);
        }
        opt.set_lr(cfg.lr_schedule.lr(cfg.lr, state.step, cfg.max_steps));
        let l = opt.step(&bx, &by, batch);
        if !l.is_finite() {
            return Err(LearnError::Input(format!(
                "{stem}: the training loss became {l} at step {}; lower `lr`",
                state.step
            )));
        }
        acc = (acc.0 + l as f64, acc.1 + 1);
        state.step += 1;
        events(TrainEvent::Step {
            kind,
            step: state.step,
        });
        if state.step.is_multiple_of(cfg.eval_every) || state.step == cfg.max_steps {
            opt.write_to(&net)?;
            let val = eval_loss(&net, &xv, &yv, din, dout)?;
            let train = (acc.0 / acc.1.max(1) as f64) as f32;
            acc = (0.0, 0);
            state.history.push((state.step, train, val));
            let tensors = net.tensors();
            let better = val < state.best_val;
            if better {
                state.best_val = val;
                state.best_step = state.step;
                state.since_best = 0;
            } else {
                state.since_best += 1;
            }
            let step = state.step;
            // The model file and its metadata, in `dir`.
            let write_model = |dir: &Path| -> Result<(), LearnError> {
                let m = ModelMeta {
                    format: 1,
                    observation_version: v.number(),
                    kind,
                    net: net_cfg.clone(),
                    input: input.clone(),
                    output: output.clone(),
                    action_scale: split.action_scale,
                    value_horizon: cfg.value_horizon,
                    dataset: split.dataset.clone(),
                    step,
                    val_loss: val,
                    config: config_json.clone(),
                };
                save_tensors(&tensors, Some(&m), &dir.join(format!("{stem}.safetensors")))?;
                write_json(&dir.join(format!("{stem}.json")), &m)
            };
            state.done = state.step >= cfg.max_steps || state.since_best >= cfg.patience;
            // Under `select` (a judge is given for the policy only) the policy's checkpoints
            // are flown; the other models keep by `keep`.
            match cfg.select.as_ref().zip(judge.as_deref_mut()) {
                Some((sel, j)) => {
                    // Judged at its steps and at the run's end, early stops included, so a
                    // finished run always has a model.
                    if sel.judges(state.step, cfg.max_steps) || state.done {
                        let dir = out.join("select");
                        std::fs::create_dir_all(&dir).map_err(|source| LearnError::Io {
                            path: dir.clone(),
                            source,
                        })?;
                        write_model(&dir)?;
                        let (success, trials) = j.judge(&dir)?;
                        state.judged.push((state.step, success, trials));
                        let best = state.selected() == Some((state.step, success, trials));
                        if best {
                            write_model(out)?;
                        }
                        events(TrainEvent::Judged {
                            step: state.step,
                            success,
                            trials,
                            best,
                        });
                    }
                }
                None => {
                    if better || cfg.keep.last(cfg.lr_schedule) {
                        write_model(out)?;
                    }
                }
            }
            let mut checkpoint = tensors;
            checkpoint.extend(opt.state_tensors()?);
            save_checkpoint(&checkpoint, &state, &last_path)?;
            write_json(&state_path, &state)?;
            write_loss_outputs(out, cfg)?;
            let go_on = events(TrainEvent::Eval {
                kind,
                step: state.step,
                train,
                val,
            });
            if state.done {
                break;
            }
            if !go_on {
                return Ok(state);
            }
        }
    }
    Ok(state)
}

/// The policy's training rows of observation v3 and, after them, a copy of a `frac` share
/// of them (drawn by a stream of `seed`) whose strip entries are blanked
/// ([`crate::observation::v3::blank_strip`]), with the same labels.
fn with_blank_strips(t: &Tuples, frac: f32, seed: u64) -> Tuples {
    use crate::observation::{v2, v3};
    let d = v3::DIM;
    let n = t.x.len() / d;
    let dy = t.y.len() / n.max(1);
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x5751_b1a4);
    let (mut x, mut y) = (t.x.clone(), t.y.clone());
    for i in 0..n {
        if rng.random::<f32>() < frac {
            let start = x.len();
            x.extend_from_within(i * d..(i + 1) * d);
            v3::blank_strip(&mut x[start + v2::DIM..]);
            y.extend_from_within(i * dy..(i + 1) * dy);
        }
    }
    Tuples { x, y }
}

/// The standardised validation loss of predicting each action as the previous bank (the
/// observation's previous-bank entry, rad), on the same scale as the policy's loss.
fn keep_bank_loss(x: &[f32], y_std: &[f32], output: &Normaliser, scale: f32, v: ObsVersion) -> f32 {
    let d = ModelKind::Policy.in_dim(v);
    let n = x.len() / d;
    let mut sum = 0f64;
    let pb = v.prev_bank_index();
    for (r, y) in x.chunks_exact(d).zip(y_std) {
        let guess = (r[pb] / scale - output.mean[0]) / output.std[0];
        sum += ((guess - y) as f64).powi(2);
    }
    (sum / n.max(1) as f64) as f32
}

/// Metadata key of the progress in a checkpoint.
const STATE_KEY: &str = "deadstick.train_state";

/// Writes a checkpoint: the tensors, with the progress as JSON in the file's metadata, to a
/// temporary file renamed over `path`.
fn save_checkpoint(
    tensors: &HashMap<String, Tensor>,
    state: &TrainState,
    path: &Path,
) -> Result<(), LearnError> {
    let meta = HashMap::from([(
        STATE_KEY.to_string(),
        serde_json::to_string(state).expect("serialisable"),
    )]);
    let mut sorted: Vec<(&String, &Tensor)> = tensors.iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    let bytes = safetensors::tensor::serialize(sorted, Some(meta))
        .map_err(|e| super::model_err(path, e))?;
    write_bytes(path, &bytes)
}

/// Reads a checkpoint written by [`save_checkpoint`].
fn load_checkpoint(path: &Path) -> Result<(HashMap<String, Tensor>, TrainState), LearnError> {
    let bytes = std::fs::read(path).map_err(|source| LearnError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |m: String| super::model_err(path, format!("cannot resume: {m}"));
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes)
        .map_err(|e| bad(format!("not a valid safetensors file: {e}")))?;
    let text = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get(STATE_KEY))
        .ok_or_else(|| bad("no training progress in the checkpoint".into()))?;
    let state: TrainState = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
    let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
        .map_err(|e| bad(format!("not a valid safetensors file: {e}")))?;
    Ok((tensors, state))
}

/// Overwrites every weight with a Kaiming-normal draw (biases: uniform ±1/√fan_in) from a
/// seeded stream, so training is reproducible.
fn seed_weights(net: &TrainNet, seed: u64) -> Result<(), LearnError> {
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let data = net.vars.data().lock().expect("varmap lock");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let count: usize = dims.iter().product();
        let vals: Vec<f32> = if dims.len() == 2 {
            let std = (2.0 / dims[1] as f32).sqrt();
            (0..count)
                .map(|_| {
                    std * <StandardNormal as Distribution<f32>>::sample(&StandardNormal, &mut rng)
                })
                .collect()
        } else {
            // The bias of a layer: its fan-in is the weight's second dimension.
            let w = name.replace(".bias", ".weight");
            let fan_in = data.get(&w).map(|v| v.dims()[1]).unwrap_or(1) as f32;
            let b = 1.0 / fan_in.sqrt();
            (0..count).map(|_| rng.random_range(-b..b)).collect()
        };
        var.set(&Tensor::from_vec(vals, dims, &Device::Cpu)?)?;
    }
    Ok(())
}

/// Rewrites `losses.csv` and `losses.png` from every model's state in `out`.
pub fn write_loss_outputs(out: &Path, cfg: &TrainConfig) -> Result<(), LearnError> {
    let mut csv = String::from("model,step,train_loss,val_loss\n");
    let mut series = Vec::new();
    for &kind in &cfg.models {
        let p = out.join(format!("{}.state.json", kind.stem()));
        let Ok(text) = std::fs::read_to_string(&p) else {
            continue;
        };
        let st: TrainState = serde_json::from_str(&text).map_err(|e| super::model_err(&p, e))?;
        for &(s, t, v) in &st.history {
            csv.push_str(&format!("{},{s},{t},{v}\n", kind.stem()));
        }
        series.push((kind.stem().to_string(), st.history));
    }
    write_bytes(&out.join("losses.csv"), csv.as_bytes())?;
    let png = crate::plot::loss_curves(&series).map_err(LearnError::Input)?;
    write_bytes(&out.join("losses.png"), &png)
}

fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    crate::fsutil::write_atomic(path, bytes).map_err(|source| LearnError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A network of `kind` with seeded random weights and identity normalisation (benchmarks,
/// tests and tools).
pub fn random_net(kind: ModelKind, net: &NetConfig, seed: u64) -> Result<super::Net, LearnError> {
    random_net_of(kind, net, seed, ObsVersion::V1)
}

/// [`random_net`] reading observations of version `v`.
pub fn random_net_of(
    kind: ModelKind,
    net: &NetConfig,
    seed: u64,
    v: ObsVersion,
) -> Result<super::Net, LearnError> {
    let t = TrainNet::new(kind, net, v)?;
    seed_weights(&t, seed)?;
    let (i, o) = (kind.in_dim(v), kind.out_dim(v));
    let meta = ModelMeta {
        format: 1,
        observation_version: v.number(),
        kind,
        net: net.clone(),
        input: Normaliser {
            mean: vec![0.0; i],
            std: vec![1.0; i],
        },
        output: Normaliser {
            mean: vec![0.0; o],
            std: vec![1.0; o],
        },
        action_scale: 30f32.to_radians(),
        value_horizon: 10,
        dataset: "random".into(),
        step: 0,
        val_loss: f32::NAN,
        config: serde_json::Value::Null,
    };
    super::Net::from_tensors(meta, &t.tensors(), Path::new("<random>"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::{v2, v3};

    #[test]
    fn blank_strip_copies_a_share_of_the_rows_with_the_strip_entries_of_no_strip() {
        let n = 4000;
        let d = v3::DIM;
        let x: Vec<f32> = (0..n * d).map(|i| 1.0 + i as f32).collect();
        let y: Vec<f32> = (0..n).map(|i| i as f32).collect();
        let t = with_blank_strips(&Tuples { x, y }, 0.25, 3);
        let rows = t.x.len() / d;
        assert_eq!(t.y.len(), rows, "a label per row");
        let copies = rows - n;
        assert!((900..1100).contains(&copies), "{copies} copies of {n}");
        let mut blank = [0f32; v3::STRIP];
        v3::blank_strip(&mut blank);
        for r in n..rows {
            let row = &t.x[r * d..(r + 1) * d];
            assert_eq!(
                &row[v2::DIM..],
                &blank,
                "row {r}: the strip entries of no strip"
            );
            // The rest of the row and the label are those of the row it copies.
            let src = t.y[r] as usize;
            assert_eq!(&row[..v2::DIM], &t.x[src * d..src * d + v2::DIM]);
        }
        // The originals come first, unchanged.
        assert!((0..n).all(|i| t.y[i] == i as f32 && t.x[i * d] == 1.0 + (i * d) as f32));
    }
}
