//! Offline learning (PAPER §6): the MLPs, their files, training and MBOP-TrajOpt, on candle.
//!
//! Three kinds of model are learnt from an IS-MCTS dataset ([`crate::dataset`]):
//!
//! | kind | input | output |
//! |---|---|---|
//! | [`ModelKind::Policy`] (behaviour cloning) π(s, a_prev) | observation (it holds a_prev) | normalised bank a |
//! | [`ModelKind::Dynamics`] f(s, a) | observation, normalised bank | Δ observation, reward |
//! | [`ModelKind::Value`] V(s, a_prev) | observation | sum of rewards over the next H steps |
//!
//! A normalised bank is the bank divided by the aircraft's bank limit (`action_scale`), so
//! actions live in [-1, 1] as in the MBOP papers. Each model is an ensemble of K ≥ 1 ReLU MLPs
//! ([`Net`], 2 × 500 hidden by default) whose inputs and outputs are standardised with the
//! training set's mean and standard deviation; the ensemble predicts the mean of its members.
//!
//! **Files.** A model set is a folder holding, per kind, `<kind>.safetensors` (weights, plus the
//! normalisation as tensors `norm.*`) and `<kind>.json` ([`ModelMeta`]: kind, sizes, dataset,
//! normalisation, training step and losses). [`Net::load`] checks the metadata against the
//! tensors, so a corrupt, truncated or mismatched file is an error naming it, never a panic.
//! [`ModelSet::load`] loads a folder.
//!
//! Inference uses [`Net::predict`] on one batch for every aircraft flown by the same model;
//! its dense layers keep their weights transposed and contiguous, so each layer is a single
//! `gemm` call plus a fused bias-and-ReLU pass.

pub mod mbop;
pub mod train;

use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

pub use mbop::{MbopParams, trajopt};
pub use train::{TrainConfig, train};

/// Errors of model files and training, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A model file is corrupt, truncated or does not match its metadata.
    #[error("{path}: {message}")]
    Model {
        /// File.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A tensor computation failed.
    #[error("model computation failed: {0}")]
    Compute(#[from] candle_core::Error),
    /// Bad training input (configuration or dataset).
    #[error("{0}")]
    Input(String),
}

pub(crate) fn model_err(path: &Path, message: impl std::fmt::Display) -> LearnError {
    LearnError::Model {
        path: path.to_path_buf(),
        message: message.to_string(),
    }
}

/// Which function a network learns (see the module table).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ModelKind {
    /// Behaviour cloning policy π(s, a_prev) → a.
    Policy,
    /// Dynamics f(s, a) → (Δs, r).
    Dynamics,
    /// Truncated value V(s, a_prev) → return over the next H steps.
    Value,
}

impl ModelKind {
    /// All kinds, in training order.
    pub const ALL: [ModelKind; 3] = [ModelKind::Policy, ModelKind::Dynamics, ModelKind::Value];

    /// File stem of this kind in a model folder.
    pub fn stem(self) -> &'static str {
        match self {
            ModelKind::Policy => "policy",
            ModelKind::Dynamics => "dynamics",
            ModelKind::Value => "value",
        }
    }

    /// Input width.
    pub fn in_dim(self) -> usize {
        match self {
            ModelKind::Dynamics => crate::dataset::OBS_DIM + 1,
            _ => crate::dataset::OBS_DIM,
        }
    }

    /// Output width.
    pub fn out_dim(self) -> usize {
        match self {
            ModelKind::Dynamics => crate::dataset::OBS_DIM + 1,
            _ => 1,
        }
    }
}

/// Per-feature affine standardisation: `(x − mean) / std`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normaliser {
    /// Means.
    pub mean: Vec<f32>,
    /// Standard deviations (at least 1e-6).
    pub std: Vec<f32>,
}

impl Normaliser {
    /// The mean and standard deviation of each column of `rows` (row-major, `dim` wide).
    pub fn fit(rows: &[f32], dim: usize) -> Self {
        let n = (rows.len() / dim).max(1) as f64;
        let mut mean = vec![0f64; dim];
        for r in rows.chunks_exact(dim) {
            for (m, &v) in mean.iter_mut().zip(r) {
                *m += v as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0f64; dim];
        for r in rows.chunks_exact(dim) {
            for ((s, &v), m) in var.iter_mut().zip(r).zip(&mean) {
                *s += (v as f64 - m).powi(2);
            }
        }
        Normaliser {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std: var
                .iter()
                .map(|&s| ((s / n).sqrt() as f32).max(1e-6))
                .collect(),
        }
    }
}

/// Sizes of a network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    /// Hidden layer widths.
    #[serde(default = "default_hidden")]
    pub hidden: Vec<usize>,
    /// Ensemble members K ≥ 1.
    #[serde(default = "default_ensemble")]
    pub ensemble: usize,
}

fn default_hidden() -> Vec<usize> {
    vec![500, 500]
}
fn default_ensemble() -> usize {
    1
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            hidden: default_hidden(),
            ensemble: default_ensemble(),
        }
    }
}

