//! Offline datasets in the Minari 0.5 Arrow layout (readable by the `minari` package).
//!
//! ```text
//! <root>/deadstick/namespace_metadata.json
//! <root>/deadstick/<name>-v0/data/metadata.json        dataset metadata, spaces as JSON strings
//! <root>/deadstick/<name>-v0/data/<i>/part-0.arrow     episode i: Arrow IPC file, T + 1 rows
//! <root>/deadstick/<name>-v0/data/<i>/metadata.json    {"id", "total_steps", "seed", ...}
//! ```
//!
//! Observations are the float32 vectors of [`crate::observation`] (the one builder that the
//! dataset job, the learned controllers and the Python environment share); the layout is also
//! written into the dataset metadata (`observation_layout`). Actions are the
//! applied bank (rad). Every file is written to a temporary name and renamed, and the dataset
//! metadata last, so an interrupted job leaves only whole episodes, which [`existing_episodes`]
//! finds when the job resumes.

use crate::fsutil::write_atomic;
use crate::observation::{ObsBounds, ObsVersion};
use arrow_array::{
    Array, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, RecordBatch, StructArray,
};
use arrow_schema::{DataType, Field, Schema};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Dataset errors, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// File-system error.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// Arrow encoding or decoding error.
    #[error("{path}: {message}")]
    Format {
        /// File.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn fmt(path: &Path, e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Format {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// One episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Episode id (0-based, contiguous).
    pub id: u64,
    /// Which attempt of the generating job it came from (for resuming).
    pub attempt: u64,
    /// Seed of the planner for this episode.
    pub seed: u64,
    /// Start (x, y, z, θ).
    pub start: [f32; 4],
    /// Goal (x, y), m.
    pub goal: [f32; 2],
    /// Map name and terrain seed.
    pub map: (String, u64),
    /// Voronoi id of the target field.
    pub field: u32,
    /// Steady wind (east, north), m/s.
    pub wind: [f32; 2],
    /// Whether the aircraft stopped safely in the target field (the last reward is 1).
    pub success: bool,
    /// Whether the banks are a perturbed replay of a plan (not a demonstration to imitate).
    pub perturbed: bool,
    /// Whether the episode starts from a state a learned policy flew to (a DAgger state:
    /// [`crate::scenario::worlds::LearnerStates`]); the banks are still the planner's.
    pub from_learner: bool,
    /// Size of one observation.
    pub obs_dim: usize,
    /// T + 1 observations, row-major (`obs_dim` each).
    pub observations: Vec<f32>,
    /// T + 1 kinematic states (x, y, z, θ) under the observations (the `infos` column
    /// `state`; empty in datasets written before it existed).
    pub states: Vec<[f32; 4]>,
    /// T actions (bank, rad).
    pub actions: Vec<f32>,
    /// T rewards.
    pub rewards: Vec<f64>,
    /// T termination flags.
    pub terminations: Vec<bool>,
    /// T truncation flags.
    pub truncations: Vec<bool>,
}

impl Episode {
    /// Observation `t` (0 ≤ t ≤ T).
    pub fn obs(&self, t: usize) -> &[f32] {
        &self.observations[t * self.obs_dim..(t + 1) * self.obs_dim]
    }

    /// Observations held (T + 1 in a whole episode).
    pub fn obs_rows(&self) -> usize {
        self.observations.len() / self.obs_dim.max(1)
    }
}

/// Where the data of dataset `name` lives under `root`.
pub fn data_dir(root: &Path, name: &str) -> PathBuf {
    root.join("deadstick")
        .join(format!("{name}-v0"))
        .join("data")
}

