//! [`TrainConfig`]: a training run as a RON file (`engine train FILE`): the dataset, the
//! output folder, which models, the network sizes and the optimiser's settings, with
//! defaults and checks.

use super::{LearnError, ModelKind, NetConfig};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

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
    /// How the learning rate changes over the run (default: cosine).
    #[serde(default)]
    pub lr_schedule: LrSchedule,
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
    /// Value horizon H, steps: the paper's value target is the sum of the next H rewards.
    #[serde(default = "d_h")]
    pub value_horizon: usize,
    /// When set, the value target is instead the discounted success-to-go over the whole
    /// episode, Σ_{k ≥ t} γ^{k−t} r_k, with this γ (0 < γ ≤ 1): with failures in the data
    /// (reward 0 at their end), it ranks states by their chance of a safe landing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_discount: Option<f64>,
    /// Which weights become the model (default [`Keep::Auto`]).
    #[serde(default, skip_serializing_if = "Keep::is_auto")]
    pub keep: Keep,
    /// Use only the dataset's first episodes (its prefix: ablations of dataset size).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_episodes: Option<u64>,
    /// Observation v3 only: this fraction of the policy's training rows is added again with
    /// the strip entries blanked, as the observation gives them when the goal's field holds
    /// no strip (default 0). A v3 dataset's goals all have a strip, so without it such a
    /// goal lies outside everything the policy saw.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub blank_strip: f32,
    /// Which of the teacher's flights the policy imitates (default
    /// [`Imitate::Successes`]).
    #[serde(default, skip_serializing_if = "Imitate::is_successes")]
    pub imitate: Imitate,
    /// Choose the policy's weights by closed-loop success on held-out starts instead of by
    /// `keep` ([`Select`]; default: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub select: Option<Select>,
    /// Seed of the split, the initialisation and the minibatches.
    #[serde(default)]
    pub seed: u64,
}

/// Choosing the policy's checkpoint by how it flies, not by its validation loss.
///
/// From step `from_step` on, every `every` steps and at the last step, the policy's weights
/// are flown closed loop on the starts of an evaluation scenario (`engine train` flies them
/// with [`crate::jobs::select::ScenarioJudge`]: every group of the scenario's first BC
/// controller flies the candidate instead of its own model). The weights with the most safe
/// landings in the target field become the model; a tie goes to the later step. The
/// validation loss does not see what a closed-loop flight compounds (see [`Keep`]), and
/// single conditions of held-out maps move by tens of points between checkpoints and seeds
/// whose losses agree to three digits. The scenario's maps should be held out from both the
/// training data and the maps the policy is finally measured on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Select {
    /// Evaluation scenario (relative to the training file).
    pub scenario: String,
    /// First step judged.
    pub from_step: u64,
    /// Steps between judged checkpoints: a multiple of `eval_every`.
    pub every: u64,
}

impl Select {
    /// Whether the checkpoint at `step` of a run of `max_steps` is judged.
    pub fn judges(&self, step: u64, max_steps: u64) -> bool {
        step == max_steps
            || (step >= self.from_step && (step - self.from_step).is_multiple_of(self.every))
    }
}

/// Which of a dataset's unperturbed teacher flights the policy learns from. Perturbed
/// replays are never imitated (their banks are not the teacher's), and the dynamics and the
/// value learn from every episode whatever this says.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Imitate {
    /// Only the flights that stopped safely in the target field (the paper's
    /// demonstrations).
    #[default]
    Successes,
    /// Those, and every flight from a state a learned policy flew to (a DAgger state:
    /// [`crate::scenario::worlds::LearnerStates`]) whatever its outcome. DAgger labels
    /// every state the learner leads to with the expert's action; keeping only the flights
    /// the expert saved drops the labels of the hardest states (flying away from the field,
    /// high, near the map's edge), where the expert's first commands, turning back, are
    /// what the learner most needs.
    LearnerStates,
    /// [`Imitate::Successes`], and the first this many steps of every flight from a DAgger
    /// state whatever its outcome: the expert's way out of the state the learner led it to,
    /// without the end of a flight it could not save.
    LearnerStarts(u32),
}

impl Imitate {
    /// Whether it is [`Imitate::Successes`] (not written into a configuration's JSON then,
    /// so that runs made before it existed resume).
    pub fn is_successes(&self) -> bool {
        *self == Imitate::Successes
    }