/// What a model file's metadata says (`<kind>.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelMeta {
    /// Format version (1).
    pub format: u32,
    /// Kind.
    pub kind: ModelKind,
    /// Sizes.
    pub net: NetConfig,
    /// Input normalisation.
    pub input: Normaliser,
    /// Output normalisation.
    pub output: Normaliser,
    /// Bank limit a normalised action is scaled by, rad.
    pub action_scale: f32,
    /// Value horizon H (steps) of the value target.
    pub value_horizon: usize,
    /// Dataset the model was trained on (its folder and its `dataset_id`).
    pub dataset: String,
    /// Training steps done.
    pub step: u64,
    /// Validation loss of these weights (normalised MSE).
    pub val_loss: f32,
    /// Training configuration, as given.
    pub config: serde_json::Value,
}

/// One dense layer for inference: weights transposed to (in, out), contiguous.
#[derive(Clone, Debug)]
struct Dense {
    w_t: Tensor,
    b: Tensor,
}

/// A trained ensemble with its normalisation, ready for batched inference.
#[derive(Clone, Debug)]
pub struct Net {
    /// Its metadata.
    pub meta: ModelMeta,
    members: Vec<Vec<Dense>>,
    in_mean: Tensor,
    in_inv_std: Tensor,
    out_mean: Tensor,
    out_std: Tensor,
}

/// The tensor names of member `m`, layer `l`.
pub(crate) fn layer_names(m: usize, l: usize) -> (String, String) {
    (format!("m{m}.l{l}.weight"), format!("m{m}.l{l}.bias"))
}

/// The layer sizes (in, out) of a network of `kind`.
pub(crate) fn layer_dims(kind: ModelKind, net: &NetConfig) -> Vec<(usize, usize)> {
    let mut dims = Vec::new();
    let mut w = kind.in_dim();
    for &h in &net.hidden {
        dims.push((w, h));
        w = h;
    }
    dims.push((w, kind.out_dim()));
    dims
}

impl Net {
    /// Builds a network from named tensors (as trained: weights (out, in)) and its metadata.
    pub fn from_tensors(
        meta: ModelMeta,
        tensors: &HashMap<String, Tensor>,
        origin: &Path,
    ) -> Result<Self, LearnError> {
        let dev = Device::Cpu;
        if meta.net.ensemble == 0 {
            return Err(model_err(origin, "ensemble size is 0"));
        }
        let (ki, ko) = (meta.kind.in_dim(), meta.kind.out_dim());
        if meta.input.mean.len() != ki
            || meta.input.std.len() != ki
            || meta.output.mean.len() != ko
            || meta.output.std.len() != ko
        {
            return Err(model_err(
                origin,
                format!(
                    "normalisation sizes do not match a {:?} model ({ki} in, {ko} out)",
                    meta.kind
                ),
            ));
        }
        let dims = layer_dims(meta.kind, &meta.net);
        let mut members = Vec::with_capacity(meta.net.ensemble);
        for m in 0..meta.net.ensemble {
            let mut layers = Vec::with_capacity(dims.len());
            for (l, &(i, o)) in dims.iter().enumerate() {
                let (wn, bn) = layer_names(m, l);
                let get = |name: &str, shape: &[usize]| -> Result<Tensor, LearnError> {
                    let t = tensors
                        .get(name)
                        .ok_or_else(|| model_err(origin, format!("tensor {name} is missing")))?;
                    if t.dims() != shape {
                        return Err(model_err(
                            origin,
                            format!(
                                "tensor {name} has shape {:?}, the metadata says {shape:?}",
                                t.dims()
                            ),
                        ));
                    }
                    if t.dtype() != DType::F32 {
                        return Err(model_err(origin, format!("tensor {name} is not f32")));
                    }
                    Ok(t.clone())
                };
                let w = get(&wn, &[o, i])?;
                let b = get(&bn, &[o])?;
                let finite = w
                    .flatten_all()?
                    .to_vec1::<f32>()?
                    .iter()
                    .chain(b.to_vec1::<f32>()?.iter())
                    .all(|v| v.is_finite());
                if !finite {
                    return Err(model_err(
                        origin,
                        format!("layer {l} holds NaN or infinity"),
                    ));
                }
                layers.push(Dense {
                    w_t: w.t()?.contiguous()?,
                    b: b.reshape((1, o))?,
                });
            }
            members.push(layers);
        }
        let row = |v: &[f32]| Tensor::from_slice(v, (1, v.len()), &dev);
        let inv: Vec<f32> = meta.input.std.iter().map(|s| 1.0 / s).collect();
        Ok(Net {
            in_mean: row(&meta.input.mean)?,
            in_inv_std: row(&inv)?,
            out_mean: row(&meta.output.mean)?,
            out_std: row(&meta.output.std)?,
            members,
            meta,
        })
    }

