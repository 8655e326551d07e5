//! Offline jobs over scenarios, above the engine's app layer: each builds its own engine
//! worlds from a scenario and writes files.
//!
//! * [`dataset`]: `engine dataset`, IS-MCTS demonstrations replayed in the full simulation
//!   and written as a Minari dataset (resumable).
//! * [`pipeline`]: `engine pipeline`'s presets and its evaluation scenario (dataset →
//!   training → MCTS, BC and MBOP on the same starts).
//! * [`select`]: flies a training run's policy checkpoints on a scenario's starts
//!   (`select` of a training file).

pub mod dataset;
pub mod pipeline;
pub mod select;
