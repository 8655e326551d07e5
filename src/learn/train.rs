//! `engine train`: fits the policy, dynamics and value networks to a dataset.
//!
//! A training file (RON, [`TrainConfig`]) names the dataset and the output folder. Episodes are
//! split 90/10 into training and validation *by episode* (a deterministic shuffle of the
//! seed), so no validation tuple shares an episode with a training one. Each model is trained
//! with AdamW on minibatches drawn from a stream keyed by (seed, step), the loss being the
//! MSE of standardised outputs summed over ensemble members. Every `eval_every` steps the
//! validation loss is measured; the weights with the best validation loss are the model
//! (`<kind>.safetensors` + `<kind>.json`), and training stops early after `patience`
//! evaluations without improvement.
//!
//! **Resume.** After every evaluation the latest weights (`<kind>.last.safetensors`) and the
//! progress (`<kind>.state.json`: step, best loss, history) are written atomically; a new run
//! with the same configuration continues from there, and a finished model is not trained
//! again. AdamW's moment estimates are not checkpointed: a resumed run restarts them (and
//! their bias correction) at the checkpoint. A different configuration in the same folder is
//! refused.
//!
//! **Losses** of every model go to `losses.csv` (model, step, train, validation) and
//! `losses.png` (the paper's Figure 8), rewritten after every evaluation.
//!
//! Targets per tuple (s_t, a_t, r_t, s_{t+1}) of an episode of T steps:
//! * policy: a_t / scale;
//! * dynamics: (s_{t+1} − s_t, with the heading difference wrapped to (−π, π], r_t);
//! * value: Σ r_k for k = t … min(t + H, T) − 1, never past the episode's end.

use super::{LearnError, ModelKind, ModelMeta, NetConfig, Normaliser, layer_dims};
use crate::dataset::{OBS_DIM, read_episode};
use candle_core::{DType, Device, Tensor};
use candle_nn::{Module, Optimizer, VarBuilder, VarMap};
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A training run (RON file).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Dataset: its root (as given to `engine dataset --out`) or its `data` folder. Relative
    /// paths are relative to the training file.
    pub dataset: String,
    /// Output folder of the models (relative to the training file).
    pub out: String,
    /// Models to train.
    #[serde(default = "d_models")]
    pub models: Vec<ModelKind>,
    /// Network sizes of every model.
    #[serde(default)]
    pub net: NetConfig,
    /// Per-model overrides of `net`.
    #[serde(default)]
    pub nets: HashMap<ModelKind, NetConfig>,
    /// Minibatch size.
    #[serde(default = "d_batch")]
    pub batch: usize,
    /// AdamW learning rate.
    #[serde(default = "d_lr")]
    pub lr: f64,
    /// AdamW weight decay.
    #[serde(default = "d_wd")]
    pub weight_decay: f64,
    /// Training steps per model at most.
    #[serde(default = "d_steps")]
    pub max_steps: u64,
    /// Steps between validation passes (and checkpoints).
    #[serde(default = "d_eval")]
    pub eval_every: u64,
    /// Evaluations without improvement before stopping early.
    #[serde(default = "d_patience")]
    pub patience: u32,
    /// Fraction of episodes held out for validation.
    #[serde(default = "d_val")]
    pub val_fraction: f32,
    /// Value horizon H, steps.
    #[serde(default = "d_h")]
    pub value_horizon: usize,
    /// Seed of the split, the initialisation and the minibatches.
    #[serde(default)]
    pub seed: u64,
}

fn d_models() -> Vec<ModelKind> {
    ModelKind::ALL.to_vec()
}
fn d_batch() -> usize {
    512
}
fn d_lr() -> f64 {
    1e-3
}
fn d_wd() -> f64 {
    1e-4
}
fn d_steps() -> u64 {
    5000
}
fn d_eval() -> u64 {
    250
}
fn d_patience() -> u32 {
    6
}
fn d_val() -> f32 {
    0.1
}
fn d_h() -> usize {
    10
}

impl TrainConfig {
    /// A configuration for `dataset` → `out` with every default.
    pub fn new(dataset: impl Into<String>, out: impl Into<String>) -> Self {
        TrainConfig {
            dataset: dataset.into(),
            out: out.into(),
            models: d_models(),
            net: NetConfig::default(),
            nets: HashMap::new(),
            batch: d_batch(),
            lr: d_lr(),
            weight_decay: d_wd(),
            max_steps: d_steps(),
            eval_every: d_eval(),
            patience: d_patience(),
            val_fraction: d_val(),
            value_horizon: d_h(),
            seed: 0,
        }
    }