/// Writes one episode (atomically) into `data`.
pub fn write_episode(data: &Path, ep: &Episode) -> Result<(), DatasetError> {
    let dir = data.join(ep.id.to_string());
    let t = ep.actions.len();
    let rows = t + 1;
    let list = |values: Vec<f32>, dim: i32| -> Result<FixedSizeListArray, DatasetError> {
        let item = Arc::new(Field::new("item", DataType::Float32, true));
        FixedSizeListArray::try_new(item, dim, Arc::new(Float32Array::from(values)), None)
            .map_err(|e| fmt(&dir, e))
    };
    let dim = ep.obs_dim as i32;
    let obs = ep.observations.clone();
    let mut act = ep.actions.clone();
    act.push(0.0);
    let mut rew = ep.rewards.clone();
    rew.push(0.0);
    let mut term = ep.terminations.clone();
    term.push(false);
    let mut trunc = ep.truncations.clone();
    trunc.push(false);
    if ep.obs_dim == 0 || ep.observations.len() != rows * ep.obs_dim {
        return Err(fmt(
            &dir,
            format!(
                "{} observation values for {t} steps of {} (need T + 1 rows)",
                ep.observations.len(),
                ep.obs_dim
            ),
        ));
    }
    if ep.states.len() != rows {
        return Err(fmt(
            &dir,
            format!("{} states for {t} steps (need T + 1)", ep.states.len()),
        ));
    }
    let states: Vec<f32> = ep.states.iter().flatten().copied().collect();
    let item = |n: &str, d: i32| {
        Field::new(
            n,
            DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float32, true)), d),
            true,
        )
    };
    let state_field = Arc::new(item("state", 4));
    let infos = StructArray::try_new(
        vec![state_field.clone()].into(),
        vec![Arc::new(list(states, 4)?)],
        None,
    )
    .map_err(|e| fmt(&dir, e))?;
    let schema = Arc::new(Schema::new(vec![
        item("observations", dim),
        item("actions", 1),
        Field::new("rewards", DataType::Float64, true),
        Field::new("terminations", DataType::Boolean, true),
        Field::new("truncations", DataType::Boolean, true),
        Field::new("infos", DataType::Struct(vec![state_field].into()), true),
    ]));
    let batch = RecordBatch::try_new(
        schema.clone(),
        vec![
            Arc::new(list(obs, dim)?),
            Arc::new(list(act, 1)?),
            Arc::new(Float64Array::from(rew)),
            Arc::new(BooleanArray::from(term)),
            Arc::new(BooleanArray::from(trunc)),
            Arc::new(infos),
        ],
    )
    .map_err(|e| fmt(&dir, e))?;
    let mut bytes = Vec::new();
    {
        let mut w = arrow_ipc::writer::FileWriter::try_new(&mut bytes, &schema)
            .map_err(|e| fmt(&dir, e))?;
        w.write(&batch).map_err(|e| fmt(&dir, e))?;
        w.finish().map_err(|e| fmt(&dir, e))?;
    }
    let arrow_path = dir.join("part-0.arrow");
    write_atomic(&arrow_path, &bytes).map_err(io(&arrow_path))?;
    let meta = serde_json::json!({
        "id": ep.id,
        "total_steps": t,
        "seed": ep.seed,
        "attempt": ep.attempt,
        "start": ep.start,
        "goal": ep.goal,
        "map": ep.map.0,
        "map_seed": ep.map.1,
        "field": ep.field,
        "wind": ep.wind,
        "success": ep.success,
        "perturbed": ep.perturbed,
    });
    let mut meta = meta;
    if ep.from_learner {
        // Only where it holds, so that datasets without a learner keep their bytes.
        meta["from_learner"] = serde_json::Value::Bool(true);
    }
    let meta_path = dir.join("metadata.json");
    write_atomic(&meta_path, meta.to_string().as_bytes()).map_err(io(&meta_path))
}

/// Checks that every block an Arrow IPC file's footer names lies inside the file, so that a
/// corrupted length cannot make the reader allocate more than the file holds.
fn check_blocks(bytes: &[u8]) -> Result<(), String> {
    let n = bytes.len();
    if n < 10 {
        return Err("too short for an Arrow file".into());
    }
    let mut tail = [0u8; 10];
    tail.copy_from_slice(&bytes[n - 10..]);
    let footer_len = arrow_ipc::reader::read_footer_length(tail).map_err(|e| e.to_string())?;
    let start = (n - 10)
        .checked_sub(footer_len)
        .ok_or("the footer is longer than the file")?;
    let footer = arrow_ipc::root_as_footer(&bytes[start..n - 10]).map_err(|e| e.to_string())?;
    let blocks = footer
        .recordBatches()
        .into_iter()
        .flatten()
        .chain(footer.dictionaries().into_iter().flatten());
    for b in blocks {
        let (off, meta, body) = (b.offset(), b.metaDataLength() as i64, b.bodyLength());
        let end = off.checked_add(meta).and_then(|e| e.checked_add(body));
        if off < 0 || meta < 0 || body < 0 || end.is_none_or(|e| e > start as i64) {
            return Err(format!(
                "a block ({off}, {meta}, {body}) lies outside the file's {n} bytes"
            ));
        }
    }
    Ok(())
}

