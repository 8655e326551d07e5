//! # deadstick
//!
//! A data-oriented ECS simulation engine for autonomous engine-out ("dead-stick") forced
//! landings of single-engine fixed-wing aircraft.
//!
//! The engine is a [`bevy_ecs`] world driven by [`bevy_app`]. Its modules are layered, each
//! importing only from the layers before it (the README's Architecture section has the
//! table; `tests/layers.rs` keeps it true):
//!
//! * [`sim`] is the clock, the step schedule and its driver; [`seed`], [`fsutil`] and [`plot`]
//!   are small utilities (seed mixing, atomic writes, charts).
//! * [`terrain`] generates maps (OpenSimplex land/water, a beach band, Voronoi fields of grass,
//!   orchard, crops and forest, obstacles with damage rules) and spawns each as a `Map` entity
//!   whose tiles and obstacles are entities linked to it.
//! * [`aircraft`] holds the pure 3D Dubins glide kernel ([`aircraft::dynamics::step`]), the
//!   aircraft's own components and the system that applies the kernel to every aircraft.
//! * [`sites`] finds each map's landing strips and decides which an aircraft can still reach
//!   (Dubins glides in the air mass), and what a trial's feasibility record says.
//! * [`collision`], [`health`] and [`episode`] detect obstacle and water contacts, apply damage
//!   and end each aircraft's trial with an [`episode::Outcome`]; each attaches its own
//!   components, and the episode owns the trial counts.
//! * [`observation`] is the one observation builder; [`controller`] is what a controller plugin
//!   gives the scenario layer; [`vision`] renders a map's base image and the aircraft's
//!   downward camera frames; [`dataset`] reads and writes Minari datasets; [`learn`] trains the
//!   behaviour-cloning policy, dynamics and value networks (candle) and runs MBOP-TrajOpt.
//! * [`plugins`] holds the swappable controllers (constant bank, scripted glide, IS-MCTS,
//!   behaviour cloning, MBOP), each with its own config, and the Rerun recorder.
//! * [`scenario`] reads RON scenario files, validates them with errors that name the file,
//!   line, column and field, and spawns their maps and aircraft.
//! * [`results`] gathers a run's per-aircraft results and the evaluation report (Wilson
//!   intervals, seed statistics, crash causes); [`app`] assembles all of it into a headless
//!   [`bevy_app::App`] and runs it to completion; [`vecenv`] is the vector environment of the
//!   Python package.
//! * [`jobs`] are the offline jobs over scenarios (the dataset job, the pipeline presets).
//!
//! A minimal run:
//! ```no_run
//! let scenario = deadstick::scenario::Scenario::load("scenarios/default.ron").unwrap();
//! let report = deadstick::app::run_scenario(&scenario, &deadstick::app::RunOptions::default()).unwrap();
//! println!("{} aircraft", report.aircraft.len());
//! ```
#![warn(missing_docs)]

// Layers, each importing only from those above it in this list (no cycle):
// sim and utilities; terrain, aircraft; collision, sites; health; episode; observation, controller,
// vision; the plugins; scenario; app, vecenv, results; jobs.
pub mod fsutil;
pub mod plot;
pub mod seed;
pub mod sim;

pub mod aircraft;
pub mod terrain;

pub mod collision;
pub mod health;
pub mod sites;

pub mod episode;

pub mod controller;
pub mod observation;
pub mod vision;

pub mod dataset;
pub mod learn;

pub mod scenario;

pub mod app;
pub mod bench_support;
pub mod results;
pub mod vecenv;

pub mod jobs;

#[path = "../plugins/mod.rs"]
pub mod plugins;

/// The items most users of the engine need, for `use deadstick::prelude::*`.
pub mod prelude {
    pub use crate::aircraft::dynamics::{GlideParams, GliderState, Phase, SinkModel};
    pub use crate::aircraft::{AircraftPlugin, AircraftTable, AircraftType, ControlInput, Goal};
    pub use crate::collision::{Collided, CollisionPlugin};
    pub use crate::episode::{EpisodePlugin, Outcome, OutcomeRecord};
    pub use crate::health::{CrashCause, Health, HealthPlugin};
    pub use crate::sim::{SimClock, SimConfig, SimPlugin, SimSchedule, SimSystems};
    pub use crate::terrain::{MapGrid, MapId, Obstacle, ObstacleKind, OnMap, TerrainKind, Tile};
    pub use bevy_app::prelude::*;
    pub use bevy_ecs::prelude::*;
    pub use glam::{Vec2, Vec3};
}