    /// Reads a training file; errors name the file, line, column and field.
    pub fn load(path: &Path) -> Result<Self, LearnError> {
        let text = std::fs::read_to_string(path).map_err(|source| LearnError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let cfg: TrainConfig = ron::from_str(&text).map_err(|e| {
            LearnError::Input(format!(
                "{}:{}:{}: {}",
                path.display(),
                e.span.start.line,
                e.span.start.col,
                e.code
            ))
        })?;
        cfg.validate()
            .map_err(|m| LearnError::Input(format!("{}: {m}", path.display())))?;
        Ok(cfg)
    }

    /// Checks the ranges of every field.
    pub fn validate(&self) -> Result<(), String> {
        let bad = |f: &str, m: &str| Err(format!("field `{f}`: {m}"));
        if self.models.is_empty() {
            return bad("models", "names no model");
        }
        for (k, n) in
            std::iter::once((None, &self.net)).chain(self.nets.iter().map(|(k, n)| (Some(k), n)))
        {
            let f = k.map_or("net".to_string(), |k| format!("nets[{k:?}]"));
            if n.ensemble == 0 {
                return bad(&f, "ensemble must be at least 1");
            }
            if n.hidden.contains(&0) {
                return bad(&f, "hidden layer widths must be positive");
            }
        }
        if self.batch == 0 {
            return bad("batch", "must be positive");
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("lr", "must be a positive number");
        }
        if self.eval_every == 0 {
            return bad("eval_every", "must be positive");
        }
        if !(self.val_fraction > 0.0 && self.val_fraction < 1.0) {
            return bad("val_fraction", "must lie strictly between 0 and 1");
        }
        if self.value_horizon == 0 {
            return bad("value_horizon", "must be positive");
        }
        Ok(())
    }

    /// Network sizes of `kind`.
    pub fn net_of(&self, kind: ModelKind) -> &NetConfig {
        self.nets.get(&kind).unwrap_or(&self.net)
    }
}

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
    /// A model is finished (now or by an earlier run).
    Done {
        /// Model.
        kind: ModelKind,
        /// Its final state.
        state: TrainState,
    },
}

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

fn wrap_pi(a: f32) -> f32 {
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
        for &k in &ModelKind::ALL {
            out.insert(k, Tuples::default());
        }
        for id in sorted {
            let ep = read_episode(data, id).map_err(|e| LearnError::Input(e.to_string()))?;
            append_episode(&ep, action_scale, cfg.value_horizon, out);
        }
    }
    let dataset = format!(
        "{} ({})",
        meta["dataset_id"].as_str().unwrap_or("?"),
        data.display()
    );
    Ok(Split {
        train,
        val,
        action_scale,
        dataset,
        episodes: (train_ids.len(), val_ids.len()),
    })
}

/// Mixed into the split seed, so the split and the minibatch stream differ.
const SPLIT_SALT: u64 = 0x5eed_5011_7000_0001;

pub(crate) fn append_episode(
    ep: &crate::dataset::Episode,
    scale: f32,
    horizon: usize,
    out: &mut HashMap<ModelKind, Tuples>,
) {
    let t_len = ep.actions.len();
    for t in 0..t_len {
        let s = &ep.observations[t];
        let s1 = &ep.observations[t + 1];
        let a = ep.actions[t] / scale;
        let p = out.get_mut(&ModelKind::Policy).expect("policy");
        p.x.extend_from_slice(s);
        p.y.push(a);
        let d = out.get_mut(&ModelKind::Dynamics).expect("dynamics");
        d.x.extend_from_slice(s);
        d.x.push(a);
        for i in 0..OBS_DIM {
            let mut v = s1[i] - s[i];
            if i == 3 {
                v = wrap_pi(v);
            }
            d.y.push(v);
        }
        d.y.push(ep.rewards[t] as f32);
        let v = out.get_mut(&ModelKind::Value).expect("value");
        v.x.extend_from_slice(s);
        let end = (t + horizon).min(t_len);
        v.y.push(ep.rewards[t..end].iter().sum::<f64>() as f32);
    }
}

/// The trainable form of a network: candle-nn layers over a [`VarMap`].
pub struct TrainNet {
    /// Its variables.
    pub vars: VarMap,
    members: Vec<Vec<candle_nn::Linear>>,
}

