//! The training step: forward, backward and AdamW over flat buffers, in a handful of passes.
//!
//! [`FusedTrainer`] trains the ReLU MLP ensembles of [`super::train::TrainNet`] with the same
//! mathematics as candle-nn's `Linear` layers under candle's autograd, the summed per-member
//! MSE loss and AdamW (decoupled weight decay, bias-corrected moments, β₁ = 0.9,
//! β₂ = 0.999, ε = 1e-8, PyTorch's defaults). What differs is the number of passes over memory:
//!
//! * a layer's forward product is one `gemm` call into a destination pre-filled with the bias
//!   (so the bias costs no pass of its own), and ReLU runs in place;
//! * the weight gradient dZᵀ·A and the input gradient dZ·W are one `gemm` call each, reading
//!   the transposes through strides (no transposed copies);
//! * ReLU's backward and the bias gradient are one pass; AdamW is one pass per parameter.
//!
//! candle's autograd spends most of a step elsewhere: per-op passes over 512 × 500 tensors
//! (bias, ReLU and their backward, about 15 tensor ops per parameter in AdamW), each
//! allocating its result (`cargo bench --bench learn` prints both side by side).
//!
//! **State.** The weights live here during training and are written to the [`TrainNet`]'s
//! variables ([`FusedTrainer::write_to`]) before each evaluation and save. The moments and
//! the step count can be saved beside the weights and loaded again
//! ([`FusedTrainer::state_tensors`], [`FusedTrainer::load_state`]), so a training run killed
//! at any moment and resumed from its last checkpoint continues exactly as the uninterrupted
//! run would have and writes byte-identical models. The names of the moments in a checkpoint
//! (`adamw.m.<param>`, `adamw.v.<param>`) are those of earlier engines, whose checkpoints
//! resume here.
//!
//! **Threads.** The products use `gemm`'s own parallelism over the same thread count as
//! candle's (`RAYON_NUM_THREADS`, else every core), as candle's training did.

use super::train::TrainNet;
use super::{LearnError, layer_names};
use candle_core::{Device, Tensor};
use std::collections::HashMap;

/// Tensor-name prefixes of the moments in a checkpoint.
const M_PREFIX: &str = "adamw.m.";
const V_PREFIX: &str = "adamw.v.";

/// One parameter tensor with its gradient and moments, flat and row-major.
#[derive(Clone, Debug)]
struct Param {
    name: String,
    theta: Vec<f32>,
    grad: Vec<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Param {
    fn new(name: String, theta: Vec<f32>) -> Self {
        let n = theta.len();
        Param {
            name,
            theta,
            grad: vec![0.0; n],
            m: vec![0.0; n],
            v: vec![0.0; n],
        }
    }
}

/// One layer: weight (out × in, as candle-nn stores it) and bias (out).
#[derive(Clone, Debug)]
struct Layer {
    w: Param,
    b: Param,
    inp: usize,
    out: usize,
}

/// The AdamW constants of one step, as f32 (candle's affine ops cast them so).
#[derive(Clone, Copy, Debug)]
struct AdamStep {
    b1: f32,
    one_b1: f32,
    b2: f32,
    one_b2: f32,
    scale_m: f32,
    scale_v: f32,
    eps: f32,
    decay: f32,
    lr: f32,
}

impl AdamStep {
    /// `theta`, `m` and `v` updated from `grad` in one pass.
    fn apply(&self, p: &mut Param) {
        let s = *self;
        for (((t, m), v), &g) in p
            .theta
            .iter_mut()
            .zip(p.m.iter_mut())
            .zip(p.v.iter_mut())
            .zip(&p.grad)
        {
            let nm = *m * s.b1 + g * s.one_b1;
            let nv = *v * s.b2 + (g * g) * s.one_b2;
            let adjusted = (nm * s.scale_m) / ((nv * s.scale_v).sqrt() + s.eps);
            *t = *t * s.decay - adjusted * s.lr;
            *m = nm;
            *v = nv;
        }
    }
}

/// Trains one ensemble (see the module docs).
#[derive(Clone, Debug)]
pub struct FusedTrainer {
    /// Per member, its layers, first to last.
    members: Vec<Vec<Layer>>,
    step_t: u64,
    lr: f64,
    weight_decay: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    /// Per layer, its output for the current batch (after ReLU for hidden layers).
    acts: Vec<Vec<f32>>,
    /// Gradient with respect to the current layer's output, and the scratch of the next one.
    dz: Vec<f32>,
    da: Vec<f32>,
}

/// The `gemm` parallelism candle's own products use (looked up once: candle reads it from
/// the system on every call).
fn parallelism() -> gemm::Parallelism {
    static THREADS: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    let n = *THREADS.get_or_init(candle_core::utils::get_num_threads);
    if n > 1 {
        gemm::Parallelism::Rayon(n)
    } else {
        gemm::Parallelism::None
    }
}

/// A matrix operand: its buffer and its column and row strides (elements).
struct Operand<'a> {
    buf: &'a [f32],
    cs: usize,
    rs: usize,
}