/// Reads one episode back (with its metadata).
pub fn read_episode(data: &Path, id: u64) -> Result<Episode, DatasetError> {
    // The Arrow reader can panic on a corrupted file: that is an error naming the file too.
    crate::fsutil::catch_quietly(|| read_episode_unguarded(data, id)).unwrap_or_else(|msg| {
        let arrow = data.join(id.to_string()).join("part-0.arrow");
        Err(fmt(&arrow, format!("corrupted file: {msg}")))
    })
}

fn read_episode_unguarded(data: &Path, id: u64) -> Result<Episode, DatasetError> {
    let dir = data.join(id.to_string());
    let meta_path = dir.join("metadata.json");
    let text = std::fs::read_to_string(&meta_path).map_err(io(&meta_path))?;
    let m: serde_json::Value = serde_json::from_str(&text).map_err(|e| fmt(&meta_path, e))?;
    let arrow_path = dir.join("part-0.arrow");
    let bytes = std::fs::read(&arrow_path).map_err(io(&arrow_path))?;
    let file_len = bytes.len() as u64;
    check_blocks(&bytes).map_err(|m| fmt(&arrow_path, format!("corrupted file: {m}")))?;
    let reader = arrow_ipc::reader::FileReader::try_new(std::io::Cursor::new(bytes), None)
        .map_err(|e| fmt(&arrow_path, e))?;
    let mut ep = Episode {
        id,
        attempt: m["attempt"].as_u64().unwrap_or(0),
        seed: m["seed"].as_u64().unwrap_or(0),
        start: [0.0; 4],
        goal: [0.0; 2],
        map: (
            m["map"].as_str().unwrap_or("").to_string(),
            m["map_seed"].as_u64().unwrap_or(0),
        ),
        field: m["field"].as_u64().unwrap_or(0) as u32,
        wind: [
            m["wind"][0].as_f64().unwrap_or(0.0) as f32,
            m["wind"][1].as_f64().unwrap_or(0.0) as f32,
        ],
        // Datasets written before failures were kept hold successes only.
        success: m["success"].as_bool().unwrap_or(true),
        perturbed: m["perturbed"].as_bool().unwrap_or(false),
        from_learner: m["from_learner"].as_bool().unwrap_or(false),
        obs_dim: 0,
        observations: Vec::new(),
        states: Vec::new(),
        actions: Vec::new(),
        rewards: Vec::new(),
        terminations: Vec::new(),
        truncations: Vec::new(),
    };
    for (i, v) in m["start"]
        .as_array()
        .into_iter()
        .flatten()
        .take(4)
        .enumerate()
    {
        ep.start[i] = v.as_f64().unwrap_or(0.0) as f32;
    }
    for (i, v) in m["goal"]
        .as_array()
        .into_iter()
        .flatten()
        .take(2)
        .enumerate()
    {
        ep.goal[i] = v.as_f64().unwrap_or(0.0) as f32;
    }
    for batch in reader {
        let b = batch.map_err(|e| fmt(&arrow_path, e))?;
        // A row holds at least its observation's bytes: a corrupted length that claims more
        // rows than the file has bytes is refused before anything is read.
        if (b.num_rows() as u64).saturating_mul(4) > file_len
            || b.columns().iter().any(|c| c.len() != b.num_rows())
        {
            return Err(fmt(
                &arrow_path,
                format!(
                    "corrupted file: {} rows claimed in {file_len} bytes",
                    b.num_rows()
                ),
            ));
        }
        let col = |name: &str| {
            b.column_by_name(name)
                .cloned()
                .ok_or_else(|| fmt(&arrow_path, format!("no column `{name}`")))
        };
        let floats = |a: &dyn Array| -> Result<(Vec<f32>, usize), DatasetError> {
            let l = a
                .as_any()
                .downcast_ref::<FixedSizeListArray>()
                .ok_or_else(|| fmt(&arrow_path, "not a fixed-size list"))?;
            let v = l
                .values()
                .as_any()
                .downcast_ref::<Float32Array>()
                .ok_or_else(|| fmt(&arrow_path, "not float32"))?;
            Ok((v.values().to_vec(), l.value_length().max(0) as usize))
        };
        let (obs, dim) = floats(col("observations")?.as_ref())?;
        if dim == 0 || (ep.obs_dim != 0 && dim != ep.obs_dim) {
            return Err(fmt(&arrow_path, format!("observations of size {dim}")));
        }
        ep.obs_dim = dim;
        ep.observations.extend(obs);
        ep.actions.extend(floats(col("actions")?.as_ref())?.0);
        if let Some(infos) = b.column_by_name("infos") {
            let st = infos
                .as_any()
                .downcast_ref::<StructArray>()
                .and_then(|s| s.column_by_name("state"))
                .ok_or_else(|| fmt(&arrow_path, "infos without a `state` column"))?;
            let (v, d) = floats(st.as_ref())?;
            if d != 4 {
                return Err(fmt(&arrow_path, format!("infos.state of size {d}, not 4")));
            }
            ep.states
                .extend(v.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]));
        }
        let r = col("rewards")?;
        let r = r
            .as_any()
            .downcast_ref::<Float64Array>()
            .ok_or_else(|| fmt(&arrow_path, "rewards not float64"))?;
        ep.rewards.extend(r.values().iter().copied());
        for (name, out) in [
            ("terminations", &mut ep.terminations),
            ("truncations", &mut ep.truncations),
        ] {
            let c = col(name)?;
            let c = c
                .as_any()
                .downcast_ref::<BooleanArray>()
                .ok_or_else(|| fmt(&arrow_path, format!("{name} not bool")))?;
            out.extend(c.iter().map(|v| v.unwrap_or(false)));
        }
    }
    // Drop the padding row, as the Minari reader does.
    ep.actions.pop();
    ep.rewards.pop();
    ep.terminations.pop();
    ep.truncations.pop();
    Ok(ep)
}