impl TrainNet {
    /// A freshly initialised network of `kind` (candle-nn's Kaiming-normal weights).
    pub fn new(kind: ModelKind, net: &NetConfig) -> Result<Self, LearnError> {
        let vars = VarMap::new();
        let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
        let dims = layer_dims(kind, net);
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
        Ok(TrainNet { vars, members })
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
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
    candle_core::safetensors::save(&all, &tmp).map_err(|e| super::model_err(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|source| LearnError::Io {
        path: path.to_path_buf(),
        source,
    })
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
    cfg.validate().map_err(LearnError::Input)?;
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
        let state = train_one(cfg, &config_json, kind, &split, &out, events)?;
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
) -> Result<TrainState, LearnError> {
    let stem = kind.stem();
    let state_path = out.join(format!("{stem}.state.json"));
    let last_path = out.join(format!("{stem}.last.safetensors"));
    let net_cfg = cfg.net_of(kind).clone();
    let tr = &split.train[&kind];
    let va = &split.val[&kind];
    let (din, dout) = (kind.in_dim(), kind.out_dim());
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
    let net = TrainNet::new(kind, &net_cfg)?;
    // Initialisation is seeded through candle's own generator only on some devices; make it
    // reproducible by overwriting the weights from our stream.
    seed_weights(&net, cfg.seed ^ ((kind as u64 + 1) * 0x9e37_79b9))?;
    let mut state = TrainState {
        config: config_json.clone(),
        best_val: f32::INFINITY,
        ..Default::default()
    };
    if state_path.exists() {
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
        if old.done {
            return Ok(old);
        }
        let mut vars = net.vars.clone();
        vars.load(&last_path)
            .map_err(|e| super::model_err(&last_path, format!("cannot resume: {e}")))?;
        state = old;
    }
    events(TrainEvent::Start {
        kind,
        step: state.step,
        max_steps: cfg.max_steps,
        train: n_train,
        val: n_val,
    });
    let params = candle_nn::ParamsAdamW {
        lr: cfg.lr,
        weight_decay: cfg.weight_decay,
        ..Default::default()
    };
    let mut opt = candle_nn::AdamW::new(net.vars.all_vars(), params)?;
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
        let xt = Tensor::from_slice(&bx, (batch, din), &Device::Cpu)?;
        let yt = Tensor::from_slice(&by, (batch, dout), &Device::Cpu)?;
        let loss = net.loss(&xt, &yt)?;
        opt.backward_step(&loss)?;
        let l = loss.to_scalar::<f32>()?;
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
            let val = eval_loss(&net, &xv, &yv, din, dout)?;
            let train = (acc.0 / acc.1.max(1) as f64) as f32;
            acc = (0.0, 0);
            state.history.push((state.step, train, val));
            let tensors = net.tensors();
            if val < state.best_val {
                state.best_val = val;
                state.best_step = state.step;
                state.since_best = 0;
                let meta = ModelMeta {
                    format: 1,
                    kind,
                    net: net_cfg.clone(),
                    input: input.clone(),
                    output: output.clone(),
                    action_scale: split.action_scale,
                    value_horizon: cfg.value_horizon,
                    dataset: split.dataset.clone(),
                    step: state.step,
                    val_loss: val,
                    config: config_json.clone(),
                };
                save_tensors(
                    &tensors,
                    Some(&meta),
                    &out.join(format!("{stem}.safetensors")),
                )?;
                write_json(&out.join(format!("{stem}.json")), &meta)?;
            } else {
                state.since_best += 1;
            }
            state.done = state.step >= cfg.max_steps || state.since_best >= cfg.patience;
            save_tensors(&tensors, None, &last_path)?;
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
    state.done = true;
    write_json(&state_path, &state)?;
    Ok(state)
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
    write_json_bytes(&out.join("losses.csv"), csv.as_bytes())?;
    let png = crate::plot::loss_curves(&series).map_err(LearnError::Input)?;
    write_json_bytes(&out.join("losses.png"), &png)
}

fn write_json_bytes(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    crate::fsutil::write_atomic(path, bytes).map_err(|source| LearnError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A network of `kind` with seeded random weights and identity normalisation (benchmarks,
/// tests and tools).
pub fn random_net(kind: ModelKind, net: &NetConfig, seed: u64) -> Result<super::Net, LearnError> {
    let t = TrainNet::new(kind, net)?;
    seed_weights(&t, seed)?;
    let (i, o) = (kind.in_dim(), kind.out_dim());
    let meta = ModelMeta {
        format: 1,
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

    #[test]
    fn value_targets_sum_the_next_h_rewards_and_stop_at_the_episode_end() {
        let t = 5;
        let ep = crate::dataset::Episode {
            id: 0,
            attempt: 0,
            seed: 0,
            start: [0.0; 4],
            goal: [0.0; 2],
            map: ("m".into(), 0),
            observations: (0..=t).map(|i| [i as f32; OBS_DIM]).collect(),
            actions: vec![0.26; t],
            rewards: vec![0.0, 0.0, 0.0, 0.0, 1.0],
            terminations: vec![false, false, false, false, true],
            truncations: vec![false; t],
        };
        let mut out = HashMap::new();
        for k in ModelKind::ALL {
            out.insert(k, Tuples::default());
        }
        append_episode(&ep, 0.52, 3, &mut out);
        append_episode(&ep, 0.52, 3, &mut out);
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
    fn heading_differences_are_wrapped() {
        assert!((wrap_pi(6.2) - (6.2 - std::f32::consts::TAU)).abs() < 1e-6);
        assert!((wrap_pi(-6.2) - (-6.2 + std::f32::consts::TAU)).abs() < 1e-6);
        assert_eq!(wrap_pi(0.5), 0.5);
    }
}
