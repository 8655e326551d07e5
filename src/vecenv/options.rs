//! The vector environment's options, errors and buffers: how a caller configures [`super::VecEnv`],
//! what it refuses, and the per-step outputs it writes.

use crate::episode::Outcome;
use crate::scenario::ScenarioError;

/// When an environment whose episode ended starts its next one (Gymnasium 1.x's modes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AutoReset {
    /// In the next step, which ignores its action (Gymnasium's default).
    NextStep,
    /// In the same step; the final observation goes to [`super::VecEnv::final_obs`].
    SameStep,
    /// Never by itself: [`super::VecEnv::reset`] with a mask starts the next episode.
    Disabled,
}

impl AutoReset {
    /// Parses Gymnasium's names (`next_step`, `same_step`, `disabled`).
    pub fn parse(s: &str) -> Result<Self, EnvError> {
        match s.to_ascii_lowercase().as_str() {
            "next_step" | "nextstep" => Ok(AutoReset::NextStep),
            "same_step" | "samestep" => Ok(AutoReset::SameStep),
            "disabled" => Ok(AutoReset::Disabled),
            other => Err(EnvError::Invalid(format!(
                "autoreset_mode `{other}`: expected `next_step`, `same_step` or `disabled`"
            ))),
        }
    }
}

/// The reward of a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reward {
    /// The paper's sparse reward: 1 when the aircraft stops safely on the ground, else 0.
    Sparse,
    /// 1 only for a safe stop inside the target field (the task's success), else 0.
    Success,
    /// [`Reward::Sparse`] plus (d_before − d_after) / `scale_m`, d the horizontal distance to
    /// the goal: potential-based shaping, so the optimal policy is unchanged.
    Shaped {
        /// Metres per unit of shaping reward.
        scale_m: f32,
    },
}

impl Reward {
    /// Parses `sparse`, `success` or `shaped` (scale 1 000 m).
    pub fn parse(s: &str) -> Result<Self, EnvError> {
        match s.to_ascii_lowercase().as_str() {
            "sparse" => Ok(Reward::Sparse),
            "success" => Ok(Reward::Success),
            "shaped" => Ok(Reward::Shaped { scale_m: 1000.0 }),
            other => Err(EnvError::Invalid(format!(
                "reward `{other}`: expected `sparse`, `success` or `shaped`"
            ))),
        }
    }
}

/// How to build a [`super::VecEnv`].
#[derive(Clone, Debug)]
pub struct EnvOptions {
    /// The scenario group whose map, goal, start distribution, aircraft and health the
    /// environments use (default: the first group).
    pub group: Option<String>,
    /// Auto-reset mode.
    pub autoreset: AutoReset,
    /// Reward.
    pub reward: Reward,
    /// Episode step limit (default: the scenario's `limits.max_steps`).
    pub max_steps: Option<u64>,
    /// Render the group's camera frame into the image buffer every step.
    pub camera: bool,
    /// Engine worker threads (1: the step runs on the calling thread).
    pub threads: usize,
    /// The observation version (v1: the paper's 9 entries; v2: the 80 egocentric ones of
    /// [`crate::observation::v2`], what the general models read).
    pub observation: crate::observation::ObsVersion,
}

impl Default for EnvOptions {
    fn default() -> Self {
        EnvOptions {
            group: None,
            autoreset: AutoReset::NextStep,
            reward: Reward::Sparse,
            max_steps: None,
            camera: false,
            threads: 1,
            observation: crate::observation::ObsVersion::V1,
        }
    }
}

/// Why an environment call was refused.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// The scenario could not be used.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A bad argument; the message names it.
    #[error("{0}")]
    Invalid(String),
}

/// How one environment's episode ended (see [`super::VecEnv::ends`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeEnd {
    /// Environment index.
    pub env: usize,
    /// How it ended.
    pub outcome: Outcome,
    /// A safe stop inside the target field.
    pub success: bool,
    /// Horizontal distance from the final position to the goal, m.
    pub distance_to_goal: f32,
    /// Steps in the episode.
    pub steps: u64,
}

/// The buffers a step or reset writes into (`n` rows each).
pub struct Buffers<'a> {
    /// Observations, `n × dim` (the version's [`crate::observation::ObsVersion::dim`]).
    pub obs: &'a mut [f32],
    /// Rewards (float64, as Gymnasium's vector environments return them).
    pub reward: &'a mut [f64],
    /// Terminated flags.
    pub terminated: &'a mut [bool],
    /// Truncated flags.
    pub truncated: &'a mut [bool],
    /// Camera frames, `n × height × width × 3` (when the environment has a camera).
    pub image: Option<&'a mut [u8]>,
}
