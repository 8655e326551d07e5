//! [`LossLog`]: `engine train --rrd FILE` records the training and validation loss of every
//! model as Rerun scalars (`losses/<model>/{train,validation}` on the `step` timeline), beside
//! the simulation's recorder and with the same never-panic rule: a failing sink only warns.

use super::RecordingError;
use std::path::Path;

/// A Rerun file of training losses.
pub struct LossLog {
    rec: ::rerun::RecordingStream,
    warned: bool,
}

impl LossLog {
    /// Opens `path` for writing.
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        let rec = ::rerun::RecordingStreamBuilder::new("deadstick_train")
            .save(path)
            .map_err(|e| RecordingError(format!("{}: {e}", path.display())))?;
        Ok(LossLog { rec, warned: false })
    }

    /// Logs one evaluation of model `stem` at `step`.
    pub fn log(&mut self, stem: &str, step: u64, train: f32, val: f32) {
        self.rec.set_time_sequence("step", step as i64);
        let a = self.rec.log(
            format!("losses/{stem}/train"),
            &::rerun::Scalars::single(train as f64),
        );
        let b = self.rec.log(
            format!("losses/{stem}/validation"),
            &::rerun::Scalars::single(val as f64),
        );
        if let Err(e) = a.and(b)
            && !self.warned
        {
            self.warned = true;
            log::warn!("the loss recording failed: {e}");
        }
    }
}
