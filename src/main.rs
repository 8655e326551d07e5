//! `engine`: the deadstick command line.
//!
//! * `engine run FILE` flies every aircraft of a scenario in one world, prints a summary table
//!   per group and writes `results.json` (and the resolved scenario) into the run folder.
//! * `engine map FILE --png PATH` draws a scenario's map.

use anyhow::Context;
use clap::{Parser, Subcommand};
use deadstick::app::{RunOptions, run_scenario_with};
use deadstick::fsutil::write_atomic;
use deadstick::scenario::Scenario;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "engine",
    version,
    about = "deadstick: engine-out forced-landing simulation engine"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Fly every aircraft of a scenario in one world and report who lands.
    Run {
        /// Scenario file (RON), e.g. scenarios/default.ron.
        file: PathBuf,
        /// Override the scenario's master seed (starts and per-aircraft random streams).
        #[arg(long)]
        seed: Option<u64>,
        /// Run folder for results.json and the resolved scenario
        /// (default: the scenario's outputs.dir, else runs/<name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads (default: all cores). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Record the run to this Rerun file (.rrd), for playback with `rerun FILE`.
        #[cfg(feature = "rerun")]
        #[arg(long, value_name = "PATH")]
        rrd: Option<PathBuf>,
        /// Stream the run to a newly spawned Rerun viewer (`rerun` must be on PATH).
        #[cfg(feature = "rerun")]
        #[arg(long, conflicts_with_all = ["rrd", "connect"])]
        spawn: bool,
        /// Stream the run to a running Rerun viewer (default: the local one).
        #[cfg(feature = "rerun")]
        #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = "", conflicts_with = "rrd")]
        connect: Option<String>,
        /// Fly only slice I of N of the groups (group k when k mod N = I), for job arrays;
        /// `engine merge` combines the slices into the report of a single run.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
    },
    /// Combine the results of `engine run --shard I/N` runs into one report.
    Merge {
        /// Run folders (each with results.json), one per shard.
        dirs: Vec<PathBuf>,
        /// Output folder for the merged results.json, summary.csv and success.png.
        #[arg(long)]
        out: PathBuf,
    },
    /// Generate IS-MCTS demonstrations as a Minari dataset (resumes an interrupted run).
    Dataset {
        /// Scenario file (RON): its first Mcts group (or --group) gives the start
        /// distribution, aircraft, goal and planner settings.
        file: PathBuf,
        /// Dataset root (the Minari datasets path); the data go to
        /// <out>/deadstick/<name>-v0/data.
        #[arg(long, default_value = "datasets")]
        out: PathBuf,
        /// Episodes to keep (safe landings in the target field).
        #[arg(long, default_value_t = 500)]
        episodes: u64,
        /// Dataset name (default: the scenario's name).
        #[arg(long)]
        name: Option<String>,
        /// Group to take the starts and settings from.
        #[arg(long)]
        group: Option<String>,
        /// Give up after this many attempts (default: 10 × episodes + 100).
        #[arg(long)]
        max_attempts: Option<u64>,
        /// Worker threads (default: all cores). The dataset does not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Train the BC policy, dynamics and value networks on a dataset (resumes a stopped run).
    Train {
        /// Training file (RON): dataset, output folder, network sizes, optimiser settings.
        file: PathBuf,
        /// Log the losses to this Rerun file (.rrd) as well.
        #[cfg(feature = "rerun")]
        #[arg(long, value_name = "PATH")]
        rrd: Option<PathBuf>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Scenario → IS-MCTS dataset → trained models → evaluation table, in one command.
    Pipeline {
        /// Scenario file (RON) with an Mcts group (the demonstrations) to learn from.
        file: PathBuf,
        /// Work folder (dataset/, models/, eval/).
        #[arg(long, default_value = "runs/pipeline")]
        out: PathBuf,
        /// `small` (the shipped models' recipe: 500 episodes, 2 × 256 networks, 20 000 steps
        /// with a cosine decay; about 5 minutes on 2 cores) or `paper` (the paper's 2 × 500
        /// networks, otherwise the same; about 3 times longer).
        #[arg(long, default_value = "small")]
        preset: String,
        /// Aircraft per controller in the evaluation.
        #[arg(long, default_value_t = 100)]
        eval: u32,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
    },
    /// Summarise a dataset and draw all its trajectories over the map (PNG).
    DatasetInfo {
        /// Dataset folder (<root>/deadstick/<name>-v0).
        dir: PathBuf,
        /// Output PNG (default: <dir>/trajectories.png).
        #[arg(long)]
        png: Option<PathBuf>,
    },
    /// Write the base image, the map and a camera frame of one aircraft as PNGs.
    Render {
        /// Scenario file (RON).
        file: PathBuf,
        /// Aircraft index, counting through the groups in order (default 0).
        #[arg(long, default_value_t = 0)]
        aircraft: usize,
        /// Simulation step of the camera frame (default 0: the start). An aircraft that ended
        /// earlier is shown where it stopped.
        #[arg(long, default_value_t = 0)]
        step: u64,
        /// Output folder (base.png, map.png, camera_a<K>_s<T>.png).
        #[arg(long)]
        out: PathBuf,
    },
    /// Draw a scenario's map (terrain colours, obstacles, target field, goal) as a PNG.
    Map {
        /// Scenario file (RON).
        file: PathBuf,
        /// Output PNG path.
        #[arg(long)]
        png: PathBuf,
        /// Which map of the scenario (by name; default: the first).
        #[arg(long)]
        map: Option<String>,
        /// Pixels per tile.
        #[arg(long, default_value_t = 4)]
        scale: u32,
    },
}

/// A progress bar of `len` steps with `template` (hidden with `--quiet`): the one place the
/// commands' bars are set up.
fn progress_bar(len: u64, quiet: bool, template: &str) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(len)
    };
    bar.set_style(ProgressStyle::with_template(template).expect("static template"));
    bar
}

