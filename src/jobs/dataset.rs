//! `engine dataset`: IS-MCTS demonstrations as a Minari dataset (PAPER §5).
//!
//! The planner is [`crate::plugins::mcts::plan`]; the replays fly in an engine world with the
//! MCTS plugin's [`ReplayPlugin`]; the episodes are written in the format of
//! [`crate::dataset`], with observations from the one builder, [`crate::observation`].
//!
//! Starts are drawn from the scenario's start distribution (attempt i uses the i-th start and
//! its own planner seed), planned in parallel over attempts, then replayed in the full
//! simulation — a real engine world with ground roll, obstacles, crops and water, where each
//! aircraft flies its planned banks and then wings level — and only safe landings inside the
//! target field are kept, in attempt order, until the requested number of episodes. Attempts
//! run in fixed batches, so the kept episodes do not depend on the thread count. After every
//! batch the whole episodes and `job.json` are on disk: an interrupted job resumes from the
//! last batch in `job.json` (episodes written after it are written again, identically), so its
//! dataset and `job.json` end byte for byte as an uninterrupted job's.

use crate::aircraft::{AircraftId, AircraftSpawn, AircraftTable, spawn_aircraft};
use crate::app::{DeadstickPlugins, RunOptions};
use crate::dataset::{
    EnvOrigin, Episode, JobStats, data_dir, existing_episodes, write_episode, write_metadata,
};
use crate::fsutil::write_atomic;
use crate::observation::{ObsBounds, observation};
use crate::plugins::mcts::{
    MctsConfig, Plan, ReplayBanks, ReplayPlugin, ScenarioProblem, TrajectoryLog, plan,
};
use crate::prelude::*;
use crate::scenario::{ControllerSpec, Scenario, spawn_start};
use crate::seed::mix;
use crate::sim::SimStatus;
use crate::terrain::spawn_map;
use rand::SeedableRng;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

const SALT_PLAN: u64 = 0x4d43_5453_0000_0001;

/// What to generate.
#[derive(Clone, Debug)]
pub struct DatasetJob {
    /// Root folder (the Minari datasets path).
    pub root: PathBuf,
    /// Dataset name (`deadstick/<name>-v0`).
    pub name: String,
    /// Episodes to keep.
    pub episodes: u64,
    /// Give up after this many attempts.
    pub max_attempts: u64,
    /// Attempts per batch.
    pub batch: u64,
    /// The group whose start distribution, aircraft and planner settings are used (default:
    /// the first `Mcts` group, else the first group with the paper's planner settings).
    pub group: Option<String>,
}