    /// How many of its first steps the policy imitates of an unperturbed flight with this
    /// outcome and origin (`usize::MAX`: all).
    pub fn steps(self, success: bool, from_learner: bool) -> usize {
        match self {
            _ if success => usize::MAX,
            Imitate::LearnerStates if from_learner => usize::MAX,
            Imitate::LearnerStarts(n) if from_learner => n as usize,
            _ => 0,
        }
    }
}

/// Which weights of a run become the model.
///
/// Measured on the dataset ablation (README "Ablations"): a policy trained on 2 000 episodes
/// reached its best validation loss at step 4 000–6 000 of 20 000 and then overfitted; those
/// weights, taken at a high learning rate, landed from 8.5% of the held-out starts, the last
/// weights of the same cosine run from 28.9%. The validation loss does not see what a
/// closed-loop flight compounds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Keep {
    /// The last weights under a cosine schedule (its decay averages the noise out), the best
    /// validation loss under a constant rate.
    #[default]
    Auto,
    /// The weights of the last evaluation.
    Last,
    /// The weights of the best validation loss.
    Best,
}

impl Keep {
    /// Whether it is [`Keep::Auto`] (not written into a configuration's JSON then, so that
    /// runs made before it existed resume).
    pub fn is_auto(&self) -> bool {
        *self == Keep::Auto
    }

    /// Whether the last weights are kept under `schedule`.
    pub fn last(self, schedule: LrSchedule) -> bool {
        match self {
            Keep::Auto => schedule == LrSchedule::Cosine,
            Keep::Last => true,
            Keep::Best => false,
        }
    }
}

/// The learning rate over a run of `max_steps`.
///
/// The demonstrations' banks are noisy labels (the planner's banks are a random walk), so at a
/// constant rate the weights keep jumping around the optimum and every checkpoint is a noisy
/// sample of it: the validation loss hardly shows it, but the closed-loop flight does (BC
/// landed 63% in the target field with a constant rate, 96% with the cosine, on the same
/// data and steps; README "Training").
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum LrSchedule {
    /// `lr` throughout.
    Constant,
    /// Half a cosine from `lr` at step 0 to 0 at `max_steps`: late steps average the
    /// minibatch noise out instead of jumping around the optimum. With it, the last weights
    /// are usually the best, and early stopping (`patience`) only cuts the decay short.
    #[default]
    Cosine,
}

impl LrSchedule {
    /// The learning rate of step `step` (0-based) of `max_steps`, from the base `lr`.
    pub fn lr(self, lr: f64, step: u64, max_steps: u64) -> f64 {
        match self {
            LrSchedule::Constant => lr,
            LrSchedule::Cosine => {
                let t = step as f64 / max_steps.max(1) as f64;
                0.5 * lr * (1.0 + (std::f64::consts::PI * t).cos())
            }
        }
    }
}

