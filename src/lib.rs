//! # deadstick
//!
//! A data-oriented ECS simulation engine for autonomous engine-out ("dead-stick") forced
//! landings of single-engine fixed-wing aircraft.
//!
//! The engine is a [`bevy_ecs`] world driven by [`bevy_app`]:
//!
//! * [`terrain`] generates maps (OpenSimplex land/water, a beach band, Voronoi fields of grass,
//!   orchard, crops and forest, obstacles with damage rules) and spawns each as a `Map` entity
//!   whose tiles and obstacles are entities linked to it.
//! * [`aircraft`] holds the pure 3D Dubins glide kernel ([`aircraft::dynamics::step`]) and the
//!   system that applies it to every aircraft.
//! * [`collision`], [`health`] and [`episode`] detect obstacle and water contacts, apply damage
//!   and end each aircraft's trial with an [`episode::Outcome`].
//! * [`scenario`] reads RON scenario files, validates them with errors that name the file,
//!   line, column and field, and spawns their maps and aircraft.
//! * [`vision`] renders a map's base image from procedural textures and the aircraft's
//!   downward camera frames.
//! * [`plugins`] holds the swappable controllers (constant bank, scripted glide, IS-MCTS,
//!   behaviour cloning, MBOP) and the Rerun recorder.
//! * [`learn`] trains the behaviour-cloning policy, dynamics and value networks (candle) and
//!   runs MBOP-TrajOpt; [`plot`] draws loss curves and success-rate charts.
//! * [`report`] turns a run's results into the evaluation report (Wilson intervals, seed
//!   statistics, crash causes).
//! * [`app`] assembles all of it into a headless [`bevy_app::App`] and runs it to completion.
//!
//! A minimal run:
//! ```no_run
//! let scenario = deadstick::scenario::Scenario::load("scenarios/default.ron").unwrap();
//! let report = deadstick::app::run_scenario(&scenario, &deadstick::app::RunOptions::default()).unwrap();
//! println!("{} aircraft", report.aircraft.len());
//! ```
#![warn(missing_docs)]

pub mod aircraft;
pub mod app;
pub mod bench_support;
pub mod collision;
pub mod dataset;
pub mod episode;
pub mod fsutil;
pub mod health;
pub mod learn;
pub mod plot;
pub mod report;
pub mod results;
pub mod scenario;
pub mod sim;
pub mod terrain;
pub mod vecenv;
pub mod vision;

#[path = "../plugins/mod.rs"]
pub mod plugins;

/// The items most users of the engine need, for `use deadstick::prelude::*`.
pub mod prelude {
    pub use crate::aircraft::dynamics::{GlideParams, GliderState, Phase, SinkModel};
    pub use crate::aircraft::{AircraftPlugin, AircraftTable, AircraftType, ControlInput, Goal};
    pub use crate::collision::{Collided, CollisionPlugin};
    pub use crate::episode::{CrashCause, EpisodePlugin, Outcome, OutcomeRecord};
    pub use crate::health::{Health, HealthPlugin};
    pub use crate::scenario::{ControllerSpec, Scenario};
    pub use crate::sim::{SimClock, SimConfig, SimPlugin, SimSchedule, SimSystems};
    pub use crate::terrain::{MapGrid, MapId, Obstacle, ObstacleKind, OnMap, TerrainKind, Tile};
    pub use bevy_app::prelude::*;
    pub use bevy_ecs::prelude::*;
    pub use glam::{Vec2, Vec3};
}
