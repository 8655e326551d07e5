//! `engine dataset`: IS-MCTS demonstrations as a Minari dataset (PAPER §5).
//!
//! The planner is [`crate::plugins::mcts::plan`]. When the job's group is a `Scripted` one,
//! the teacher is that scripted controller instead: it flies every attempt's world closed loop
//! (re-planning every step), and the banks it flew stand for the plan (replayed, perturbed and
//! smoothed as a plan is). The replays fly in an engine world with the
//! MCTS plugin's [`ReplayPlugin`]; the episodes are written in the format of
//! [`crate::dataset`], with observations from the one builder, [`crate::observation`].
//!
//! **Worlds.** Without a `dataset` section the scenario's first MCTS group gives the one map,
//! goal and start box (the paper's dataset, observation v1): attempt i uses the i-th start
//! and its own planner seed. With `dataset: Some(Worlds(…))` ([`crate::scenario::worlds`])
//! attempt i flies in its own world: a terrain seed, a goal, a start and a wind drawn for it.
//!
//! Attempts are planned in parallel, then replayed in the full simulation — a real engine
//! world with ground roll, obstacles, crops and water, where each aircraft flies its planned
//! banks and then wings level. The paper's dataset keeps only safe landings inside the target
//! field. A world distribution keeps failed attempts too (reward 0, terminated or truncated
//! as the simulation ended them, `success: false` in the episode metadata) and, for every
//! plan, `perturbed` replays whose banks carry an offset for a few steps, whatever their
//! outcome (`perturbed: true`): contrast for a value function and for offline RL. With
//! `smooth_steps`, each plan is also flown smoothed, and the smoothed flight is the
//! demonstration when it lands in the field. With a `learner` (DAgger, not offline), a BC
//! model first flies each attempt's world from its start, and the planner plans again from
//! states it flew to (`from_learner: true`). Episodes are written in attempt order (the
//! plan's, then its perturbed replays, then the plans from its learner's states), until the
//! requested number of episodes. Attempts for which no world can be drawn (no grass field
//! large enough, no start on the map, in observation v3 a goal field with no strip unless
//! `stripless_goals` keeps them with blank strip entries) and their reasons are counted in
//! `job.json`. Attempts run in batches, and an attempt's episodes depend on neither its
//! batch nor the thread count. After every batch the whole episodes and `job.json` are on disk: an
//! interrupted job resumes from the last batch in `job.json` (episodes written after it are
//! written again, identically), so its dataset and `job.json` end byte for byte as an
//! uninterrupted job's.
//!
//! **Speed.** A batch's episodes are written (a serial pass) while the next batch is
//! planned on the cores it leaves, and the next batch is planned only when the one being
//! written cannot complete the job (what a batch keeps is known before it is written). The
//! maps a distribution generates stay cached within a memory budget (`MAP_CACHE_BYTES`, 3 GiB):
//! attempts visit the maps in turn, so without the cache every round of attempts made every
//! map again. A batch's replay world holds each of its maps as the grid alone, a shared
//! handle ([`spawn_map_grid`]): spawning 256 maps' obstacle entities and copying their grids
//! took 0.6–0.7 s of each batch on one core, while the flights themselves take 20 ms. None
//! of these changes a byte of the dataset.

use crate::aircraft::{AircraftId, AircraftSpawn, AircraftTable, spawn_aircraft};
use crate::app::{DeadstickPlugins, RunOptions};
use crate::dataset::{
    EnvOrigin, Episode, JobStats, ObsSpace, data_dir, existing_episodes, write_episode,
    write_metadata,
};
use crate::fsutil::write_atomic;
use crate::observation::{ObsBounds, ObsVersion, observation, v2, v3};
use crate::plugins::mcts::{
    MctsConfig, PlanProblem, ReplayBanks, ReplayPlugin, ScenarioProblem, TeacherNoise,
    TrajectoryLog, plan,
};
use crate::plugins::scripted::ScriptedConfig;
use crate::prelude::*;
use crate::scenario::worlds::{GoalStrip, LearnerStates, MapWorld, Worlds};
use crate::scenario::{ControllerSpec, Scenario, spawn_start};
use crate::seed::mix;
use crate::sim::SimStatus;
use crate::sites::{LandingSite, Site, goal_site, goal_strips};
use crate::terrain::spawn_map_grid;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

const SALT_PLAN: u64 = 0x4d43_5453_0000_0001;
const SALT_PERTURB: u64 = 0x5045_5254_0000_0001;
const SALT_LEARNER: u64 = 0x4c45_4152_0000_0001;
const SALT_NOISE: u64 = 0x4e4f_4953_0000_0001;
const SALT_STRIP: u64 = 0x5354_5249_0000_0001;

