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

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Cmd::Run {
            file,
            seed,
            out,
            threads,
            quiet,
        } => {
            let mut s = Scenario::load(&file)?;
            if let Some(seed) = seed {
                s.seed = seed;
            }
            let mut opts = RunOptions::default();
            if let Some(t) = threads {
                anyhow::ensure!(t >= 1, "--threads must be at least 1");
                opts.threads = t;
            }
            let dir = out
                .or_else(|| s.outputs.dir.clone())
                .unwrap_or_else(|| PathBuf::from("runs").join(&s.name));
            let total: u64 = s.groups.iter().map(|g| g.count as u64).sum();
            let bar = if quiet {
                ProgressBar::hidden()
            } else {
                ProgressBar::new(total)
            };
            bar.set_style(
                ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} aircraft ended ({eta} left)")
                    .expect("static template"),
            );
            let t0 = Instant::now();
            let report = run_scenario_with(&s, &opts, |ended, _| bar.set_position(ended as u64))?;
            bar.finish_and_clear();
            let wall = t0.elapsed().as_secs_f64();
            write_atomic(&dir.join("results.json"), report.to_json().as_bytes())
                .with_context(|| format!("writing {}", dir.join("results.json").display()))?;
            write_atomic(&dir.join("scenario.ron"), s.to_ron().as_bytes())
                .with_context(|| format!("writing {}", dir.join("scenario.ron").display()))?;
            if s.outputs.map_png {
                write_map_png(&s, None, 4, &dir.join("map.png"))?;
            }
            print!("{}", report.table());
            println!(
                "{} aircraft in {:.2} s on {} thread(s); results in {}",
                total,
                wall,
                opts.threads,
                dir.join("results.json").display()
            );
            Ok(())
        }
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
    let goal =
        deadstick::scenario::resolve_goal(&grid, &goal_spec).map_err(|m| s.invalid("goal", m))?;
    let img = png::render_map(&grid, scale, Some(goal.pos));
    let bytes = png::encode_png(&img)?;
    write_atomic(path, &bytes).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