/// Why a job stopped early or could not start.
#[derive(Debug, thiserror::Error)]
pub enum DatasetJobError {
    /// Bad scenario or group.
    #[error("{0}")]
    Scenario(#[from] crate::scenario::ScenarioError),
    /// Writing failed.
    #[error("{0}")]
    Dataset(#[from] crate::dataset::DatasetError),
    /// Anything else, said plainly.
    #[error("{0}")]
    Other(String),
}

/// The outcome of one attempt.
struct Attempt {
    index: u64,
    seed: u64,
    start: GliderState,
    in_field_plan: bool,
    success: bool,
    log: Vec<[f32; 5]>,
}

/// Runs the job; `progress` sees the stats after every batch. Returns the final stats; when
/// the attempts run out first, the dataset holds what was kept and the error says so.
pub fn generate_dataset(
    s: &Scenario,
    job: &DatasetJob,
    threads: usize,
    mut progress: impl FnMut(&JobStats),
) -> Result<JobStats, DatasetJobError> {
    crate::scenario::validate::check_name(&job.name)
        .map_err(|m| DatasetJobError::Other(format!("dataset name: {m}")))?;
    let gi = match &job.group {
        Some(name) => s
            .groups
            .iter()
            .position(|g| &g.name == name)
            .ok_or_else(|| {
                DatasetJobError::Other(format!("no group named `{name}` in the scenario"))
            })?,
        None => first_mcts_group(s).unwrap_or(0),
    };
    let group = &s.groups[gi];
    let mcfg = match &group.controller {
        ControllerSpec::Mcts(c) => c.clone(),
        _ => MctsConfig::default(),
    };
    let mi = s.map_index(group).unwrap_or(0);
    let m = &s.maps[mi];
    let sp = ScenarioProblem::new(s, gi)?;
    let (grid, goal, params) = (&sp.grid, sp.goal, sp.params);
    let data = data_dir(&job.root, &job.name);
    std::fs::create_dir_all(&data)
        .map_err(|e| DatasetJobError::Other(format!("{}: {e}", data.display())))?;
    let scen_path = data
        .parent()
        .map(|p| p.join("scenario.ron"))
        .unwrap_or_default();
    write_atomic(&scen_path, s.to_ron().as_bytes())
        .map_err(|e| DatasetJobError::Other(format!("{}: {e}", scen_path.display())))?;
    let job_path = data
        .parent()
        .map(|p| p.join("job.json"))
        .unwrap_or_default();
    let mut stats: JobStats = std::fs::read_to_string(&job_path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    // The job file is written after every batch. Episodes written after it (just before an
    // interruption) are planned and written again, byte for byte the same (every attempt is
    // keyed by its index), so the counts stay exactly those of an uninterrupted job. Fewer
    // episodes on disk than the job file says (some were removed) means starting over.
    if existing_episodes(&data) < stats.kept {
        stats = JobStats::default();
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| DatasetJobError::Other(e.to_string()))?;
    let tile_m = m.terrain.tile_m;
    let bounds = ObsBounds::new(grid.extent, s.limits.z_max_m, params.bank_limit);
    progress(&stats);
    while stats.kept < job.episodes && stats.tried < job.max_attempts {
        let first = stats.tried;
        let last = (first + job.batch).min(job.max_attempts);
        let plans: Vec<(u64, u64, GliderState, Plan)> = pool.install(|| {
            (first..last)
                .into_par_iter()
                .map(|i| {
                    let start = spawn_start(s, gi, i as u32, tile_m);
                    let seed = mix(s.seed ^ SALT_PLAN, i);
                    let p = plan(
                        &sp.from(start),
                        &mcfg,
                        &mut rand_pcg::Pcg64Mcg::seed_from_u64(seed),
                    );
                    (i, seed, start, p)
                })
                .collect()
        });
        let attempts = replay(s, grid, mi, &params, goal.pos, goal.field, plans, threads);
        for a in attempts {
            stats.tried = a.index + 1;
            stats.planned_in_field += a.in_field_plan as u64;
            if !a.success {
                continue;
            }
            let ep = episode_of(stats.kept, &a, goal.pos.to_array(), (&m.name, m.seed));
            write_episode(&data, &ep)?;
            stats.kept += 1;
            stats.steps += ep.actions.len() as u64;
            if stats.kept >= job.episodes {
                break;
            }
        }
        write_atomic(
            &job_path,
            serde_json::to_string(&stats).unwrap_or_default().as_bytes(),
        )
        .map_err(|e| DatasetJobError::Other(format!("{}: {e}", job_path.display())))?;
        progress(&stats);
    }
    let env = EnvOrigin {
        scenario: std::fs::canonicalize(&scen_path).unwrap_or(scen_path.clone()),
        group: group.name.clone(),
        max_episode_steps: s.limits.max_steps,
    };
    write_metadata(&data, &job.name, stats.kept, stats.steps, bounds, &env)?;
    if stats.kept < job.episodes {
        return Err(DatasetJobError::Other(format!(
            "kept only {} of {} episodes after {} attempts (the limit): from this start distribution the goal is rarely reachable; the dataset in {} holds what was kept",
            stats.kept,
            job.episodes,
            stats.tried,
            data.display()
        )));
    }
    Ok(stats)
}

fn episode_of(id: u64, a: &Attempt, goal: [f32; 2], map: (&str, u64)) -> Episode {
    let s0 = a.start;
    let th0 = s0.heading();
    let mut observations = vec![observation(s0.pos.x, s0.pos.y, s0.pos.z, th0, goal, 0.0)];
    let mut actions = Vec::with_capacity(a.log.len());
    for r in &a.log {
        actions.push(r[4]);
        observations.push(observation(r[0], r[1], r[2], r[3], goal, r[4]));
    }
    let t = actions.len();
    let mut rewards = vec![0.0; t];
    let mut terminations = vec![false; t];
    if t > 0 {
        rewards[t - 1] = 1.0;
        terminations[t - 1] = true;
    }
    Episode {
        id,
        attempt: a.index,
        seed: a.seed,
        start: [s0.pos.x, s0.pos.y, s0.pos.z, th0],
        goal,
        map: (map.0.to_string(), map.1),
        observations,
        actions,
        rewards,
        terminations,
        truncations: vec![false; t],
    }
}

/// Flies every plan in one engine world and reports each attempt's outcome and trajectory.
#[allow(clippy::too_many_arguments)]
fn replay(
    s: &Scenario,
    grid: &MapGrid,
    mi: usize,
    params: &GlideParams,
    goal: Vec2,
    field: u32,
    plans: Vec<(u64, u64, GliderState, Plan)>,
    threads: usize,
) -> Vec<Attempt> {
    let mut opts = RunOptions::single(64);
    opts.threads = threads;
    let mut app = App::new();
    app.add_plugins((
        DeadstickPlugins {
            sim: crate::app::sim_config(s, &opts),
        },
        ReplayPlugin,
    ));
    app.finish();
    app.cleanup();
    let w = app.world_mut();
    spawn_map(w, MapId(mi as u16), grid.clone(), false);
    w.resource_mut::<AircraftTable>().0.push(*params);
    let mut meta = Vec::new();
    for (k, (i, seed, start, p)) in plans.into_iter().enumerate() {
        let surface = grid.data.kinds[grid.cell_clamped(start.pos.x, start.pos.y)];
        let e = spawn_aircraft(
            w,
            AircraftSpawn {
                state: start,
                ty: AircraftType(0),
                map: MapId(mi as u16),
                goal: Goal { pos: goal, field },
                id: AircraftId {
                    group: 0,
                    index: k as u32,
                },
                rng_seed: seed,
                surface,
            },
            (ReplayBanks(p.banks), TrajectoryLog::default()),
        );
        meta.push((e, i, seed, start, p.predicted_in_field));
    }
    while app.world().resource::<SimStatus>().active > 0 {
        app.update();
    }
    let w = app.world_mut();
    meta.into_iter()
        .map(|(e, index, seed, start, in_field_plan)| {
            let success = w.get::<OutcomeRecord>(e).is_some_and(|r| r.success());
            let log = w
                .get::<TrajectoryLog>(e)
                .map(|l| l.0.clone())
                .unwrap_or_default();
            Attempt {
                index,
                seed,
                start,
                in_field_plan,
                success,
                log,
            }
        })
        .collect()
}

/// The index of the scenario's first `Mcts` group.
pub fn first_mcts_group(s: &Scenario) -> Option<usize> {
    s.groups
        .iter()
        .position(|g| matches!(g.controller, ControllerSpec::Mcts(_)))
}

/// The default dataset root and name for a scenario.
pub fn default_root(s: &Scenario) -> (PathBuf, String) {
    (Path::new("datasets").to_path_buf(), s.name.clone())
}
