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
//! Inference uses [`Net::predict_rows`] on one batch for every aircraft flown by the same
//! model; each layer is one augmented matrix (bias and normalisation folded in), multiplied
//! with `gemm` so that a row's output never depends on the batch it is in (whole chunks where
//! `gemm` sums a row the same way for any number of rows, else blocks of exactly [`BLOCK`]
//! rows), with gemm's own choice of kernels or, with `DEADSTICK_MATMUL=fma`, its AVX2/FMA
//! kernels by name, the same bits on every x86-64 CPU ([`MatmulKernels`]). Training
//! ([`train`]) steps with [`fused::FusedTrainer`]: each layer's
//! products are `gemm` calls and everything else is fused into a few passes.

mod config;
mod data;
pub mod fused;
pub mod mbop;
pub mod train;

use crate::observation::ObsVersion;
use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

pub use mbop::{MbopParams, trajopt};
pub use train::{Imitate, Keep, LrSchedule, TrainConfig, train};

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

    /// Input width for observations of version `v`.
    pub fn in_dim(self, v: ObsVersion) -> usize {
        match self {
            ModelKind::Dynamics => v.dim() + 1,
            _ => v.dim(),
        }
    }

    /// Output width for observations of version `v` (the dynamics: the state change of
    /// [`ObsVersion::delta_dim`] and the reward).
    pub fn out_dim(self, v: ObsVersion) -> usize {
        match self {
            ModelKind::Dynamics => v.delta_dim() + 1,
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

/// The largest ensemble a model may have.
pub const MAX_ENSEMBLE: usize = 64;
/// The widest hidden layer a model may have.
pub const MAX_WIDTH: usize = 65_536;
/// The most hidden layers a model may have.
pub const MAX_LAYERS: usize = 32;

impl NetConfig {
    /// Checks the sizes (before anything is allocated for them); the error says which.
    pub fn check(&self) -> Result<(), String> {
        if !(1..=MAX_ENSEMBLE).contains(&self.ensemble) {
            return Err(format!(
                "ensemble {} must be 1 to {MAX_ENSEMBLE}",
                self.ensemble
            ));
        }
        if self.hidden.len() > MAX_LAYERS {
            return Err(format!(
                "{} hidden layers: at most {MAX_LAYERS}",
                self.hidden.len()
            ));
        }
        if let Some(w) = self.hidden.iter().find(|w| !(1..=MAX_WIDTH).contains(*w)) {
            return Err(format!("hidden layer width {w} must be 1 to {MAX_WIDTH}"));
        }
        Ok(())
    }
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
    /// Observation version the model reads ([`crate::observation::OBS_VERSION`]; files
    /// written before it was recorded read version 1).
    #[serde(default = "obs_v1")]
    pub observation_version: u32,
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

impl ModelMeta {
    /// The observation version it reads, or why this engine cannot read it.
    pub fn obs(&self) -> Result<ObsVersion, String> {
        ObsVersion::from_number(self.observation_version).ok_or_else(|| {
            format!(
                "reads observation version {}, which this engine does not know (it knows 1, 2 and 3)",
                self.observation_version
            )
        })
    }
}

/// Rows per inference block: every matrix product of [`Net`]'s inference has a whole number
/// of blocks of rows (the last block of a batch is padded with zero rows), and a layer whose
/// products could depend on the number of rows is multiplied a block at a time, so a row's
/// output does not depend on the batch it is in (see [`Net`]). 50 divides MBOP's default
/// N = 100, so one aircraft's decision pads nothing (64 padded it to 128 rows: 0.79× the numpy
/// peer at B = 1 against 1.23× with 50).
pub const BLOCK: usize = 50;

/// A trained ensemble with its normalisation, ready for batched inference.
///
/// For inference every layer is folded into one augmented matrix: the input standardisation
/// goes into the first layer, the output de-standardisation (and the ensemble mean's 1/K)
/// into the last, and each bias into an extra input row fed by a constant-one column. Hidden
/// layers also carry that constant column through to their output (ReLU keeps it at 1), so a
/// layer is a single `gemm` call plus an in-place ReLU, with no bias or normalisation passes.
///
/// **Batch invariance.** `gemm` picks its blocking and kernels from the shape of the product,
/// so the same row multiplied as part of 3 rows or of 3 000 can differ in its last bits; an
/// aircraft's decisions would then depend on how many others share its model (another
/// controller, condition or shard in the same run). Where that happens is known: a layer of
/// one output column (`gemm`'s horizontal kernels up to 256 rows, its matrix–vector kernels
/// above), a layer deeper than 512 inputs (its depth blocks depend on the rows), and a single
/// row. So every product has a whole number of [`BLOCK`]s of rows (zero rows pad the last),
/// the layers that allow it ([`Layer::whole`]: the hidden layers of every shipped model) are
/// multiplied for the whole chunk at once, so `gemm` packs their weights once per chunk, and
/// the others a block at a time. Products are single-threaded (callers run chunks or blocks
/// in parallel), and a row's output is bit for bit the same whatever else is in the batch and
/// whatever the thread count (tested, with batches past 256 rows and a layer deeper than
/// 512).
#[derive(Clone, Debug)]
pub struct Net {
    /// Its metadata.
    pub meta: ModelMeta,
    /// Per member, per layer: the augmented (in + 1) × (out [+ 1]) matrix.
    members: Vec<Vec<Layer>>,
}

/// One augmented layer, row-major.
#[derive(Clone, Debug)]
struct Layer {
    w: Vec<f32>,
    rows: usize,
    cols: usize,
}

/// Reusable activation buffers of [`Net::predict_aug_into`].
#[derive(Default, Debug)]
pub struct Scratch {
    x: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
}

/// Deepest layer (input rows of its augmented matrix) that `gemm` sums in one pass: its depth
/// block is `k.min(512)` for small products and at least 512 for the others, so up to 512
/// every product of a row sums its terms in the same order whatever the number of rows.
const ONE_PASS_DEPTH: usize = 512;

impl Layer {
    /// Whether a product with this layer gives a row the same bits whatever the number of
    /// rows (at least two): one depth pass ([`ONE_PASS_DEPTH`]), and two columns or more
    /// (with one, `gemm` takes its horizontal kernels up to 256 rows and its matrix–vector
    /// kernels above). Such layers are multiplied for a whole chunk at once, so `gemm` packs
    /// the weights once per chunk instead of once per [`BLOCK`]; the others a block at a time.
    fn whole(&self) -> bool {
        self.rows <= ONE_PASS_DEPTH && self.cols >= 2
    }
}

/// The matrix kernels inference multiplies with, chosen by the environment variable
/// [`MATMUL_ENV`] ([`matmul_kernels_from_env`]).
///
/// gemm picks its kernels at run time, and its AVX-512 and AVX2/FMA kernels sum a product's
/// terms in other orders, so by default a learned controller's outputs differ in their last
/// digits between CPUs with and without AVX-512, and its flights from there on. With
/// [`MatmulKernels::Fma`] every x86-64 CPU with AVX2 and FMA runs the same kernels and gives
/// the same bits: gemm sums a layer of up to 512 inputs in one pass whatever the CPU's caches
/// (deeper layers are split by the L1 cache's size, which CPUs differ in). The golden tests fly
/// with it, so one recorded file holds for every such machine. Training always uses gemm's
/// own choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MatmulKernels {
    /// gemm's choice for this CPU: AVX-512 where the CPU has it (with the crate's
    /// `avx512-matmul` feature, on by default), else AVX2/FMA, else scalar. The fastest.
    Native,
    /// gemm's AVX2/FMA kernels, by name, on any x86-64 CPU that has AVX2, FMA and F16C.
    Fma,
}

/// The environment variable that chooses [`MatmulKernels`]: `native` (the default, also when
/// it is unset or empty) or `fma`.
pub const MATMUL_ENV: &str = "DEADSTICK_MATMUL";

/// The kernels [`MATMUL_ENV`] asks for; an error naming the variable for another value, or for
/// `fma` on a CPU without AVX2, FMA and F16C. `engine` checks it before it runs anything.
pub fn matmul_kernels_from_env() -> Result<MatmulKernels, String> {
    matmul_kernels_from_env_value(&std::env::var(MATMUL_ENV).unwrap_or_default())
}

/// [`matmul_kernels_from_env`] for the variable's value `value`.
pub fn matmul_kernels_from_env_value(value: &str) -> Result<MatmulKernels, String> {
    match value {
        "" | "native" => Ok(MatmulKernels::Native),
        "fma" => {
            if fma_kernels_run_here() {
                Ok(MatmulKernels::Fma)
            } else {
                Err(format!("{MATMUL_ENV}=fma: {FMA_MISSING}"))
            }
        }
        other => Err(format!(
            "{MATMUL_ENV}={other:?}: expected \"native\" or \"fma\""
        )),
    }
}

/// Why [`MatmulKernels::Fma`] is refused on a CPU that cannot run it.
const FMA_MISSING: &str =
    "this CPU lacks the AVX2, FMA and F16C instructions of gemm's FMA kernels";

/// Whether this CPU runs gemm's AVX2/FMA kernels.
fn fma_kernels_run_here() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
            && std::arch::is_x86_feature_detected!("f16c")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The kernels of this process: the last [`set_matmul_kernels`], else
/// [`matmul_kernels_from_env`] (read once; a value it refuses counts as `native` here, and
/// `engine` refuses to start with it).
pub fn matmul_kernels() -> MatmulKernels {
    use std::sync::atomic::Ordering::Relaxed;
    match KERNELS.load(Relaxed) {
        NATIVE => MatmulKernels::Native,
        FMA => MatmulKernels::Fma,
        _ => {
            let k = matmul_kernels_from_env().unwrap_or(MatmulKernels::Native);
            // A set_matmul_kernels in between wins.
            let _ = KERNELS.compare_exchange(UNSET, code(k), Relaxed, Relaxed);
            matmul_kernels()
        }
    }
}

/// Makes inference use `kernels` from now on, whatever [`MATMUL_ENV`] says (the learn bench
/// times both); an error for [`MatmulKernels::Fma`] on a CPU that cannot run them.
pub fn set_matmul_kernels(kernels: MatmulKernels) -> Result<(), String> {
    if kernels == MatmulKernels::Fma && !fma_kernels_run_here() {
        return Err(FMA_MISSING.into());
    }
    KERNELS.store(code(kernels), std::sync::atomic::Ordering::Relaxed);
    Ok(())
}

/// [`matmul_kernels`]'s state: not yet read, or a choice.
static KERNELS: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(UNSET);
const UNSET: u8 = 0;
const NATIVE: u8 = 1;
const FMA: u8 = 2;

fn code(k: MatmulKernels) -> u8 {
    match k {
        MatmulKernels::Native => NATIVE,
        MatmulKernels::Fma => FMA,
    }
}

/// `dst = x · w` for the `m` rows of `x`, single-threaded, with [`matmul_kernels`].
fn gemm_rows(x: &[f32], m: usize, w: &Layer, dst: &mut [f32]) {
    assert_eq!(x.len(), m * w.rows, "product input size");
    assert_eq!(dst.len(), m * w.cols, "product output size");
    #[cfg(target_arch = "x86_64")]
    if matmul_kernels() == MatmulKernels::Fma {
        // SAFETY: as below; `matmul_kernels` is `Fma` only where the CPU runs the kernels.
        unsafe {
            gemm_fma(
                m,
                w.cols,
                w.rows,
                dst.as_mut_ptr(),
                w.cols as isize,
                x.as_ptr(),
                w.rows as isize,
                w.w.as_ptr(),
                w.cols as isize,
            );
        }
        return;
    }
    // SAFETY: `x` is m × rows, `w.w` rows × cols and `dst` m × cols, all row-major and
    // contiguous (checked above and by construction), and `dst` aliases neither input.
    unsafe {
        gemm::gemm(
            m,
            w.cols,
            w.rows,
            dst.as_mut_ptr(),
            1,
            w.cols as isize,
            false,
            x.as_ptr(),
            1,
            w.rows as isize,
            w.w.as_ptr(),
            1,
            w.cols as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// `dst (m × n) = lhs (m × k) · rhs (k × n)`, row-major with the given row strides, overwriting
/// `dst`, by gemm's AVX2/FMA kernels: the very instantiation `gemm::gemm` dispatches to on a
/// CPU without AVX-512 (`gemm_common::gemm_def!`'s `fma::gemm_basic`), called by name.
///
/// # Safety
/// The CPU must have AVX2, FMA and F16C; the buffers must hold the matrices; `dst` must alias
/// neither input.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
unsafe fn gemm_fma(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    dst_rs: isize,
    lhs: *const f32,
    lhs_rs: isize,
    rhs: *const f32,
    rhs_rs: isize,
) {
    use gemm_common::simd::MixedSimd;
    use gemm_f32::microkernel::fma::f32 as uk;
    // f32 lanes of a 256-bit register.
    const N: usize = 8;
    let simd = <gemm_common::simd::V3 as MixedSimd<f32, f32, f32, f32>>::try_new()
        .expect("the CPU runs gemm's FMA kernels");
    // SAFETY: the caller's.
    unsafe {
        gemm_common::gemm::gemm_basic_generic::<
            _,
            f32,
            N,
            { uk::MR_DIV_N * N },
            { uk::NR },
            { uk::MR_DIV_N },
            { uk::H_M },
            { uk::H_N },
        >(
            simd,
            m,
            n,
            k,
            dst,
            1,
            dst_rs,
            false,
            lhs,
            1,
            lhs_rs,
            rhs,
            1,
            rhs_rs,
            0.0,
            1.0,
            false,
            false,
            false,
            |a, b, c| a * b + c,
            &uk::UKR,
            &uk::H_UKR,
            false,
            gemm_common::Parallelism::None,
        );
    }
}

/// `dst = x · w` for a whole number of [`BLOCK`]s of rows of `x`, single-threaded: in one
/// product where the layer allows it ([`Layer::whole`]), else a block at a time. Either way
/// a row's output does not depend on the other rows.
fn product(x: &[f32], w: &Layer, dst: &mut Vec<f32>) {
    let m = x.len() / w.rows;
    assert!(
        m.is_multiple_of(BLOCK) && m * w.rows == x.len(),
        "whole blocks of input"
    );
    // gemm overwrites `dst` without reading it (`read_dst` false), so a buffer of the right
    // size is not cleared first.
    dst.resize(m * w.cols, 0.0);
    if w.whole() {
        gemm_rows(x, m, w, dst);
    } else {
        for (xb, db) in x.chunks(BLOCK * w.rows).zip(dst.chunks_mut(BLOCK * w.cols)) {
            gemm_rows(xb, BLOCK, w, db);
        }
    }
}

/// ReLU in place; NaN stays NaN (`f32::max` would hide it), so a broken model is caught. A
/// select, not a branch: an activation's sign is a coin toss, and the select vectorises.
fn relu(v: &mut [f32]) {
    for x in v {
        *x = if *x < 0.0 { 0.0 } else { *x };
    }
}

/// The augmented matrix of one layer (see [`Net`]): `w` is (out, in) row-major, `b` (out).
fn augment(w: &[f32], b: &[f32], i: usize, o: usize, carry_one: bool) -> Vec<f32> {
    let cols = o + carry_one as usize;
    let mut m = vec![0f32; (i + 1) * cols];
    for r in 0..i {
        for c in 0..o {
            m[r * cols + c] = w[c * i + r];
        }
    }
    m[i * cols..i * cols + o].copy_from_slice(b);
    if carry_one {
        m[i * cols + o] = 1.0;
    }
    m
}

fn obs_v1() -> u32 {
    1
}

/// The tensor names of member `m`, layer `l`.
pub(crate) fn layer_names(m: usize, l: usize) -> (String, String) {
    (format!("m{m}.l{l}.weight"), format!("m{m}.l{l}.bias"))
}

/// The layer sizes (in, out) of a network of `kind`.
pub(crate) fn layer_dims(kind: ModelKind, net: &NetConfig, v: ObsVersion) -> Vec<(usize, usize)> {
    let mut dims = Vec::new();
    let mut w = kind.in_dim(v);
    for &h in &net.hidden {
        dims.push((w, h));
        w = h;
    }
    dims.push((w, kind.out_dim(v)));
    dims
}

impl Net {
    /// Builds a network from named tensors (as trained: weights (out, in)) and its metadata.
    pub fn from_tensors(
        meta: ModelMeta,
        tensors: &HashMap<String, Tensor>,
        origin: &Path,
    ) -> Result<Self, LearnError> {
        if meta.net.ensemble == 0 {
            return Err(model_err(origin, "ensemble size is 0"));
        }
        let v = meta.obs().map_err(|m| model_err(origin, m))?;
        let (ki, ko) = (meta.kind.in_dim(v), meta.kind.out_dim(v));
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
        let dims = layer_dims(meta.kind, &meta.net, v);
        let last = dims.len() - 1;
        let mut members = Vec::with_capacity(meta.net.ensemble);
        for m in 0..meta.net.ensemble {
            let mut layers = Vec::with_capacity(dims.len());
            for (l, &(i, o)) in dims.iter().enumerate() {
                let (wn, bn) = layer_names(m, l);
                let get = |name: &str, shape: &[usize]| -> Result<Vec<f32>, LearnError> {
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
                    let v = t.detach().flatten_all()?.to_vec1::<f32>()?;
                    if !v.iter().all(|x| x.is_finite()) {
                        return Err(model_err(
                            origin,
                            format!("tensor {name} holds NaN or infinity"),
                        ));
                    }
                    Ok(v)
                };
                let mut w = get(&wn, &[o, i])?;
                let mut b = get(&bn, &[o])?;
                if l == 0 {
                    // (x − μ) / σ folded in: W' = W / σ, b' = b − W' μ.
                    for c in 0..o {
                        for r in 0..i {
                            w[c * i + r] /= meta.input.std[r];
                            b[c] -= w[c * i + r] * meta.input.mean[r];
                        }
                    }
                }
                if l == last {
                    // y · std + mean folded in (each member gives a whole prediction; the
                    // ensemble mean's 1 / K is applied to the sum).
                    for c in 0..o {
                        let sd = meta.output.std[c];
                        for r in 0..i {
                            w[c * i + r] *= sd;
                        }
                        b[c] = b[c] * sd + meta.output.mean[c];
                    }
                }
                let carry = l < last;
                let cols = o + carry as usize;
                layers.push(Layer {
                    w: augment(&w, &b, i, o, carry),
                    rows: i + 1,
                    cols,
                });
            }
            members.push(layers);
        }
        for (name, v, want) in [
            ("norm.in_mean", &meta.input.mean, ki),
            ("norm.in_std", &meta.input.std, ki),
            ("norm.out_mean", &meta.output.mean, ko),
            ("norm.out_std", &meta.output.std, ko),
        ] {
            // Files written by `engine train` carry the normalisation beside the weights too;
            // it must agree with the metadata.
            if let Some(t) = tensors.get(name) {
                let stored = t.flatten_all()?.to_vec1::<f32>()?;
                if stored.len() != want || stored.iter().zip(v.iter()).any(|(a, b)| a != b) {
                    return Err(model_err(
                        origin,
                        format!("{name} differs from the metadata's normalisation"),
                    ));
                }
            }
        }
        Ok(Net { members, meta })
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
        meta.obs().map_err(|m| model_err(&meta_path, m))?;
        if meta.format != 1 {
            return Err(model_err(
                &meta_path,
                format!("format {} is not supported (1 is)", meta.format),
            ));
        }
        meta.net.check().map_err(|m| model_err(&meta_path, m))?;
        let wpath = dir.join(format!("{}.safetensors", kind.stem()));
        let bytes = std::fs::read(&wpath).map_err(|source| LearnError::Io {
            path: wpath.clone(),
            source,
        })?;
        let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
            .map_err(|e| model_err(&wpath, format!("not a valid safetensors file: {e}")))?;
        Net::from_tensors(meta, &tensors, &wpath)
    }

    /// The observation version it reads.
    pub fn obs(&self) -> ObsVersion {
        self.meta.obs().expect("checked when the net was built")
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.meta.kind.in_dim(self.obs())
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.meta.kind.out_dim(self.obs())
    }

    /// Ensemble members K.
    pub fn members(&self) -> usize {
        self.members.len()
    }

    /// How many rows of `width` floats `x` holds, or an error saying what a row is.
    fn rows_of(&self, x: &[f32], width: usize, extra: &str) -> Result<usize, LearnError> {
        if x.len().is_multiple_of(width) {
            Ok(x.len() / width)
        } else {
            Err(LearnError::Input(format!(
                "{} inputs are not rows of {width} (a {:?} model's inputs{extra})",
                x.len(),
                self.meta.kind
            )))
        }
    }

    /// The mean output (`m` × out_dim) of `members` for the `m` input rows of `x1`, which end
    /// with a constant one (`m` × (in_dim + 1)), added to `out`, which must hold zeros. The
    /// rows are padded with zero rows to whole [`BLOCK`]s.
    fn rows_into(&self, members: &[Vec<Layer>], x1: &[f32], out: &mut [f32], s: &mut Scratch) {
        let d = self.in_dim() + 1;
        let o = self.out_dim();
        let m = x1.len() / d;
        s.x.clear();
        s.x.extend_from_slice(x1);
        s.x.resize(m.next_multiple_of(BLOCK) * d, 0.0);
        for layers in members {
            Self::member_rows(layers, s);
            for (y, v) in out[..m * o].iter_mut().zip(&s.a[..m * o]) {
                *y += v;
            }
        }
        if members.len() > 1 {
            let k = 1.0 / members.len() as f32;
            out[..m * o].iter_mut().for_each(|y| *y *= k);
        }
    }

    /// The mean output of `members` for rows that end with a constant one, single-threaded,
    /// into `out` (resized to `n` × out_dim).
    fn members_aug_into(
        &self,
        members: &[Vec<Layer>],
        x1: &[f32],
        out: &mut Vec<f32>,
        s: &mut Scratch,
    ) -> Result<(), LearnError> {
        let d = self.in_dim() + 1;
        let o = self.out_dim();
        let n = self.rows_of(x1, d, " and a one")?;
        out.clear();
        out.resize(n * o, 0.0);
        if n > 0 {
            self.rows_into(members, x1, out, s);
        }
        Ok(())
    }

    /// One member's outputs of the rows in `s.x` (whole blocks), into `s.a`.
    fn member_rows(layers: &[Layer], s: &mut Scratch) {
        product(&s.x, &layers[0], &mut s.a);
        for w in &layers[1..] {
            relu(&mut s.a);
            product(&s.a, w, &mut s.b);
            std::mem::swap(&mut s.a, &mut s.b);
        }
    }

    /// Like [`Net::predict_aug_into`], but the prediction of ensemble member `member` alone
    /// (MBOP's head per trajectory).
    pub fn predict_member_aug_into(
        &self,
        member: usize,
        x1: &[f32],
        out: &mut Vec<f32>,
        s: &mut Scratch,
    ) -> Result<(), LearnError> {
        if member >= self.members.len() {
            return Err(LearnError::Input(format!(
                "member {member} of an ensemble of {}",
                self.members.len()
            )));
        }
        self.members_aug_into(&self.members[member..=member], x1, out, s)
    }

    /// Outputs of rows that already end with a constant one (`n` × (in_dim + 1), row-major),
    /// single-threaded, into `out` (resized to `n` × out_dim). For callers that parallelise
    /// themselves (MBOP's trajectory chunks) and keep their buffers in `s`.
    pub fn predict_aug_into(
        &self,
        x1: &[f32],
        out: &mut Vec<f32>,
        s: &mut Scratch,
    ) -> Result<(), LearnError> {
        self.members_aug_into(&self.members, x1, out, s)
    }

    /// Raw outputs for raw input rows (row-major, `in_dim` wide), blocks in parallel on the
    /// rayon pool. Bit for bit the same for a row whatever the other rows (see [`Net`]).
    pub fn predict_rows(&self, rows: &[f32]) -> Result<Vec<f32>, LearnError> {
        use rayon::prelude::*;
        let di = self.in_dim();
        let n = self.rows_of(rows, di, "")?;
        let (d, o) = (di + 1, self.out_dim());
        let mut out = vec![0f32; n * o];
        out.par_chunks_mut(BLOCK * o)
            .zip(rows.par_chunks(BLOCK * di))
            .for_each_init(
                || (Scratch::default(), Vec::with_capacity(BLOCK * d)),
                |(s, x1), (ob, xb)| {
                    x1.clear();
                    for r in xb.chunks_exact(di) {
                        x1.extend_from_slice(r);
                        x1.push(1.0);
                    }
                    self.rows_into(&self.members, x1, ob, s);
                },
            );
        Ok(out)
    }

    /// Multiply–add operations of one prediction per row, as FLOPs (2 · in · out per layer).
    pub fn flops_per_row(&self) -> u64 {
        layer_dims(self.meta.kind, &self.meta.net, self.obs())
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
            if n.obs() != set.policy.obs() {
                return Err(model_err(
                    &dir.join(format!("{}.json", n.meta.kind.stem())),
                    format!(
                        "reads observation version {}, the policy in the same folder version {}: models of two versions cannot be mixed",
                        n.meta.observation_version, set.policy.meta.observation_version
                    ),
                ));
            }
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