/// The error and its causes, joined by ": ", leaving out a cause whose text the message
/// already holds (library errors print their cause themselves, so `{:#}` would say it twice).
fn error_text(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_text(&e));
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    // The learned controllers' matrix kernels (`DEADSTICK_MATMUL`): a value it refuses would
    // otherwise fly with gemm's own choice without a word.
    deadstick::learn::matmul_kernels_from_env().map_err(anyhow::Error::msg)?;
    match cli.cmd {
        Cmd::Run {
            file,
            seed,
            out,
            threads,
            quiet,
            #[cfg(feature = "rerun")]
            rrd,
            #[cfg(feature = "rerun")]
            spawn,
            #[cfg(feature = "rerun")]
            connect,
            shard,
        } => {
            let mut s = Scenario::load(&file)?;
            if let Some(seed) = seed {
                s.set_seed(seed);
            }
            let shard = shard.as_deref().map(parse_shard).transpose()?;
            if let Some((_, n)) = shard {
                anyhow::ensure!(
                    n as usize <= s.groups.len(),
                    "--shard: {n} shards for {} groups (cells); use at most {}",
                    s.groups.len(),
                    s.groups.len()
                );
            }
            let mut opts = RunOptions::default();
            if let Some(t) = threads {
                anyhow::ensure!(t >= 1, "--threads must be at least 1");
                opts.threads = t;
            }
            #[cfg(feature = "rerun")]
            {
                use deadstick::plugins::rerun::{RerunConfig, RerunSink};
                let sink = match (rrd, spawn, connect) {
                    (Some(p), _, _) => Some(RerunSink::File(p)),
                    (None, true, _) => Some(RerunSink::Spawn),
                    (None, false, Some(u)) => {
                        Some(RerunSink::Connect((!u.is_empty()).then_some(u)))
                    }
                    _ => None,
                };
                opts.recording = sink.map(|s| RerunConfig::default().with_sink(s));
            }
            let dir = out
                .or_else(|| s.outputs.dir.clone())
                .unwrap_or_else(|| PathBuf::from("runs").join(&s.name));
            // A shard flies only its groups; the others stay in the scenario with no aircraft,
            // so group indices, starts and random streams are those of the single run.
            let mut flown = s.clone();
            if let Some((i, n)) = shard {
                for (k, g) in flown.groups.iter_mut().enumerate() {
                    if k as u32 % n != i {
                        g.count = 0;
                    }
                }
            }
            let total: u64 = flown.groups.iter().map(|g| g.count as u64).sum();
            let bar = progress_bar(
                total,
                quiet,
                "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} aircraft ended ({eta} left)",
            );
            let t0 = Instant::now();
            let flown_report =
                run_scenario_with(&flown, &opts, |ended, _| bar.set_position(ended as u64))?;
            bar.finish_and_clear();
            let wall = t0.elapsed().as_secs_f64();
            let report =
                deadstick::results::RunReport::new(s.clone(), flown_report.aircraft, shard);
            write_atomic(&dir.join("scenario.ron"), s.to_ron().as_bytes())
                .with_context(|| format!("writing {}", dir.join("scenario.ron").display()))?;
            if s.outputs.map_png {
                write_map_png(&s, None, 4, &dir.join("map.png"))?;
            }
            deadstick::results::write_report(&report, &dir)?;
            if s.evaluation.is_some() {
                print!(
                    "{}",
                    deadstick::results::evaluation::table(&report.evaluation)
                );
            } else {
                print!("{}", report.table());
            }
            println!(
                "{} aircraft in {:.2} s on {} thread(s); results in {}",
                total,
                wall,
                opts.threads,
                dir.join("results.json").display()
            );
            Ok(())
        }
        Cmd::Render {
            file,
            aircraft,
            step,
            out,
        } => render(&file, aircraft, step, &out),
        Cmd::Dataset {
            file,
            out,
            episodes,
            name,
            group,
            max_attempts,
            threads,
            quiet,
        } => {
            use deadstick::jobs::dataset::{DatasetJob, generate_dataset};
            let s = Scenario::load(&file)?;
            let job = DatasetJob {
                root: out,
                name: name.unwrap_or_else(|| s.name.clone()),
                episodes,
                max_attempts: max_attempts.unwrap_or(10 * episodes + 100),
                batch: deadstick::jobs::dataset::BATCH,
                group,
            };
            let threads = threads
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            let bar = progress_bar(
                episodes,
                quiet,
                "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} kept {msg} ({eta} left)",
            );
            let t0 = Instant::now();
            let r = generate_dataset(&s, &job, threads, |st| {
                bar.set_position(st.kept);
                let rate = if st.tried > 0 {
                    100.0 * st.kept as f64 / st.tried as f64
                } else {
                    0.0
                };
                bar.set_message(format!("/ {} tried, {rate:.0}% kept", st.tried));
            });
            bar.finish_and_clear();
            let st = r?;
            // One episode per attempt in the paper's dataset; a world distribution keeps
            // failures, perturbed replays and plans from a learner's states too.
            let what = if st.perturbed + st.from_learner == 0 {
                format!(
                    "kept {} of {} attempts ({:.1}%)",
                    st.kept,
                    st.tried,
                    100.0 * st.kept as f64 / st.tried.max(1) as f64
                )
            } else {
                let mut parts = vec![format!(
                    "plans landed in the field: {:.1}%",
                    100.0 * st.successes as f64 / st.tried.max(1) as f64
                )];
                for (n, what) in [
                    (st.smoothed, "smoothed plans kept"),
                    (st.perturbed, "perturbed replays"),
                    (st.from_learner, "plans from a learner's states"),
                ] {
                    if n > 0 {
                        parts.push(format!("{n} {what}"));
                    }
                }
                format!(
                    "kept {} episodes from {} attempts ({})",
                    st.kept,
                    st.tried,
                    parts.join("; ")
                )
            };
            println!(
                "{what}, {} steps, in {:.1} s; dataset deadstick/{}-v0 in {}",
                st.steps,
                t0.elapsed().as_secs_f64(),
                job.name,
                job.root.display()
            );
            Ok(())
        }
        Cmd::DatasetInfo { dir, png } => dataset_info(&dir, png),
        Cmd::Merge { dirs, out } => merge(&dirs, &out),
        Cmd::Train {
            file,
            #[cfg(feature = "rerun")]
            rrd,
            quiet,
        } => {
            let cfg = deadstick::learn::TrainConfig::load(&file)?;
            let base = file
                .parent()
                .unwrap_or(std::path::Path::new(""))
                .to_path_buf();
            #[cfg(feature = "rerun")]
            let rrd = rrd.as_deref();
            #[cfg(not(feature = "rerun"))]
            let rrd: Option<&std::path::Path> = None;
            train_cmd(&cfg, &base, rrd, quiet)
        }
        Cmd::Pipeline {
            file,
            out,
            preset,
            eval,
            quiet,
        } => pipeline(&file, &out, &preset, eval, quiet),
        Cmd::Map {
            file,
            png,
            map,
            scale,
        } => {
            let s = Scenario::load(&file)?;
            write_map_png(&s, map.as_deref(), scale, &png)?;
            println!("wrote {}", png.display());
            Ok(())
        }
    }
}