/// Ids 0..k of the whole episodes already in `data` (both files present), in order.
pub fn existing_episodes(data: &Path) -> u64 {
    let mut k = 0;
    while data.join(k.to_string()).join("part-0.arrow").exists()
        && data.join(k.to_string()).join("metadata.json").exists()
    {
        k += 1;
    }
    k
}

/// Statistics of the generating job, kept beside the data (`job.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JobStats {
    /// Attempts (planned and replayed starts).
    pub tried: u64,
    /// Kept episodes.
    pub kept: u64,
    /// Attempts whose plan predicted a stop in the target field.
    pub planned_in_field: u64,
    /// Total environment steps of the kept episodes.
    pub steps: u64,
    /// Attempts whose plan, flown in the full simulation, landed safely in the target field.
    #[serde(default)]
    pub successes: u64,
    /// Kept episodes that are perturbed replays.
    #[serde(default)]
    pub perturbed: u64,
    /// Kept episodes planned from a learner's states ([`crate::scenario::worlds::LearnerStates`]).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub from_learner: u64,
    /// Attempts whose smoothed plan was the demonstration (the raw plan was dropped).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub smoothed: u64,
    /// Of the plans from a learner's states, those that landed safely in the target field.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub learner_successes: u64,
    /// Attempts that failed, by reason (the plan's flight, or no world could be drawn).
    #[serde(default)]
    pub failed: std::collections::BTreeMap<String, u64>,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