fn d_models() -> Vec<ModelKind> {
    ModelKind::ALL.to_vec()
}
fn is_zero(x: &f32) -> bool {
    *x == 0.0
}
fn d_batch() -> usize {
    256
}
fn d_lr() -> f64 {
    1e-3
}
fn d_wd() -> f64 {
    1e-4
}
fn d_steps() -> u64 {
    20_000
}
fn d_eval() -> u64 {
    1000
}
fn d_patience() -> u32 {
    1000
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
            lr_schedule: LrSchedule::default(),
            max_steps: d_steps(),
            eval_every: d_eval(),
            patience: d_patience(),
            val_fraction: d_val(),
            value_horizon: d_h(),
            value_discount: None,
            max_episodes: None,
            keep: Keep::Auto,
            blank_strip: 0.0,
            imitate: Imitate::Successes,
            select: None,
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
            if let Err(m) = n.check() {
                return bad(&f, &m);
            }
        }
        if self.batch == 0 {
            return bad("batch", "must be positive");
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("lr", "must be a positive number");
        }
        if self.max_steps == 0 {
            return bad("max_steps", "must be positive");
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
        if self.max_episodes == Some(0) {
            return bad("max_episodes", "must be positive");
        }
        if let Some(g) = self.value_discount
            && !(g > 0.0 && g <= 1.0)
        {
            return bad("value_discount", "must lie in (0, 1]");
        }
        if !(0.0..1.0).contains(&self.blank_strip) {
            return bad("blank_strip", "must lie in [0, 1)");
        }
        if self.imitate == Imitate::LearnerStarts(0) {
            return bad(
                "imitate",
                "LearnerStarts(0) adds no step to `Successes`: give a positive number of steps",
            );
        }
        if let Some(sel) = &self.select {
            if !self.models.contains(&ModelKind::Policy) {
                return bad(
                    "select",
                    "chooses the policy's weights, but `models` has no Policy",
                );
            }
            if sel.scenario.trim().is_empty() {
                return bad("select.scenario", "names no scenario");
            }
            if sel.every == 0 || !sel.every.is_multiple_of(self.eval_every) {
                return bad(
                    "select.every",
                    &format!(
                        "must be a positive multiple of `eval_every` ({})",
                        self.eval_every
                    ),
                );
            }
            if sel.from_step > self.max_steps {
                return bad(
                    "select.from_step",
                    &format!("lies after `max_steps` ({})", self.max_steps),
                );
            }
        }
        Ok(())
    }

    /// Network sizes of `kind`.
    pub fn net_of(&self, kind: ModelKind) -> &NetConfig {
        self.nets.get(&kind).unwrap_or(&self.net)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_decays_from_lr_to_zero_and_constant_stays() {
        let c = LrSchedule::Cosine;
        assert_eq!(c.lr(1e-3, 0, 100), 1e-3);
        assert!((c.lr(1e-3, 50, 100) - 5e-4).abs() < 1e-12);
        assert!(c.lr(1e-3, 100, 100).abs() < 1e-12);
        assert!(c.lr(1e-3, 30, 100) > c.lr(1e-3, 31, 100), "decreasing");
        assert_eq!(LrSchedule::Constant.lr(1e-3, 99, 100), 1e-3);
        assert_eq!(LrSchedule::default(), LrSchedule::Cosine);
    }

    #[test]
    fn imitate_reads_from_a_training_file_and_zero_starts_are_refused() {
        let dir = std::env::temp_dir().join(format!("deadstick-imitate-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = |imitate: &str| {
            let path = dir.join(format!("{}.train.ron", imitate.len()));
            let text = format!(
                "TrainConfig(dataset: \"d\", out: \"o\", models: [Policy], imitate: {imitate})"
            );
            std::fs::write(&path, text).unwrap();
            TrainConfig::load(&path)
        };
        assert_eq!(
            file("LearnerStarts(30)").unwrap().imitate,
            Imitate::LearnerStarts(30)
        );
        assert_eq!(
            file("LearnerStates").unwrap().imitate,
            Imitate::LearnerStates
        );
        let e = file("LearnerStarts(0)").unwrap_err().to_string();
        assert!(
            e.contains("field `imitate`") && e.contains(".train.ron"),
            "{e}"
        );
        let e = file("Failures").unwrap_err().to_string();
        assert!(e.contains(".train.ron:1:"), "{e}");
        assert_eq!(TrainConfig::new("d", "o").imitate, Imitate::Successes);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn with_select(every: u64, from_step: u64) -> TrainConfig {
        let mut c = TrainConfig::new("d", "o");
        c.max_steps = 10_000;
        c.eval_every = 1000;
        c.select = Some(Select {
            scenario: "s.ron".into(),
            from_step,
            every,
        });
        c
    }

    #[test]
    fn select_judges_from_its_first_step_every_few_steps_and_the_last() {
        let s = with_select(2000, 5000).select.unwrap();
        let judged: Vec<u64> = (1..=10)
            .map(|k| k * 1000)
            .filter(|&t| s.judges(t, 10_000))
            .collect();
        assert_eq!(judged, vec![5000, 7000, 9000, 10_000]);
    }

    #[test]
    fn bad_select_settings_name_their_field() {
        assert!(with_select(2000, 5000).validate().is_ok());
        let e = with_select(1500, 5000).validate().unwrap_err();
        assert!(
            e.contains("select.every") && e.contains("eval_every"),
            "{e}"
        );
        let e = with_select(0, 5000).validate().unwrap_err();
        assert!(e.contains("select.every"), "{e}");
        let e = with_select(1000, 20_000).validate().unwrap_err();
        assert!(e.contains("select.from_step"), "{e}");
        let mut c = with_select(1000, 0);
        c.models = vec![ModelKind::Dynamics];
        let e = c.validate().unwrap_err();
        assert!(e.contains("`select`") && e.contains("Policy"), "{e}");
        let mut c = with_select(1000, 0);
        c.select.as_mut().unwrap().scenario = " ".into();
        assert!(c.validate().unwrap_err().contains("select.scenario"));
    }
}