impl<'a> Operand<'a> {
    /// A row-major matrix `width` columns wide.
    fn row_major(buf: &'a [f32], width: usize) -> Self {
        Operand {
            buf,
            cs: 1,
            rs: width,
        }
    }

    /// The transpose of a row-major matrix `width` columns wide: its element (i, j) is
    /// `buf[j·width + i]`.
    fn transposed(buf: &'a [f32], width: usize) -> Self {
        Operand {
            buf,
            cs: width,
            rs: 1,
        }
    }

    /// Whether every element of a `rows × cols` matrix lies inside the buffer.
    fn holds(&self, rows: usize, cols: usize) -> bool {
        rows == 0 || cols == 0 || (rows - 1) * self.rs + (cols - 1) * self.cs < self.buf.len()
    }
}

/// `dst (m × n, row-major) = [dst +] lhs (m × k) · rhs (k × n)`, through `gemm`; `add` keeps
/// what `dst` holds and adds the product to it.
fn product(m: usize, n: usize, k: usize, dst: &mut [f32], add: bool, lhs: Operand, rhs: Operand) {
    assert!(
        dst.len() == m * n && lhs.holds(m, k) && rhs.holds(k, n),
        "operand shapes"
    );
    // SAFETY: every element gemm reads or writes lies inside its buffer (checked above, the
    // strides being non-negative), and `dst`, a distinct &mut, aliases neither input.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            add,
            lhs.buf.as_ptr(),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.buf.as_ptr(),
            rhs.cs as isize,
            rhs.rs as isize,
            if add { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            parallelism(),
        );
    }
}

/// `z (rows × out) += a (rows × inp) · wᵀ`, with `w` out × inp.
fn forward_mm(a: &[f32], w: &[f32], rows: usize, inp: usize, out: usize, z: &mut [f32]) {
    let (lhs, rhs) = (Operand::row_major(a, inp), Operand::transposed(w, inp));
    product(rows, out, inp, z, true, lhs, rhs);
}

/// `gw (out × inp) = dzᵀ (out × rows) · a (rows × inp)`.
fn weight_grad_mm(dz: &[f32], a: &[f32], rows: usize, inp: usize, out: usize, gw: &mut [f32]) {
    let (lhs, rhs) = (Operand::transposed(dz, out), Operand::row_major(a, inp));
    product(out, inp, rows, gw, false, lhs, rhs);
}

/// `da (rows × inp) = dz (rows × out) · w (out × inp)`.
fn input_grad_mm(dz: &[f32], w: &[f32], rows: usize, inp: usize, out: usize, da: &mut [f32]) {
    let (lhs, rhs) = (Operand::row_major(dz, out), Operand::row_major(w, inp));
    product(rows, inp, out, da, false, lhs, rhs);
}

/// Reads a variable of `net` as a flat vector.
fn read_var(net: &TrainNet, name: &str) -> Result<Vec<f32>, LearnError> {
    let data = net.vars.data().lock().expect("varmap lock");
    let var = data
        .get(name)
        .ok_or_else(|| LearnError::Input(format!("the network has no variable {name}")))?;
    Ok(var.as_tensor().flatten_all()?.to_vec1::<f32>()?)
}

impl FusedTrainer {
    /// A trainer starting from `net`'s current weights, with zero moments.
    pub fn new(net: &TrainNet, lr: f64, weight_decay: f64) -> Result<Self, LearnError> {
        let mut members = Vec::new();
        for m in 0..net.ensemble() {
            let mut layers = Vec::new();
            for (l, &(inp, out)) in net.layer_dims().iter().enumerate() {
                let (wn, bn) = layer_names(m, l);
                let w = read_var(net, &wn)?;
                let b = read_var(net, &bn)?;
                assert_eq!((w.len(), b.len()), (out * inp, out), "layer shape of {wn}");
                layers.push(Layer {
                    w: Param::new(wn, w),
                    b: Param::new(bn, b),
                    inp,
                    out,
                });
            }
            members.push(layers);
        }
        let n_layers = members.first().map_or(0, Vec::len);
        Ok(FusedTrainer {
            members,
            step_t: 0,
            lr,
            weight_decay,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            acts: vec![Vec::new(); n_layers],
            dz: Vec::new(),
            da: Vec::new(),
        })
    }

