//! AdamW with checkpointable state.
//!
//! The same update as candle-nn's `AdamW` (decoupled weight decay, bias-corrected moments,
//! PyTorch's defaults β₁ = 0.9, β₂ = 0.999, ε = 1e-8), with the difference that its moment
//! estimates and step count can be saved beside the weights and loaded again. A training run
//! killed at any moment and resumed from its last checkpoint therefore continues exactly as
//! the uninterrupted run would have, and writes byte-identical models (candle-nn keeps its
//! moments private, so a resume with it restarts them at zero).

use super::LearnError;
use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use candle_nn::VarMap;
use std::collections::HashMap;

/// Tensor-name prefixes of the moments in a checkpoint.
const M_PREFIX: &str = "adamw.m.";
const V_PREFIX: &str = "adamw.v.";

/// AdamW over the variables of a [`VarMap`] (see the module docs).
pub struct AdamW {
    /// (name, parameter, first moment, second moment), by name.
    vars: Vec<(String, Var, Var, Var)>,
    /// Steps taken.
    step_t: u64,
    lr: f64,
    weight_decay: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

impl AdamW {
    /// An optimiser of every variable of `vars`, with zero moments.
    pub fn new(vars: &VarMap, lr: f64, weight_decay: f64) -> Result<Self, LearnError> {
        let data = vars.data().lock().expect("varmap lock");
        let mut names: Vec<&String> = data.keys().collect();
        names.sort();
        let mut out = Vec::with_capacity(names.len());
        for name in names {
            let var = data[name].clone();
            let m = Var::zeros(var.shape(), var.dtype(), var.device())?;
            let v = Var::zeros(var.shape(), var.dtype(), var.device())?;
            out.push((name.clone(), var, m, v));
        }
        Ok(AdamW {
            vars: out,
            step_t: 0,
            lr,
            weight_decay,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        })
    }

    /// Sets the learning rate of the next steps.
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// Back-propagates `loss` and takes one step.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<(), LearnError> {
        let grads = loss.backward()?;
        self.step(&grads)
    }

    fn step(&mut self, grads: &GradStore) -> Result<(), LearnError> {
        self.step_t += 1;
        let (b1, b2) = (self.beta1, self.beta2);
        let scale_m = 1f64 / (1f64 - b1.powi(self.step_t as i32));
        let scale_v = 1f64 / (1f64 - b2.powi(self.step_t as i32));
        let decay = 1f64 - self.lr * self.weight_decay;
        for (_, theta, m, v) in &self.vars {
            let Some(g) = grads.get(theta) else {
                continue;
            };
            let next_m = ((m.as_tensor() * b1)? + (g * (1.0 - b1))?)?;
            let next_v = ((v.as_tensor() * b2)? + (g.sqr()? * (1.0 - b2))?)?;
            let m_hat = (&next_m * scale_m)?;
            let v_hat = (&next_v * scale_v)?;
            let adjusted = (m_hat / (v_hat.sqrt()? + self.eps)?)?;
            let next_theta = ((theta.as_tensor() * decay)? - (adjusted * self.lr)?)?;
            m.set(&next_m)?;
            v.set(&next_v)?;
            theta.set(&next_theta)?;
        }
        Ok(())
    }

    /// The moments as named tensors, to be saved with the weights of a checkpoint.
    pub fn state_tensors(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::with_capacity(2 * self.vars.len());
        for (name, _, m, v) in &self.vars {
            out.insert(format!("{M_PREFIX}{name}"), m.as_tensor().clone());
            out.insert(format!("{V_PREFIX}{name}"), v.as_tensor().clone());
        }
        out
    }

    /// Restores the moments from a checkpoint's tensors and the step count `steps`; every
    /// moment must be present with its parameter's shape (the error says which is not).
    pub fn load_state(
        &mut self,
        tensors: &HashMap<String, Tensor>,
        steps: u64,
    ) -> Result<(), String> {
        for (name, theta, m, v) in &self.vars {
            for (prefix, var) in [(M_PREFIX, m), (V_PREFIX, v)] {
                let key = format!("{prefix}{name}");
                let t = tensors
                    .get(&key)
                    .ok_or_else(|| format!("the optimiser state {key} is missing"))?;
                if t.dims() != theta.dims() {
                    return Err(format!(
                        "the optimiser state {key} has shape {:?}, the parameter {:?}",
                        t.dims(),
                        theta.dims()
                    ));
                }
                var.set(t).map_err(|e| format!("{key}: {e}"))?;
            }
        }
        self.step_t = steps;
        Ok(())
    }
}
