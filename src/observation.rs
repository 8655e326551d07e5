//! The observation of an aircraft (observation v1, PAPER §3): the one builder that the dataset
//! job, the learned controllers and the Python environment all call, so a policy sees in
//! flight exactly the features it was trained on.
//!
//! An observation is [`OBS_DIM`] float32 values ([`OBS_LAYOUT`]): the state (x, y, z, θ), the
//! goal-relative dx, dy, sin θ, cos θ and the previous applied bank. [`ObsBounds`] gives
//! finite bounds for a map.
//!
//! [`v2`] is the egocentric, terrain-aware observation of the general models; [`ObsVersion`]
//! names the two, and every dataset and model file records the version it holds.

pub mod v2;
pub mod v3;

use crate::aircraft::dynamics::GliderState;
use glam::Vec2;

/// Observation size.
pub const OBS_DIM: usize = 9;

/// Version number of the v1 observation ([`OBS_LAYOUT`]). Datasets and model files record
/// the version they were made with ([`ObsVersion`]).
pub const OBS_VERSION: u32 = 1;

/// An observation version. A dataset holds one; a model reads one; the controllers build the
/// one their model reads, and a model whose version this engine does not know is refused at
/// load, naming the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum ObsVersion {
    /// The paper's (PAPER §3): absolute x, y, z, θ, goal offsets, previous bank.
    #[default]
    V1,
    /// Egocentric, goal-relative and terrain-aware ([`v2`]).
    V2,
    /// v2 and the landing strip to land on ([`v3`]).
    V3,
}

impl ObsVersion {
    /// Every version, oldest first.
    pub const ALL: [ObsVersion; 3] = [ObsVersion::V1, ObsVersion::V2, ObsVersion::V3];

    /// The version numbered `n` in files.
    pub fn from_number(n: u32) -> Option<Self> {
        match n {
            1 => Some(ObsVersion::V1),
            2 => Some(ObsVersion::V2),
            3 => Some(ObsVersion::V3),
            _ => None,
        }
    }

    /// Its number in files.
    pub fn number(self) -> u32 {
        match self {
            ObsVersion::V1 => 1,
            ObsVersion::V2 => 2,
            ObsVersion::V3 => 3,
        }
    }

    /// Observation size.
    pub fn dim(self) -> usize {
        match self {
            ObsVersion::V1 => OBS_DIM,
            ObsVersion::V2 => v2::DIM,
            ObsVersion::V3 => v3::DIM,
        }
    }

    /// Size of the dynamics model's state change: the whole observation in v1 (PAPER §6);
    /// in v2 the kinematic change in the aircraft's frame (forward, left, up, turn), from
    /// which the next observation is rebuilt.
    pub fn delta_dim(self) -> usize {
        match self {
            ObsVersion::V1 => OBS_DIM,
            ObsVersion::V2 | ObsVersion::V3 => 4,
        }
    }

    /// Index of the previous applied bank.
    pub fn prev_bank_index(self) -> usize {
        match self {
            ObsVersion::V1 => OBS_DIM - 1,
            ObsVersion::V2 | ObsVersion::V3 => 7,
        }
    }

    /// Entry names, in order.
    pub fn layout(self) -> Vec<String> {
        match self {
            ObsVersion::V1 => OBS_LAYOUT.iter().map(|s| s.to_string()).collect(),
            ObsVersion::V2 => v2::layout(),
            ObsVersion::V3 => v3::layout(),
        }
    }

    /// Whether it is built from the aircraft's state and a [`v2::Context`] (v2 and v3), which
    /// MBOP rebuilds for imagined states.
    pub fn egocentric(self) -> bool {
        self != ObsVersion::V1
    }

    /// Whether it describes a landing strip (v3).
    pub fn sees_strip(self) -> bool {
        self == ObsVersion::V3
    }
}

/// Names of the observation entries, in order.
pub const OBS_LAYOUT: [&str; OBS_DIM] = [
    "x_m",
    "y_m",
    "z_m",
    "theta_rad",
    "dx_goal_m",
    "dy_goal_m",
    "sin_theta",
    "cos_theta",
    "prev_bank_rad",
];

/// The observation at position (x, y, z), heading θ (rad), with the goal and the previous
/// applied bank (rad).
pub fn observation(
    x: f32,
    y: f32,
    z: f32,
    theta: f32,
    goal: [f32; 2],
    prev_bank: f32,
) -> [f32; OBS_DIM] {
    [
        x,
        y,
        z,
        theta,
        goal[0] - x,
        goal[1] - y,
        theta.sin(),
        theta.cos(),
        prev_bank,
    ]
}

/// The observation of a glider state.
#[inline]
pub fn observe(s: &GliderState, goal: Vec2, prev_bank: f32) -> [f32; OBS_DIM] {
    observation(
        s.pos.x,
        s.pos.y,
        s.pos.z,
        s.heading(),
        goal.into(),
        prev_bank,
    )
}

/// Finite observation bounds: the map and altitude limits, ±π, the bank limit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObsBounds {
    /// Lower bounds.
    pub low: [f32; OBS_DIM],
    /// Upper bounds.
    pub high: [f32; OBS_DIM],
    /// Bank limit, rad.
    pub bank_limit: f32,
}

impl ObsBounds {
    /// Bounds for a map of side `extent` (m), ceiling `z_max` (m) and bank limit (rad).
    pub fn new(extent: f32, z_max: f32, bank_limit: f32) -> Self {
        let pi = std::f32::consts::PI;
        ObsBounds {
            low: [
                0.0,
                0.0,
                0.0,
                -pi,
                -extent,
                -extent,
                -1.0,
                -1.0,
                -bank_limit,
            ],
            high: [
                extent, extent, z_max, pi, extent, extent, 1.0, 1.0, bank_limit,
            ],
            bank_limit,
        }
    }
}