/// Attempts per batch of `engine dataset`: a batch ends with a tail in which the cores that
/// finished their plans wait for the last one, and 256 attempts make that tail a small part
/// of the batch (measured on `general.ron`'s 8 000 episodes: 182 s against 196.5 s with 64,
/// the same bytes). Near the job's end a batch shrinks to the episodes still wanted (at least
/// [`MIN_BATCH`] attempts), so a small job plans no full batch that it would not write.
pub const BATCH: u64 = 256;

/// The smallest batch a job shrinks to near its end.
pub const MIN_BATCH: u64 = 64;

/// The memory generated maps may keep between batches, bytes (about 2 MB a map on 256², so
/// 1 000 maps fit; 1024² maps are 16 times larger).
const MAP_CACHE_BYTES: usize = 3 << 30;

/// One attempt of a batch in index order, or the reason it has no world.
type Event = (u64, Option<Attempt>, Option<&'static str>);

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
    /// Attempts per batch (at most; [`BATCH`] for `engine dataset`).
    pub batch: u64,
    /// The group whose start distribution, aircraft and teacher are used (default: the first
    /// `Mcts` group, else the first group with the paper's planner settings). A `Scripted`
    /// group's controller is the teacher, flown closed loop; any other group's is the planner.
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

/// One attempt's world, ready to plan: the map (an index into the batch's maps), goal,
/// start and aircraft.
struct Drawn {
    index: u64,
    /// 0: the attempt's start; k > 0: the k-th state its learner flew to.
    sub: u32,
    map: Arc<MapWorld>,
    goal: Goal,
    start: GliderState,
    params: GlideParams,
    /// The goal's landing strip, for observation v3 and the scripted teacher.
    strip: Option<Site>,
}

/// What a replayed flight of an attempt is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    /// The plan (smoothed, when the distribution smooths).
    Plan,
    /// The raw plan beside its smoothed form: the demonstration only if the smoothed one
    /// fails.
    Raw,
    /// A perturbed replay of the plan.
    Perturbed,
}

/// One replayed flight of an attempt (the plan's, or a perturbed replay).
struct Flight {
    role: Role,
    perturbed: bool,
    outcome: Option<OutcomeRecord>,
    log: Vec<[f32; 5]>,
}

/// The outcome of one attempt.
struct Attempt {
    drawn: Drawn,
    seed: u64,
    in_field_plan: bool,
    flights: Vec<Flight>,
    /// A noisy teacher's clean commands: the labels of the plan's flight.
    labels: Option<Vec<f32>>,
}

impl Flight {
    /// Whether this flight can become an episode: with smoothing (`use_smoothed` from
    /// [`Attempt::smoothing`]) one of the plan's two flights is dropped.
    fn chosen(&self, use_smoothed: bool) -> bool {
        !((self.role == Role::Raw && use_smoothed) || (self.role == Role::Plan && !use_smoothed))
    }

    fn success(&self) -> bool {
        self.outcome.is_some_and(|r| r.success())
    }
}

impl Attempt {
    /// (whether the plan was also flown raw, whether the smoothed flight is the
    /// demonstration): the smoothed one is, if it lands in the field or the raw one does not.
    fn smoothing(&self) -> (bool, bool) {
        let ok_of = |role: Role| self.flights.iter().any(|f| f.role == role && f.success());
        let has_raw = self.flights.iter().any(|f| f.role == Role::Raw);
        (has_raw, !has_raw || ok_of(Role::Plan) || !ok_of(Role::Raw))
    }

    /// How many episodes the attempt gives (before the job's limit cuts it).
    fn kept_episodes(&self, keep_failures: bool) -> u64 {
        let (_, use_smoothed) = self.smoothing();
        self.flights
            .iter()
            .filter(|f| f.chosen(use_smoothed) && (keep_failures || f.success()))
            .count() as u64
    }
}