    /// Sets the learning rate of the next steps.
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.step_t
    }

    /// The loss of `x` (rows × in) against `y` (rows × out), both standardised, and every
    /// parameter's gradient, left in the parameters.
    fn loss_and_grads(&mut self, x: &[f32], y: &[f32], rows: usize) -> f64 {
        let mut total = 0f64;
        let FusedTrainer {
            members,
            acts,
            dz,
            da,
            ..
        } = self;
        for layers in members.iter_mut() {
            // Forward.
            for (l, layer) in layers.iter().enumerate() {
                let (done, rest) = acts.split_at_mut(l);
                let a: &[f32] = if l == 0 { x } else { &done[l - 1] };
                let z = &mut rest[0];
                z.clear();
                for _ in 0..rows {
                    z.extend_from_slice(&layer.b.theta);
                }
                forward_mm(a, &layer.w.theta, rows, layer.inp, layer.out, z);
                if l + 1 < layers.len() {
                    for v in z.iter_mut() {
                        // NaN stays NaN, as in candle's relu; a select, not a branch (the
                        // sign is a coin toss, so a branch mispredicts half the time).
                        *v = if *v < 0.0 { 0.0 } else { *v };
                    }
                }
            }
            // The loss and its gradient: mean over every output entry, per member.
            let last = layers.len() - 1;
            let o = &acts[last];
            let count = o.len();
            assert_eq!(y.len(), count, "targets: rows × outputs");
            let scale = 2.0 / count as f32;
            dz.clear();
            let mut sq = 0f64;
            for (&p, &t) in o.iter().zip(y) {
                let d = p - t;
                sq += (d * d) as f64;
                dz.push(d * scale);
            }
            total += sq / count as f64;
            // Backward.
            for l in (0..layers.len()).rev() {
                let layer = &mut layers[l];
                let a: &[f32] = if l == 0 { x } else { &acts[l - 1] };
                weight_grad_mm(dz, a, rows, layer.inp, layer.out, &mut layer.w.grad);
                let gb = &mut layer.b.grad;
                gb.iter_mut().for_each(|g| *g = 0.0);
                for r in dz.chunks_exact(layer.out) {
                    for (g, d) in gb.iter_mut().zip(r) {
                        *g += d;
                    }
                }
                if l > 0 {
                    da.clear();
                    da.resize(rows * layer.inp, 0.0);
                    input_grad_mm(dz, &layer.w.theta, rows, layer.inp, layer.out, da);
                    // ReLU's backward: the input's gradient passes where its output is > 0.
                    for (g, &h) in da.iter_mut().zip(&acts[l - 1]) {
                        *g = if h > 0.0 { *g } else { 0.0 };
                    }
                    std::mem::swap(dz, da);
                }
            }
        }
        total
    }

    /// One AdamW step on `x` (rows × in) and `y` (rows × out), standardised; returns the
    /// loss before the step (summed over members, as [`TrainNet::loss`]). Panics if the
    /// buffers are not of those sizes.
    pub fn step(&mut self, x: &[f32], y: &[f32], rows: usize) -> f32 {
        let loss = self.loss_and_grads(x, y, rows);
        self.step_t += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let s = AdamStep {
            b1: b1 as f32,
            one_b1: (1.0 - b1) as f32,
            b2: b2 as f32,
            one_b2: (1.0 - b2) as f32,
            scale_m: (1f64 / (1f64 - b1.powi(self.step_t as i32))) as f32,
            scale_v: (1f64 / (1f64 - b2.powi(self.step_t as i32))) as f32,
            eps: self.eps as f32,
            decay: (1f64 - self.lr * self.weight_decay) as f32,
            lr: self.lr as f32,
        };
        for layer in self.members.iter_mut().flatten() {
            s.apply(&mut layer.w);
            s.apply(&mut layer.b);
        }
        loss as f32
    }

    /// Every parameter with its shape (a weight is out × in, a bias out).
    fn params(&self) -> Vec<(&Param, Vec<usize>)> {
        let mut out = Vec::new();
        for l in self.members.iter().flatten() {
            out.push((&l.w, vec![l.out, l.inp]));
            out.push((&l.b, vec![l.out]));
        }
        out
    }

    /// Writes the current weights into `net`'s variables (before it is evaluated or saved).
    pub fn write_to(&self, net: &TrainNet) -> Result<(), LearnError> {
        let data = net.vars.data().lock().expect("varmap lock");
        for (p, shape) in self.params() {
            let var = data.get(&p.name).ok_or_else(|| {
                LearnError::Input(format!("the network has no variable {}", p.name))
            })?;
            var.set(&Tensor::from_slice(&p.theta, shape, &Device::Cpu)?)?;
        }
        Ok(())
    }

    /// The moments as named tensors, to be saved with the weights of a checkpoint.
    pub fn state_tensors(&self) -> Result<HashMap<String, Tensor>, LearnError> {
        let mut out = HashMap::new();
        for (p, shape) in self.params() {
            for (prefix, buf) in [(M_PREFIX, &p.m), (V_PREFIX, &p.v)] {
                out.insert(
                    format!("{prefix}{}", p.name),
                    Tensor::from_slice(buf, shape.clone(), &Device::Cpu)?,
                );
            }
        }
        Ok(out)
    }

    /// Restores the weights and the moments from a checkpoint's tensors and the step count
    /// `steps`; every one must be present with its parameter's shape (the error says which
    /// is not).
    pub fn load_state(
        &mut self,
        tensors: &HashMap<String, Tensor>,
        steps: u64,
    ) -> Result<(), String> {
        for l in self.members.iter_mut().flatten() {
            let shapes = [vec![l.out, l.inp], vec![l.out]];
            for (p, shape) in [&mut l.w, &mut l.b].into_iter().zip(shapes) {
                for (prefix, buf) in [
                    ("", &mut p.theta),
                    (M_PREFIX, &mut p.m),
                    (V_PREFIX, &mut p.v),
                ] {
                    let key = format!("{prefix}{}", p.name);
                    let what = if prefix.is_empty() {
                        "weight"
                    } else {
                        "optimiser state"
                    };
                    let t = tensors
                        .get(&key)
                        .ok_or_else(|| format!("the {what} {key} is missing"))?;
                    if t.dims() != shape.as_slice() {
                        return Err(format!(
                            "the {what} {key} has shape {:?}, the parameter {:?}",
                            t.dims(),
                            shape
                        ));
                    }
                    let vals = t
                        .flatten_all()
                        .and_then(|t| t.to_vec1::<f32>())
                        .map_err(|e| format!("{key}: {e}"))?;
                    buf.copy_from_slice(&vals);
                }
            }
        }
        self.step_t = steps;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::{ModelKind, NetConfig};
    use crate::observation::ObsVersion;
    use rand::{RngExt, SeedableRng};

    /// A two-member ensemble with two hidden layers.
    fn small_net() -> TrainNet {
        let cfg = NetConfig {
            hidden: vec![24, 16],
            ensemble: 2,
        };
        TrainNet::new(ModelKind::Dynamics, &cfg, ObsVersion::V1).expect("net")
    }

    /// [`small_net`] and a batch of 37 rows.
    fn setup() -> (TrainNet, Vec<f32>, Vec<f32>, usize) {
        let v = ObsVersion::V1;
        let net = small_net();
        let rows = 37;
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(5);
        let x: Vec<f32> = (0..rows * ModelKind::Dynamics.in_dim(v))
            .map(|_| rng.random_range(-2.0..2.0))
            .collect();
        let y: Vec<f32> = (0..rows * ModelKind::Dynamics.out_dim(v))
            .map(|_| rng.random_range(-1.5..1.5))
            .collect();
        (net, x, y, rows)
    }

    fn close(a: &[f32], b: &[f32], what: &str) {
        assert_eq!(a.len(), b.len(), "{what}: length");
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
        for (i, (p, q)) in a.iter().zip(b).enumerate() {
            assert!(
                (p - q).abs() <= 2e-5 * scale,
                "{what}[{i}]: fused {p}, candle {q} (largest |value| {scale})"
            );
        }
    }

    fn tensors(x: &[f32], y: &[f32], rows: usize) -> (Tensor, Tensor) {
        let v = ObsVersion::V1;
        (
            Tensor::from_slice(x, (rows, ModelKind::Dynamics.in_dim(v)), &Device::Cpu).unwrap(),
            Tensor::from_slice(y, (rows, ModelKind::Dynamics.out_dim(v)), &Device::Cpu).unwrap(),
        )
    }

    #[test]
    fn loss_and_gradients_are_candles_autograd() {
        let (net, x, y, rows) = setup();
        let (xt, yt) = tensors(&x, &y, rows);
        let loss = net.loss(&xt, &yt).unwrap();
        let grads = loss.backward().unwrap();
        let mut fused = FusedTrainer::new(&net, 1e-3, 1e-4).unwrap();
        let l = fused.loss_and_grads(&x, &y, rows);
        let want = loss.to_scalar::<f32>().unwrap();
        assert!(
            (l as f32 - want).abs() <= 1e-5 * want.abs(),
            "loss: fused {l}, candle {want}"
        );
        let data = net.vars.data().lock().unwrap();
        let mut checked = 0;
        for layer in fused.members.iter().flatten() {
            for p in [&layer.w, &layer.b] {
                let var = &data[&p.name];
                let g = grads.get(var.as_tensor()).expect("candle has a gradient");
                let g = g.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                close(&p.grad, &g, &p.name);
                checked += 1;
            }
        }
        // 2 members × 3 layers × (weight, bias).
        assert_eq!(checked, 12);
    }

    #[test]
    fn steps_are_adamw_on_candles_gradients() {
        // The reference: candle's autograd, then AdamW written out on tensors.
        let (net, x, y, rows) = setup();
        let reference = small_net();
        FusedTrainer::new(&net, 0.0, 0.0)
            .unwrap()
            .write_to(&reference)
            .unwrap();
        let (lr, wd) = (3e-3, 1e-2);
        let mut fused = FusedTrainer::new(&net, lr, wd).unwrap();
        let data = reference.vars.data().lock().unwrap().clone();
        let mut moments: HashMap<String, (Tensor, Tensor)> = data
            .iter()
            .map(|(k, v)| {
                let z = v.as_tensor().zeros_like().unwrap();
                (k.clone(), (z.clone(), z))
            })
            .collect();
        let (xt, yt) = tensors(&x, &y, rows);
        for t in 1..=4i32 {
            fused.step(&x, &y, rows);
            let grads = reference.loss(&xt, &yt).unwrap().backward().unwrap();
            for (name, var) in &data {
                let g = grads.get(var.as_tensor()).unwrap();
                let (m, v) = moments.get_mut(name).unwrap();
                *m = ((&*m * 0.9).unwrap() + (g * 0.1).unwrap()).unwrap();
                *v = ((&*v * 0.999).unwrap() + (g.sqr().unwrap() * 0.001).unwrap()).unwrap();
                let m_hat = (&*m * (1.0 / (1.0 - 0.9f64.powi(t)))).unwrap();
                let v_hat = (&*v * (1.0 / (1.0 - 0.999f64.powi(t)))).unwrap();
                let adj = (m_hat / (v_hat.sqrt().unwrap() + 1e-8).unwrap()).unwrap();
                let next =
                    ((var.as_tensor() * (1.0 - lr * wd)).unwrap() - (adj * lr).unwrap()).unwrap();
                var.set(&next).unwrap();
            }
        }
        assert_eq!(fused.steps(), 4);
        let after = small_net();
        fused.write_to(&after).unwrap();
        let got = after.tensors();
        let want = reference.tensors();
        assert_eq!(got.len(), want.len());
        for (name, w) in &want {
            let w = w.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let g = got[name].flatten_all().unwrap().to_vec1::<f32>().unwrap();
            close(&g, &w, name);
        }
    }

    #[test]
    fn a_saved_state_resumes_to_the_same_weights() {
        let (net, x, y, rows) = setup();
        let mut a = FusedTrainer::new(&net, 1e-3, 1e-4).unwrap();
        for _ in 0..3 {
            a.step(&x, &y, rows);
        }
        let mut saved = a.state_tensors().unwrap();
        a.write_to(&net).unwrap();
        saved.extend(net.tensors());
        let mut b = FusedTrainer::new(&net, 1e-3, 1e-4).unwrap();
        b.load_state(&saved, a.steps()).unwrap();
        for _ in 0..3 {
            assert_eq!(
                a.step(&x, &y, rows).to_bits(),
                b.step(&x, &y, rows).to_bits()
            );
        }
        for (p, q) in a.members.iter().flatten().zip(b.members.iter().flatten()) {
            assert_eq!(p.w.theta, q.w.theta, "{}", p.w.name);
            assert_eq!(p.b.v, q.b.v, "{}", p.b.name);
        }
        // A missing moment is named.
        saved.remove("adamw.v.m1.l2.bias");
        let err = b.load_state(&saved, 3).unwrap_err();
        assert!(err.contains("adamw.v.m1.l2.bias"), "{err}");
    }
}