fn write_map_png(
    s: &Scenario,
    map: Option<&str>,
    scale: u32,
    path: &std::path::Path,
) -> anyhow::Result<()> {
    use deadstick::terrain::{MapGrid, generate, png};
    let mi = match map {
        None => 0,
        Some(name) => s
            .maps
            .iter()
            .position(|m| m.name == name)
            .with_context(|| format!("no map named `{name}` in the scenario"))?,
    };
    let m = &s.maps[mi];
    let grid = MapGrid::new(&m.name, m.seed, &m.terrain, generate(&m.terrain, m.seed));
    let goal_spec = s
        .groups
        .iter()
        .find(|g| s.map_index(g) == Some(mi))
        .and_then(|g| g.goal.clone())
        .unwrap_or_else(|| s.goal.clone());
    let goal = drawn_goal(s, &grid, &goal_spec)?;
    let img = png::render_map(&grid, scale, goal);
    let bytes = png::encode_png(&img)?;
    write_atomic(path, &bytes).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

fn render(
    file: &std::path::Path,
    aircraft: usize,
    step: u64,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    use deadstick::aircraft::{AircraftId, PosX, PosY, PosZ};
    use deadstick::health::DestroyedCrops;
    use deadstick::terrain::{MapGrid, MapId, png};
    use deadstick::vision::{BaseImages, CameraSpec, prepare_base_images, render_frame};
    let s = Scenario::load(file)?;
    let total: usize = s.groups.iter().map(|g| g.count as usize).sum();
    anyhow::ensure!(
        aircraft < total,
        "--aircraft {aircraft} is out of range: the scenario has {total} aircraft"
    );
    let (mut gi, mut idx) = (0usize, aircraft);
    while idx >= s.groups[gi].count as usize {
        idx -= s.groups[gi].count as usize;
        gi += 1;
    }
    let group = &s.groups[gi];
    let mi = s.map_index(group).unwrap_or(0) as u16;
    let mut app = deadstick::app::build_app(
        &s,
        &RunOptions {
            threads: 1,
            steps_per_update: 1,
            ..Default::default()
        },
    )?;
    prepare_base_images(app.world_mut(), &[mi]);
    for _ in 0..step {
        if app.world().resource::<deadstick::sim::SimStatus>().active == 0 {
            break;
        }
        deadstick::sim::step_world(app.world_mut());
    }
    let w = app.world_mut();
    let mut q = w.query::<(&AircraftId, &PosX, &PosY, &PosZ, &DestroyedCrops)>();
    let (x, y, z, crops) = q
        .iter(w)
        .find(|(id, ..)| id.group as usize == gi && id.index as usize == idx)
        .map(|(_, x, y, z, c)| (x.0, y.0, z.0, c.0.clone()))
        .context("aircraft not found in the world")?;
    let mut mq = w.query::<(&MapId, &MapGrid)>();
    let grid = mq
        .iter(w)
        .find(|(id, _)| id.0 == mi)
        .map(|(_, g)| g.clone())
        .context("map not found")?;
    let base = w.resource::<BaseImages>().0[mi as usize]
        .clone()
        .context("base image")?;
    let cam = group.camera.clone().unwrap_or_else(CameraSpec::default);
    let mut frame = Vec::new();
    render_frame(
        &base,
        &grid,
        glam::Vec2::new(x, y),
        z,
        cam.fov_deg,
        cam.width,
        cam.height,
        &crops,
        &mut frame,
    );
    let frame_img =
        image::RgbImage::from_raw(cam.width, cam.height, frame).context("frame size")?;
    let goal_spec = group.goal.clone().unwrap_or_else(|| s.goal.clone());
    let goal = drawn_goal(&s, &grid, &goal_spec)?;
    let outputs = [
        ("base.png".to_string(), base.to_rgb_image()),
        ("map.png".to_string(), png::render_map(&grid, 4, goal)),
        (format!("camera_a{aircraft}_s{step}.png"), frame_img),
    ];
    for (name, img) in outputs {
        let path = out.join(&name);
        write_atomic(&path, &png::encode_png(&img)?)
            .with_context(|| format!("writing {}", path.display()))?;
        println!(
            "wrote {} ({}×{})",
            path.display(),
            img.width(),
            img.height()
        );
    }
    println!(
        "aircraft {aircraft} ({} #{idx}) at ({x:.0}, {y:.0}, {z:.0}) m",
        group.name
    );
    Ok(())
}

fn dataset_info(dir: &std::path::Path, png_out: Option<PathBuf>) -> anyhow::Result<()> {
    use deadstick::dataset::{JobStats, existing_episodes, read_episode};
    use deadstick::terrain::{MapGrid, generate, png};
    let data = if dir.join("data").is_dir() {
        dir.join("data")
    } else {
        dir.to_path_buf()
    };
    let top = data.parent().context("dataset folder")?.to_path_buf();
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(data.join("metadata.json"))
            .with_context(|| format!("{}", data.join("metadata.json").display()))?,
    )
    .with_context(|| format!("{}: not JSON", data.join("metadata.json").display()))?;
    let n = existing_episodes(&data);
    let job: JobStats = std::fs::read_to_string(top.join("job.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let s = Scenario::load(top.join("scenario.ron"))?;
    let mut steps = 0usize;
    let mut eps = Vec::new();
    for id in 0..n {
        let ep = read_episode(&data, id)?;
        steps += ep.actions.len();
        eps.push(ep);
    }
    println!("dataset     {}", meta["dataset_id"].as_str().unwrap_or("?"));
    println!("episodes    {n} (metadata says {})", meta["total_episodes"]);
    println!(
        "steps       {steps} (mean {:.1} per episode)",
        steps as f64 / n.max(1) as f64
    );
    println!(
        "planning    {} of {} attempts kept ({:.1}%); {} plans predicted a stop in the target field",
        job.kept,
        job.tried,
        100.0 * job.kept as f64 / job.tried.max(1) as f64,
        job.planned_in_field
    );
    let ok = eps.iter().filter(|e| e.success).count();
    let pert = eps.iter().filter(|e| e.perturbed).count();
    let maps: std::collections::BTreeSet<u64> = eps.iter().map(|e| e.map.1).collect();
    println!(
        "outcomes    {ok} successes, {} failures; {pert} perturbed replays; {} maps",
        eps.len() - ok,
        maps.len()
    );
    for (reason, count) in &job.failed {
        println!("  failed    {count} {reason}");
    }
    // The first episode's map, with every episode flown on it.
    let Some(first) = eps.first() else {
        println!("no episodes to draw");
        return Ok(());
    };
    let grid = match (&s.dataset, s.maps.iter().find(|m| m.name == first.map.0)) {
        (_, Some(m)) => MapGrid::new(&m.name, m.seed, &m.terrain, generate(&m.terrain, m.seed)),
        (Some(w), None) => {
            let k = first.map.1.saturating_sub(w.first_seed) as u32;
            w.make_map(&s.maps[0].terrain, k).grid
        }
        (None, None) => {
            let m = &s.maps[0];
            MapGrid::new(&m.name, m.seed, &m.terrain, generate(&m.terrain, m.seed))
        }
    };
    let goal = Some(glam::Vec2::new(first.goal[0], first.goal[1]));
    let scale = 4u32;
    let mut img = png::render_map(&grid, scale, goal);
    png::draw_paths(
        &mut img,
        &grid,
        scale,
        eps.iter().filter(|e| e.map == first.map).map(|ep| {
            if ep.states.is_empty() {
                (0..ep.obs_rows())
                    .map(|t| glam::Vec2::new(ep.obs(t)[0], ep.obs(t)[1]))
                    .collect()
            } else {
                ep.states
                    .iter()
                    .map(|q| glam::Vec2::new(q[0], q[1]))
                    .collect()
            }
        }),
    );
    let out = png_out.unwrap_or_else(|| top.join("trajectories.png"));
    write_atomic(&out, &png::encode_png(&img)?)
        .with_context(|| format!("writing {}", out.display()))?;
    println!("trajectories drawn in {}", out.display());
    Ok(())
}

/// Runs a training configuration with a progress bar (and optional Rerun loss log).
fn train_cmd(
    cfg: &deadstick::learn::TrainConfig,
    base: &std::path::Path,
    rrd: Option<&std::path::Path>,
    quiet: bool,
) -> anyhow::Result<()> {
    use deadstick::learn::train::TrainEvent;
    #[cfg(feature = "rerun")]
    let mut losses = rrd
        .map(deadstick::plugins::rerun::LossLog::create)
        .transpose()?;
    #[cfg(not(feature = "rerun"))]
    let _ = rrd;
    let bar = progress_bar(
        cfg.max_steps,
        quiet,
        "{spinner} [{elapsed_precise}] {prefix:>8} {bar:30} {pos}/{len} steps {msg} ({eta} left)",
    );
    let t0 = Instant::now();
    let mut last = std::collections::HashMap::new();
    let mut judge = match &cfg.select {
        Some(sel) => Some(deadstick::jobs::select::ScenarioJudge::load(
            &base.join(&sel.scenario),
            RunOptions::default(),
        )?),
        None => None,
    };
    // Lines above the bar (plain lines when it is hidden, as under --quiet).
    let say = |bar: &ProgressBar, line: String| {
        if bar.is_hidden() {
            println!("{line}");
        } else {
            bar.println(line);
        }
    };
    if let Some(j) = &judge {
        say(
            &bar,
            format!(
                "choosing the policy's checkpoint by its safe landings on {} starts of {}",
                j.trials(),
                cfg.select.as_ref().map_or("", |s| s.scenario.as_str())
            ),
        );
    }
    let judge = judge
        .as_mut()
        .map(|j| j as &mut dyn deadstick::learn::train::Judge);
    let states = deadstick::learn::train::train_judged(
        cfg,
        base,
        &mut |ev| match ev {
            TrainEvent::Start {
                kind,
                step,
                max_steps,
                train,
                val,
            } => {
                bar.set_prefix(kind.stem());
                bar.set_length(max_steps);
                bar.set_position(step);
                bar.set_message(format!("({train} train / {val} validation tuples)"));
                true
            }
            TrainEvent::Step { step, .. } => {
                bar.set_position(step);
                true
            }
            TrainEvent::Eval {
                kind,
                step,
                train,
                val,
            } => {
                bar.set_message(format!("train {train:.4} val {val:.4}"));
                last.insert(kind, (step, train, val));
                #[cfg(feature = "rerun")]
                if let Some(l) = losses.as_mut() {
                    l.log(kind.stem(), step, train, val);
                }
                true
            }
            TrainEvent::Judged {
                step,
                success,
                trials,
                best,
            } => {
                say(
                    &bar,
                    format!(
                        "policy    step {step}: {success}/{trials} safe landings ({:.1}%){}",
                        100.0 * success as f64 / trials.max(1) as f64,
                        if best { ", the best so far" } else { "" }
                    ),
                );
                true
            }
            TrainEvent::Done { .. } => true,
        },
        judge,
    );
    bar.finish_and_clear();
    let states = states?;
    let out = base.join(&cfg.out);
    for (kind, st) in &states {
        println!(
            "{:<9} {} steps, best validation loss {:.5} at step {}{}",
            kind.stem(),
            st.step,
            st.best_val,
            st.best_step,
            if st.step < cfg.max_steps {
                " (stopped early)"
            } else {
                ""
            }
        );
        if let Some(k) = st.keep_bank_val {
            println!("          (keeping the previous bank: validation loss {k:.5})");
        }
        if let Some((step, k, n)) = st.selected() {
            println!(
                "          the model is step {step}'s weights: {k}/{n} safe landings ({:.1}%), the most of {} checkpoints flown",
                100.0 * k as f64 / n.max(1) as f64,
                st.judged.len()
            );
        }
    }
    println!(
        "models in {} (losses.csv, losses.png), {:.1} s",
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `engine pipeline`: dataset → training → evaluation of MCTS, BC and MBOP on the same starts.
fn pipeline(
    file: &std::path::Path,
    out: &std::path::Path,
    preset: &str,
    eval: u32,
    quiet: bool,
) -> anyhow::Result<()> {
    use deadstick::jobs::dataset::{DatasetJob, first_mcts_group, generate_dataset};
    use deadstick::jobs::pipeline::{Preset, evaluation_scenario};
    let s = Scenario::load(file)?;
    let Preset {
        episodes,
        hidden,
        steps,
    } = Preset::named(preset).map_err(anyhow::Error::msg)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let out = std::fs::canonicalize(out)?;
    let gi = first_mcts_group(&s).context(
        "the scenario needs an Mcts group (the demonstrations and their start distribution)",
    )?;
    println!("[1/3] dataset: {episodes} IS-MCTS demonstrations");
    let job = DatasetJob {
        root: out.join("dataset"),
        name: s.name.clone(),
        episodes,
        max_attempts: 10 * episodes + 100,
        batch: deadstick::jobs::dataset::BATCH,
        group: Some(s.groups[gi].name.clone()),
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let st = generate_dataset(&s, &job, threads, |_| {})?;
    println!("      kept {} of {} attempts", st.kept, st.tried);
    println!(
        "[2/3] training policy, dynamics and value ({hidden:?} hidden, up to {steps} steps each)"
    );
    let mut cfg = deadstick::learn::TrainConfig::new("dataset", "models");
    cfg.net.hidden = hidden;
    // The rest is the default recipe: batches of 256, a cosine decay over `steps`.
    cfg.max_steps = steps;
    train_cmd(&cfg, &out, None, quiet)?;
    println!("[3/3] evaluation: {eval} aircraft per controller on the same starts");
    let models = out.join("models").to_string_lossy().into_owned();
    let e = evaluation_scenario(&s, gi, eval, &models);
    e.validate()
        .map_err(|(f, m)| anyhow::anyhow!("evaluation scenario: {f}: {m}"))?;
    let report = run_scenario_with(&e, &RunOptions::default(), |_, _| {})?;
    let dir = out.join("eval");
    write_atomic(&dir.join("results.json"), report.to_json().as_bytes())?;
    print!("{}", report.table());
    println!("results in {}", dir.display());
    Ok(())
}

/// Parses `I/N` (0 ≤ I < N).
fn parse_shard(v: &str) -> anyhow::Result<(u32, u32)> {
    let (i, n) = v
        .split_once('/')
        .with_context(|| format!("--shard `{v}`: expected I/N, e.g. 0/4"))?;
    let i: u32 = i
        .trim()
        .parse()
        .with_context(|| format!("--shard `{v}`: I is not a number"))?;
    let n: u32 = n
        .trim()
        .parse()
        .with_context(|| format!("--shard `{v}`: N is not a number"))?;
    anyhow::ensure!(n >= 1, "--shard `{v}`: N must be at least 1");
    anyhow::ensure!(i < n, "--shard `{v}`: index {i} is out of range 0..{n}");
    Ok((i, n))
}

/// `engine merge`: the shards' aircraft, re-summarised as one run.
fn merge(dirs: &[PathBuf], out: &std::path::Path) -> anyhow::Result<()> {
    let report = deadstick::results::merge_shards(dirs)?;
    deadstick::results::write_report(&report, out)?;
    print!(
        "{}",
        deadstick::results::evaluation::table(&report.evaluation)
    );
    println!(
        "merged {} shards into {}",
        dirs.len(),
        out.join("results.json").display()
    );
    Ok(())
}

/// The goal point a map drawing shows: none for a goal chosen per aircraft (`BestReachable`).
fn drawn_goal(
    s: &Scenario,
    grid: &deadstick::terrain::MapGrid,
    spec: &deadstick::scenario::GoalSpec,
) -> anyhow::Result<Option<glam::Vec2>> {
    if spec.per_aircraft() {
        return Ok(None);
    }
    let goal = deadstick::scenario::resolve_goal(grid, spec).map_err(|m| s.invalid("goal", m))?;
    Ok(Some(goal.pos))
}