/// Where the job's worlds come from.
enum Source<'a> {
    /// The paper's: one map, goal and start box.
    Single(Arc<MapWorld>, Goal, GlideParams),
    /// A world distribution over many maps.
    Many(&'a Worlds, HashMap<u32, Arc<MapWorld>>),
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
    let group = s.groups.get(gi).ok_or_else(|| {
        DatasetJobError::Other("the scenario has no group to take the aircraft from".into())
    })?;
    let mcfg = match &group.controller {
        ControllerSpec::Mcts(c) => c.clone(),
        _ => MctsConfig::default(),
    };
    // A scripted group teaches closed loop: it flies every world, and its banks are the plan.
    let scripted = match &group.controller {
        ControllerSpec::Scripted(c) => Some(c.clone()),
        _ => None,
    };
    let noise = s.dataset.as_ref().map_or((0.0, 0.0), |w| {
        (w.teacher_noise_deg.to_radians(), w.teacher_noise_rho)
    });
    if noise.0 > 0.0 && scripted.is_none() {
        return Err(DatasetJobError::Other(format!(
            "dataset.teacher_noise_deg: teacher noise needs a closed-loop teacher, and group `{}` is not a `Scripted` one",
            group.name
        )));
    }
    let mi = s.map_index(group).unwrap_or(0);
    let m = &s.maps[mi];
    let worlds = s.dataset.as_ref();
    let version = match worlds {
        Some(w) => ObsVersion::from_number(w.observation).unwrap_or(ObsVersion::V2),
        None => ObsVersion::V1,
    };
    let mut source = match worlds {
        None => {
            let sp = ScenarioProblem::new(s, gi)?;
            let mw = MapWorld {
                grid: sp.grid,
                poi: None,
                fields: Vec::new(),
            };
            Source::Single(Arc::new(mw), sp.goal, sp.params)
        }
        Some(w) => Source::Many(w, HashMap::new()),
    };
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
    let extent = m.terrain.extent_m();
    let bank_limit = group.aircraft.params().bank_limit;
    let space: ObsSpace = match version {
        ObsVersion::V1 => ObsBounds::new(extent, s.limits.z_max_m, bank_limit).into(),
        ObsVersion::V2 | ObsVersion::V3 => {
            let wind = worlds.map_or(0.0, |w| w.wind_mps.1);
            let bounds = match version {
                ObsVersion::V3 => v3::bounds,
                _ => v2::bounds,
            };
            let (low, high) = bounds(extent, s.limits.z_max_m, bank_limit, wind);
            ObsSpace {
                version,
                low,
                high,
                bank_limit,
            }
        }
    };
    let start_seed = group.start_seed.unwrap_or(s.seed);
    let (perturbed, sigma) = worlds.map_or((0, 0.0), |w| (w.perturbed, w.perturb_deg.to_radians()));
    let keep_failures = worlds.is_some_and(|w| w.keep_failures);
    let learner = worlds.and_then(|w| w.learner.as_ref());
    let stripless = worlds.is_some_and(|w| w.stripless_goals);
    let goal_strip = worlds.map_or(GoalStrip::MostSlack, |w| w.goal_strip);
    let smooth = worlds.map_or(0, |w| w.smooth_steps as usize);
    // One batch, attempts `first..last`: its worlds, plans and replays, as events in index
    // order (an attempt, or the reason it has no world).
    let run_batch = |source: &mut Source, first: u64, last: u64| -> Vec<Event> {
        let mut drawn: Vec<Result<Drawn, (u64, &'static str)>> = Vec::new();
        match source {
            Source::Single(mw, goal, params) => {
                for i in first..last {
                    drawn.push(Ok(Drawn {
                        index: i,
                        sub: 0,
                        map: mw.clone(),
                        goal: *goal,
                        start: spawn_start(s, gi, i as u32, m.terrain.tile_m),
                        params: *params,
                        strip: None,
                    }));
                }
            }
            Source::Many(w, cache) => {
                let mut need: Vec<u32> = (first..last).map(|i| w.map_of(i)).collect();
                need.sort_unstable();
                need.dedup();
                let missing: Vec<u32> = need
                    .iter()
                    .copied()
                    .filter(|k| !cache.contains_key(k))
                    .collect();
                let made: Vec<(u32, MapWorld)> = pool.install(|| {
                    missing
                        .par_iter()
                        .map(|&k| (k, w.make_map(&m.terrain, k)))
                        .collect()
                });
                // Every map of a distribution is kept while the budget lasts (attempts
                // visit the maps in turn, so a map comes back once per round); past it,
                // only this batch's.
                let bytes = |c: &HashMap<u32, Arc<MapWorld>>| -> usize {
                    c.values().map(|mw| mw.grid.approx_bytes()).sum()
                };
                let new: usize = made.iter().map(|(_, mw)| mw.grid.approx_bytes()).sum();
                if bytes(cache) + new > MAP_CACHE_BYTES {
                    cache.retain(|k, _| need.binary_search(k).is_ok());
                }
                for (k, mw) in made {
                    cache.insert(k, Arc::new(mw));
                }
                for i in first..last {
                    let mw = cache[&w.map_of(i)].clone();
                    drawn.push(
                        w.draw(s.seed, i, &mw, group, start_seed)
                            .map(|wd| Drawn {
                                index: i,
                                sub: 0,
                                map: mw.clone(),
                                goal: Goal {
                                    pos: wd.goal.0,
                                    field: wd.goal.1,
                                },
                                start: wd.start,
                                params: wd.params,
                                strip: None,
                            })
                            .map_err(|why| (i, why)),
                    );
                }
            }
        }
        let mut ok = Vec::new();
        let mut no_world = Vec::new();
        for d in drawn {
            match d {
                // Observation v3 describes the goal's strip: a goal without one has no world,
                // unless the distribution keeps such goals (blank strip entries).
                Ok(mut d) if version.sees_strip() => {
                    let (grid, so) = (&d.map.grid, &s.landing.sites);
                    d.strip = match goal_strip {
                        GoalStrip::MostSlack => {
                            goal_site(grid, d.goal.pos, d.goal.field, &d.params, so)
                        }
                        GoalStrip::Any => {
                            let all = goal_strips(grid, d.goal.pos, d.goal.field, &d.params, so);
                            let mut r = rand_pcg::Pcg64Mcg::seed_from_u64(mix(
                                s.seed ^ SALT_STRIP,
                                d.index,
                            ));
                            (!all.is_empty()).then(|| all[r.random_range(0..all.len())])
                        }
                    };
                    match d.strip {
                        Some(_) => ok.push(d),
                        None if stripless => ok.push(d),
                        None => {
                            no_world.push((d.index, "no strip through the goal holds the roll"))
                        }
                    }
                }
                Ok(d) => ok.push(d),
                Err(e) => no_world.push(e),
            }
        }
        if let Some(l) = learner {
            let more = learner_states(s, &ok, l, threads);
            ok.extend(more);
        }
        // A closed-loop teacher flies every world first; the banks it flew are its plan.
        let flown: Vec<Option<Taught>> = match &scripted {
            Some(c) => fly_teacher(s, &ok, c, noise, threads)
                .into_iter()
                .map(Some)
                .collect(),
            None => ok.iter().map(|_| None).collect(),
        };
        let planned: Vec<Planned> = pool.install(|| {
            ok.into_par_iter()
                .zip(flown)
                .map(|(d, flown)| {
                    let seed = plan_seed(s.seed, &d);
                    let (plan_banks, in_field, labels) = match flown {
                        Some(t) => (t.banks, t.in_field, t.labels),
                        None => {
                            let problem = PlanProblem {
                                start: d.start,
                                params: &d.params,
                                grid: &d.map.grid,
                                goal: d.goal.pos,
                                field: d.goal.field,
                                z_max: s.limits.z_max_m,
                                dt: s.limits.dt_s,
                            };
                            let p = plan(
                                &problem,
                                &mcfg,
                                &mut rand_pcg::Pcg64Mcg::seed_from_u64(seed),
                            );
                            (p.banks, p.predicted_in_field, None)
                        }
                    };
                    let mut banks = Vec::new();
                    let main = if smooth > 1 {
                        let sm = smooth_banks(&plan_banks, smooth, d.params.bank_limit);
                        banks.push((sm.clone(), Role::Plan));
                        banks.push((plan_banks, Role::Raw));
                        sm
                    } else {
                        banks.push((plan_banks.clone(), Role::Plan));
                        plan_banks
                    };
                    let mut r = rand_pcg::Pcg64Mcg::seed_from_u64(mix(seed ^ SALT_PERTURB, 0));
                    // Perturbed replays of the attempt's own plan only.
                    for _ in 0..if d.sub == 0 { perturbed } else { 0 } {
                        banks.push((
                            perturb(&main, sigma, d.params.bank_limit, &mut r),
                            Role::Perturbed,
                        ));
                    }
                    (d, seed, banks, in_field, labels)
                })
                .collect()
        });
        let mut attempts = replay(s, planned, threads);
        attempts.sort_by_key(|a| (a.drawn.index, a.drawn.sub));
        // Merge the attempts without a world back in, in index order.
        let mut events: Vec<Event> = attempts
            .into_iter()
            .map(|a| (a.drawn.index, Some(a), None))
            .chain(no_world.into_iter().map(|(i, why)| (i, None, Some(why))))
            .collect();
        events.sort_by_key(|e| e.0);
        events
    };
    // Writes a batch's episodes in order until the job has its episodes, then `job.json`.
    let write_batch = |stats: &mut JobStats, events: Vec<Event>| -> Result<(), DatasetJobError> {
        'attempts: for (index, a, why) in events {
            stats.tried = index + 1;
            let Some(a) = a else {
                *stats
                    .failed
                    .entry(format!("no world: {}", why.unwrap_or("?")))
                    .or_insert(0) += 1;
                continue;
            };
            let from_learner = a.drawn.sub > 0;
            if !from_learner {
                stats.planned_in_field += a.in_field_plan as u64;
            }
            let (has_raw, use_smoothed) = a.smoothing();
            stats.smoothed += (has_raw && use_smoothed) as u64;
            for f in a.flights.iter().filter(|f| f.chosen(use_smoothed)) {
                let success = f.success();
                if from_learner {
                    stats.learner_successes += success as u64;
                } else if !f.perturbed {
                    if success {
                        stats.successes += 1;
                    } else {
                        *stats.failed.entry(failure_label(f.outcome)).or_insert(0) += 1;
                    }
                }
                if !(success || keep_failures) {
                    continue;
                }
                let ep = episode_of(stats.kept, &a, f, version);
                write_episode(&data, &ep)?;
                stats.kept += 1;
                stats.perturbed += f.perturbed as u64;
                stats.from_learner += from_learner as u64;
                stats.steps += ep.actions.len() as u64;
                if stats.kept >= job.episodes {
                    break 'attempts;
                }
            }
        }
        write_atomic(
            &job_path,
            serde_json::to_string(&stats).unwrap_or_default().as_bytes(),
        )
        .map_err(|e| DatasetJobError::Other(format!("{}: {e}", job_path.display())))
    };
    progress(&stats);
    // Batch k is written while batch k + 1 is planned: writing is serial, and planning
    // takes the core it leaves. The next batch is planned only when the one being written
    // cannot complete the job, so no batch is planned that the job does not write (the
    // episodes a batch will keep are known before it is written).
    let mut first = stats.tried;
    let mut pending: Option<Vec<Event>> = None;
    loop {
        let will_keep = pending.as_ref().map_or(0, |ev| {
            ev.iter()
                .filter_map(|e| e.1.as_ref())
                .map(|a| a.kept_episodes(keep_failures))
                .sum::<u64>()
        });
        let plan_next = first < job.max_attempts && stats.kept + will_keep < job.episodes;
        if pending.is_none() && !plan_next {
            break;
        }
        let want = job.episodes.saturating_sub(stats.kept + will_keep);
        let size = job.batch.min(want.max(MIN_BATCH)).max(1);
        let last = (first + size).min(job.max_attempts);
        let (written, next) = pool.install(|| {
            rayon::join(
                || pending.take().map(|ev| write_batch(&mut stats, ev)),
                || plan_next.then(|| run_batch(&mut source, first, last)),
            )
        });
        if let Some(w) = written {
            w?;
            progress(&stats);
        }
        pending = next;
        first = last;
    }
    let env = EnvOrigin {
        scenario: std::fs::canonicalize(&scen_path).unwrap_or(scen_path.clone()),
        group: group.name.clone(),
        max_episode_steps: s.limits.max_steps,
        observation: version,
    };
    // The teacher: the scripted controller flown closed loop, else the planner.
    let algorithm = if scripted.is_some() {
        "scripted"
    } else {
        "IS-MCTS"
    };
    write_metadata(
        &data,
        &job.name,
        stats.kept,
        stats.steps,
        &space,
        &env,
        algorithm,
    )?;
    if stats.kept < job.episodes {
        let why = if stats.failed.is_empty() {
            String::new()
        } else {
            let mut v: Vec<(&String, &u64)> = stats.failed.iter().collect();
            v.sort_by(|a, b| b.1.cmp(a.1));
            format!(
                "; failed attempts by reason: {}",
                v.iter()
                    .map(|(k, n)| format!("{k} {n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        return Err(DatasetJobError::Other(format!(
            "kept only {} of {} episodes after {} attempts (the limit): from this start distribution the goal is rarely reachable{why}; the dataset in {} holds what was kept",
            stats.kept,
            job.episodes,
            stats.tried,
            data.display()
        )));
    }
    Ok(stats)
}

/// The planner seed of an attempt (its start, or the k-th state its learner flew to).
fn plan_seed(scenario_seed: u64, d: &Drawn) -> u64 {
    match d.sub {
        0 => mix(scenario_seed ^ SALT_PLAN, d.index),
        k => mix(mix(scenario_seed ^ SALT_PLAN, d.index), k as u64),
    }
}

/// Flies the scripted teacher closed loop in every attempt's world (one engine world for the
/// batch), with `noise` (σ rad, ρ) on its commands when σ > 0, and returns what it flew per
/// attempt. Each aircraft's random stream is its attempt's planner seed, as the plan's
/// replay's; the noise has its own stream, keyed by the same seed.
fn fly_teacher(
    s: &Scenario,
    ok: &[Drawn],
    cfg: &ScriptedConfig,
    noise: (f32, f32),
    threads: usize,
) -> Vec<Taught> {
    let (app, flown) = fly_attempts(s, ok, threads, |w, map_ids, k, d| {
        let e = spawn_attempt(
            w,
            map_ids,
            d,
            (k * 64) as u32,
            plan_seed(s.seed, d),
            (cfg.clone(), TrajectoryLog::default()),
        );
        // With a strip (observation v3) the teacher lands on the strip the observation
        // describes.
        if let Some(st) = d.strip {
            w.entity_mut(e).insert(LandingSite(st));
        }
        if noise.0 > 0.0 {
            w.entity_mut(e).insert(TeacherNoise {
                sigma: noise.0,
                rho: noise.1,
                offset: 0.0,
                rng: rand_pcg::Pcg64Mcg::seed_from_u64(mix(plan_seed(s.seed, d) ^ SALT_NOISE, 0)),
                labels: Vec::new(),
            });
        }
        e
    });
    let w = app.world();
    flown
        .into_iter()
        .map(|e| {
            let banks = w
                .get::<TrajectoryLog>(e)
                .map(|t| t.0.iter().map(|r| r[4]).collect())
                .unwrap_or_default();
            Taught {
                banks,
                in_field: w.get::<OutcomeRecord>(e).is_some_and(|r| r.success()),
                labels: w.get::<TeacherNoise>(e).map(|n| n.labels.clone()),
            }
        })
        .collect()
}

/// An attempt's world, its planner seed, the flights to replay, whether the plan predicted
/// a stop in the field, and a noisy teacher's clean commands.
type Planned = (Drawn, u64, Vec<(Vec<f32>, Role)>, bool, Option<Vec<f32>>);

/// What the closed-loop teacher flew in one attempt's world.
struct Taught {
    /// The banks it applied (noise included), the plan to replay.
    banks: Vec<f32>,
    /// Whether it stopped in the target field.
    in_field: bool,
    /// Its clean commands when it flew with noise: the labels.
    labels: Option<Vec<f32>>,
}

/// A plan's banks smoothed by a centred moving average of `window` steps (fewer at the ends),
/// clamped to the bank limit: the planner's banks are a random walk, and a policy learns a
/// smooth function of the state better than the noise around it.
fn smooth_banks(banks: &[f32], window: usize, limit: f32) -> Vec<f32> {
    let n = banks.len();
    let h = window / 2;
    let mut prefix = vec![0f64; n + 1];
    for (i, &b) in banks.iter().enumerate() {
        prefix[i + 1] = prefix[i] + b as f64;
    }
    (0..n)
        .map(|i| {
            let (lo, hi) = (i.saturating_sub(h), (i + h + 1).min(n));
            (((prefix[hi] - prefix[lo]) / (hi - lo) as f64) as f32).clamp(-limit, limit)
        })
        .collect()
}

/// A plan's banks with an offset of N(0, σ) held for 5–30 steps from a random step.
fn perturb(banks: &[f32], sigma: f32, limit: f32, r: &mut rand_pcg::Pcg64Mcg) -> Vec<f32> {
    let mut b = banks.to_vec();
    if b.is_empty() {
        return b;
    }
    let t0 = r.random_range(0..b.len());
    let len = r.random_range(5..=30usize);
    let d: f32 = <StandardNormal as Distribution<f32>>::sample(&StandardNormal, r) * sigma;
    for v in b.iter_mut().skip(t0).take(len) {
        *v = (*v + d).clamp(-limit, limit);
    }
    b
}

/// The label of a failed flight in `job.json`.
fn failure_label(o: Option<OutcomeRecord>) -> String {
    match o {
        None => "no outcome".into(),
        Some(r) if r.outcome == crate::episode::Outcome::Landed => {
            "landed outside the target field".into()
        }
        Some(r) => r.outcome.label().to_string(),
    }
}

fn episode_of(id: u64, a: &Attempt, f: &Flight, version: ObsVersion) -> Episode {
    let d = &a.drawn;
    let s0 = d.start;
    let th0 = s0.heading();
    let goal = d.goal.pos.to_array();
    let ctx =
        v2::Context::new(&d.map.grid, d.goal.pos, d.goal.field, &d.params).with_strip(d.strip);
    let obs = |x: f32, y: f32, z: f32, th: f32, prev: f32, out: &mut Vec<f32>| match version {
        ObsVersion::V1 => out.extend_from_slice(&observation(x, y, z, th, goal, prev)),
        ObsVersion::V2 => out.extend_from_slice(&v2::observation(&ctx, x, y, z, th, prev)),
        ObsVersion::V3 => out.extend_from_slice(&v3::observation(&ctx, x, y, z, th, prev)),
    };
    let mut observations = Vec::with_capacity((f.log.len() + 1) * version.dim());
    // The bank flown just before the start: 0 at an attempt's start, the learner's last
    // bank at one of its states.
    obs(
        s0.pos.x,
        s0.pos.y,
        s0.pos.z,
        th0,
        s0.bank,
        &mut observations,
    );
    let mut states = vec![[s0.pos.x, s0.pos.y, s0.pos.z, th0]];
    let mut actions = Vec::with_capacity(f.log.len());
    // The plan's flight of a noisy teacher is labelled with the teacher's clean commands.
    let labels = match (&a.labels, f.role) {
        (Some(l), Role::Plan) => &l[..],
        _ => &[],
    };
    for (t, r) in f.log.iter().enumerate() {
        actions.push(labels.get(t).copied().unwrap_or(r[4]));
        obs(r[0], r[1], r[2], r[3], r[4], &mut observations);
        states.push([r[0], r[1], r[2], r[3]]);
    }
    let t = actions.len();
    let success = f.outcome.is_some_and(|r| r.success());
    let timed_out = f
        .outcome
        .is_some_and(|r| r.outcome == crate::episode::Outcome::TimedOut);
    let mut rewards = vec![0.0; t];
    let mut terminations = vec![false; t];
    let mut truncations = vec![false; t];
    if t > 0 {
        rewards[t - 1] = if success { 1.0 } else { 0.0 };
        if timed_out {
            truncations[t - 1] = true;
        } else {
            terminations[t - 1] = true;
        }
    }
    Episode {
        id,
        attempt: d.index,
        seed: a.seed,
        start: [s0.pos.x, s0.pos.y, s0.pos.z, th0],
        goal,
        map: (d.map.grid.name.clone(), d.map.grid.seed),
        field: d.goal.field,
        wind: d.params.wind.to_array(),
        success,
        perturbed: f.perturbed,
        from_learner: d.sub > 0,
        obs_dim: version.dim(),
        observations,
        states,
        actions,
        rewards,
        terminations,
        truncations,
    }
}

/// Flies every attempt's bank sequences in one engine world (every map of the batch spawned
/// once) and reports each flight's outcome and trajectory.
/// An engine world of the scenario's simulation settings with the replay systems (and every
/// controller plugin), as the dataset job flies its batches.
fn batch_world(s: &Scenario, threads: usize) -> App {
    let mut opts = RunOptions::single(64);
    opts.threads = threads;
    let mut app = App::new();
    app.add_plugins((
        DeadstickPlugins {
            sim: crate::app::sim_config(s, &opts),
        },
        ReplayPlugin,
    ));
    app.insert_resource(crate::sites::CatalogueOptions(s.landing.sites.clone()));
    app.finish();
    app.cleanup();
    app
}

/// Spawns `d`'s map in `w` unless the batch already has it (maps by identity), and registers
/// its aircraft: the map, the aircraft type and the surface under the start.
fn place(
    w: &mut World,
    map_ids: &mut HashMap<usize, MapId>,
    d: &Drawn,
) -> (MapId, AircraftType, u8) {
    let key = Arc::as_ptr(&d.map) as usize;
    let next = MapId(map_ids.len() as u16);
    let id = *map_ids.entry(key).or_insert_with(|| {
        spawn_map_grid(w, next, d.map.grid.clone());
        next
    });
    let ty = {
        let mut t = w.resource_mut::<AircraftTable>();
        t.0.push(d.params);
        AircraftType((t.0.len() - 1) as u16)
    };
    let g = &d.map.grid;
    let surface = g.data.kinds[g.cell_clamped(d.start.pos.x, d.start.pos.y)];
    (id, ty, surface)
}

/// Flies one aircraft per attempt of `ok` in one engine world of the batch until every one has
/// ended; `spawn(world, maps, k, attempt)` spawns attempt k's aircraft (with
/// [`spawn_attempt`]) and gives its entity. Returns the world and the entities, in order.
fn fly_attempts(
    s: &Scenario,
    ok: &[Drawn],
    threads: usize,
    mut spawn: impl FnMut(&mut World, &mut HashMap<usize, MapId>, usize, &Drawn) -> Entity,
) -> (App, Vec<Entity>) {
    let mut app = batch_world(s, threads);
    let w = app.world_mut();
    let mut map_ids: HashMap<usize, MapId> = HashMap::new();
    let flown = ok
        .iter()
        .enumerate()
        .map(|(k, d)| spawn(w, &mut map_ids, k, d))
        .collect();
    while app.world().resource::<SimStatus>().active > 0 {
        app.update();
    }
    (app, flown)
}

/// Spawns an aircraft at `d`'s start in its world (see [`place`]) with `bundle` as its
/// controller: aircraft `index` of group 0, with the random stream `rng_seed`.
fn spawn_attempt(
    w: &mut World,
    map_ids: &mut HashMap<usize, MapId>,
    d: &Drawn,
    index: u32,
    rng_seed: u64,
    bundle: impl Bundle,
) -> Entity {
    let (map, ty, surface) = place(w, map_ids, d);
    spawn_aircraft(
        w,
        AircraftSpawn {
            state: d.start,
            ty,
            map,
            goal: d.goal,
            id: AircraftId { group: 0, index },
            rng_seed,
            surface,
        },
        bundle,
    )
}

/// Flies the learner from every attempt's start in one engine world and draws, per attempt,
/// up to `l.states` of its airborne steps at least `l.min_height_m` high (with
/// `l.failures_only`, only from the flights that do not succeed): the further starts
/// of the planner ([`LearnerStates`]). Each state is keyed by (attempt, k), its draw by the
/// attempt's seed, so the result does not depend on the batch or the thread count.
fn learner_states(s: &Scenario, ok: &[Drawn], l: &LearnerStates, threads: usize) -> Vec<Drawn> {
    // The learner flies to the attempt's strip: its own choice for a fixed goal is the
    // strip with the most slack, so only another choice needs telling.
    let told = s
        .dataset
        .as_ref()
        .is_some_and(|w| w.goal_strip != GoalStrip::MostSlack);
    let (app, flown) = fly_attempts(s, ok, threads, |w, map_ids, k, d| {
        let e = spawn_attempt(
            w,
            map_ids,
            d,
            k as u32,
            mix(s.seed ^ SALT_LEARNER, d.index),
            (
                crate::plugins::learned::BcConfig {
                    model: l.model.clone(),
                },
                TrajectoryLog::default(),
            ),
        );
        if told && let Some(st) = d.strip {
            w.entity_mut(e).insert(LandingSite(st));
        }
        e
    });
    let w = app.world();
    let mut out = Vec::new();
    for (d, e) in ok.iter().zip(flown) {
        if l.failures_only && w.get::<OutcomeRecord>(e).is_some_and(|o| o.success()) {
            continue;
        }
        let log = w.get::<TrajectoryLog>(e).map(|t| &t.0[..]).unwrap_or(&[]);
        // Step t's row is the state after step t; the learner flew on from there.
        let airborne: Vec<usize> = (0..log.len())
            .filter(|&t| log[t][2] >= l.min_height_m.max(1e-3))
            .collect();
        let mut r = rand_pcg::Pcg64Mcg::seed_from_u64(mix(s.seed ^ SALT_LEARNER, d.index));
        let mut picked: Vec<usize> = Vec::new();
        for _ in 0..(l.states as usize).min(airborne.len()) {
            // Distinct steps: draw among those not yet picked.
            let rest: Vec<usize> = airborne
                .iter()
                .copied()
                .filter(|t| !picked.contains(t))
                .collect();
            picked.push(rest[r.random_range(0..rest.len())]);
        }
        picked.sort_unstable();
        for (k, t) in picked.into_iter().enumerate() {
            let [x, y, z, th, bank] = log[t];
            let mut start = GliderState::new(Vec3::new(x, y, z), th);
            start.bank = bank;
            out.push(Drawn {
                index: d.index,
                sub: k as u32 + 1,
                map: d.map.clone(),
                goal: d.goal,
                start,
                params: d.params,
                strip: d.strip,
            });
        }
    }
    out
}

fn replay(s: &Scenario, planned: Vec<Planned>, threads: usize) -> Vec<Attempt> {
    let mut app = batch_world(s, threads);
    let w = app.world_mut();
    // Maps by identity: an attempt's map is spawned once per batch.
    let mut map_ids: HashMap<usize, MapId> = HashMap::new();
    let mut out = Vec::new();
    let mut meta: Vec<Vec<(Entity, Role)>> = Vec::new();
    for (k, (d, seed, banks, in_field_plan, labels)) in planned.into_iter().enumerate() {
        let (id, ty, surface) = place(w, &mut map_ids, &d);
        let mut flights = Vec::new();
        for (j, (b, role)) in banks.into_iter().enumerate() {
            let e = spawn_aircraft(
                w,
                AircraftSpawn {
                    state: d.start,
                    ty,
                    map: id,
                    goal: d.goal,
                    id: AircraftId {
                        group: 0,
                        index: (k * 64 + j) as u32,
                    },
                    rng_seed: if j == 0 { seed } else { mix(seed, j as u64) },
                    surface,
                },
                (ReplayBanks(b), TrajectoryLog::default()),
            );
            flights.push((e, role));
        }
        meta.push(flights);
        out.push((d, seed, in_field_plan, labels));
    }
    while app.world().resource::<SimStatus>().active > 0 {
        app.update();
    }
    let w = app.world_mut();
    out.into_iter()
        .zip(meta)
        .map(|((drawn, seed, in_field_plan, labels), fl)| Attempt {
            drawn,
            seed,
            in_field_plan,
            labels,
            flights: fl
                .into_iter()
                .map(|(e, role)| Flight {
                    role,
                    perturbed: role == Role::Perturbed,
                    outcome: w.get::<OutcomeRecord>(e).copied(),
                    log: w
                        .get::<TrajectoryLog>(e)
                        .map(|l| l.0.clone())
                        .unwrap_or_default(),
                })
                .collect(),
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