    /// Loads `<dir>/<kind>.json` and `<dir>/<kind>.safetensors`.
    pub fn load(dir: &Path, kind: ModelKind) -> Result<Self, LearnError> {
        let meta_path = dir.join(format!("{}.json", kind.stem()));
        let text = std::fs::read_to_string(&meta_path).map_err(|source| LearnError::Io {
            path: meta_path.clone(),
            source,
        })?;
        let meta: ModelMeta = serde_json::from_str(&text).map_err(|e| model_err(&meta_path, e))?;
        if meta.kind != kind {
            return Err(model_err(
                &meta_path,
                format!("holds a {:?} model, expected {:?}", meta.kind, kind),
            ));
        }
        if meta.format != 1 {
            return Err(model_err(
                &meta_path,
                format!("format {} is not supported (1 is)", meta.format),
            ));
        }
        let wpath = dir.join(format!("{}.safetensors", kind.stem()));
        let bytes = std::fs::read(&wpath).map_err(|source| LearnError::Io {
            path: wpath.clone(),
            source,
        })?;
        let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
            .map_err(|e| model_err(&wpath, format!("not a valid safetensors file: {e}")))?;
        Net::from_tensors(meta, &tensors, &wpath)
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.meta.kind.in_dim()
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.meta.kind.out_dim()
    }

    /// Predicts raw outputs for raw inputs `x` of shape (n, in_dim).
    pub fn predict(&self, x: &Tensor) -> Result<Tensor, LearnError> {
        let xn = x
            .broadcast_sub(&self.in_mean)?
            .broadcast_mul(&self.in_inv_std)?;
        let mut sum: Option<Tensor> = None;
        for layers in &self.members {
            let mut h = xn.clone();
            let last = layers.len() - 1;
            for (l, d) in layers.iter().enumerate() {
                h = h.matmul(&d.w_t)?.broadcast_add(&d.b)?;
                if l < last {
                    h = h.relu()?;
                }
            }
            sum = Some(match sum {
                None => h,
                Some(s) => (s + h)?,
            });
        }
        let mut y = sum.expect("at least one member");
        if self.members.len() > 1 {
            y = (y / self.members.len() as f64)?;
        }
        Ok(y.broadcast_mul(&self.out_std)?
            .broadcast_add(&self.out_mean)?)
    }

    /// [`Net::predict`] on rows of plain floats (row-major, `in_dim` wide).
    pub fn predict_rows(&self, rows: &[f32]) -> Result<Vec<f32>, LearnError> {
        let n = rows.len() / self.in_dim();
        let x = Tensor::from_slice(rows, (n, self.in_dim()), &Device::Cpu)?;
        Ok(self.predict(&x)?.flatten_all()?.to_vec1::<f32>()?)
    }

    /// Multiply–add operations of one prediction per row, as FLOPs (2 · in · out per layer).
    pub fn flops_per_row(&self) -> u64 {
        layer_dims(self.meta.kind, &self.meta.net)
            .iter()
            .map(|&(i, o)| 2 * (i * o) as u64)
            .sum::<u64>()
            * self.members.len() as u64
    }
}

/// The three models of a folder, as the BC and MBOP controllers use them.
#[derive(Clone, Debug)]
pub struct ModelSet {
    /// Folder.
    pub dir: PathBuf,
    /// BC policy.
    pub policy: Net,
    /// Dynamics (absent for a BC-only folder).
    pub dynamics: Option<Net>,
    /// Value (absent for a BC-only folder).
    pub value: Option<Net>,
}

impl ModelSet {
    /// Loads the policy and, when present, the dynamics and value of `dir`.
    pub fn load(dir: &Path) -> Result<Self, LearnError> {
        if !dir.is_dir() {
            return Err(LearnError::Io {
                path: dir.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "model folder not found"),
            });
        }
        let opt = |k: ModelKind| -> Result<Option<Net>, LearnError> {
            if dir.join(format!("{}.json", k.stem())).exists() {
                Net::load(dir, k).map(Some)
            } else {
                Ok(None)
            }
        };
        let set = ModelSet {
            dir: dir.to_path_buf(),
            policy: Net::load(dir, ModelKind::Policy)?,
            dynamics: opt(ModelKind::Dynamics)?,
            value: opt(ModelKind::Value)?,
        };
        for n in [&set.dynamics, &set.value].into_iter().flatten() {
            if (n.meta.action_scale - set.policy.meta.action_scale).abs() > 1e-6 {
                return Err(model_err(
                    dir,
                    format!(
                        "{:?} model's action scale {} differs from the policy's {}",
                        n.meta.kind, n.meta.action_scale, set.policy.meta.action_scale
                    ),
                ));
            }
        }
        Ok(set)
    }

    /// The dynamics and value models MBOP needs, or an error naming what is missing.
    pub fn mbop(&self) -> Result<(&Net, &Net), LearnError> {
        match (&self.dynamics, &self.value) {
            (Some(d), Some(v)) => Ok((d, v)),
            _ => Err(model_err(
                &self.dir,
                "MBOP needs dynamics.json/.safetensors and value.json/.safetensors here",
            )),
        }
    }
}