/// The Gymnasium environment a dataset was made in, for its `env_spec`.
#[derive(Clone, Debug)]
pub struct EnvOrigin {
    /// The scenario file (the dataset's own copy, an absolute path).
    pub scenario: PathBuf,
    /// The group whose starts and aircraft the episodes use.
    pub group: String,
    /// The scenario's step limit (the environment truncates there).
    pub max_episode_steps: u64,
    /// The episodes' observation version (the environment is made to observe the same).
    pub observation: crate::observation::ObsVersion,
}

impl EnvOrigin {
    /// Gymnasium's `EnvSpec.to_json()` of `deadstick/ForcedLanding-v0` on this scenario and
    /// group, formatted as Python's `json.dumps` writes it (Minari edits that text for older
    /// Gymnasium versions, so the spacing matters).
    pub fn env_spec_json(&self) -> String {
        let q = |v: &str| serde_json::Value::from(v).to_string();
        format!(
            "{{\"id\": \"deadstick/ForcedLanding-v0\", \"entry_point\": \"deadstick.envs:ForcedLandingEnv\", \
             \"reward_threshold\": null, \"nondeterministic\": false, \"max_episode_steps\": {}, \
             \"order_enforce\": true, \"disable_env_checker\": false, \"kwargs\": {{\"scenario\": {}, \
             \"group\": {}{}}}, \"additional_wrappers\": [], \"vector_entry_point\": \"deadstick.envs:VectorEnv\"}}",
            self.max_episode_steps,
            q(&self.scenario.to_string_lossy()),
            q(&self.group),
            // v1 is the environment's default: its datasets keep the spec they always had.
            match self.observation {
                crate::observation::ObsVersion::V1 => String::new(),
                v => format!(", \"observation\": {}", v.number()),
            }
        )
    }
}

/// A dataset's observation space: its version and finite bounds, and the bank limit of the
/// action space.
#[derive(Clone, Debug, PartialEq)]
pub struct ObsSpace {
    /// Observation version.
    pub version: ObsVersion,
    /// Lower bounds.
    pub low: Vec<f32>,
    /// Upper bounds.
    pub high: Vec<f32>,
    /// Bank limit, rad.
    pub bank_limit: f32,
}

impl From<ObsBounds> for ObsSpace {
    fn from(b: ObsBounds) -> Self {
        ObsSpace {
            version: ObsVersion::V1,
            low: b.low.to_vec(),
            high: b.high.to_vec(),
            bank_limit: b.bank_limit,
        }
    }
}

/// Writes the dataset metadata (atomically) for `episodes` episodes demonstrated by
/// `algorithm` (minari's `algorithm_name`: the teacher, "IS-MCTS" or "scripted").
pub fn write_metadata(
    data: &Path,
    name: &str,
    episodes: u64,
    steps: u64,
    space: &ObsSpace,
    env: &EnvOrigin,
    algorithm: &str,
) -> Result<(), DatasetError> {
    let ns = data
        .parent()
        .and_then(|p| p.parent())
        .map(|p| p.join("namespace_metadata.json"));
    if let Some(ns) = ns
        && !ns.exists()
    {
        write_atomic(&ns, b"{}").map_err(io(&ns))?;
    }
    let obs_space = serde_json::json!({
        "type": "Box", "dtype": "float32", "shape": [space.version.dim()],
        "low": space.low, "high": space.high,
    });
    let act_space = serde_json::json!({
        "type": "Box", "dtype": "float32", "shape": [1],
        "low": [-space.bank_limit], "high": [space.bank_limit],
    });
    let meta = serde_json::json!({
        "total_episodes": episodes,
        "total_steps": steps,
        "data_format": "arrow",
        "observation_space": obs_space.to_string(),
        "action_space": act_space.to_string(),
        "dataset_id": format!("deadstick/{name}-v0"),
        "algorithm_name": algorithm,
        "minari_version": "0.5.4",
        "author": "deadstick",
        "observation_layout": space.version.layout(),
        "observation_version": space.version.number(),
        "env_spec": env.env_spec_json(),
    });
    let p = data.join("metadata.json");
    write_atomic(
        &p,
        serde_json::to_string_pretty(&meta)
            .unwrap_or_default()
            .as_bytes(),
    )
    .map_err(io(&p))
}
