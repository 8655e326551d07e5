//! IS-MCTS planner speed at the paper's settings (N_steps 2000, N_samples 100, H_n 10), side by
//! side with the numpy peer `../shared/peers/mcts_ref.py --steps 2000` (one core) when python3
//! with numpy is there (`DEADSTICK_PYTHON`, `DEADSTICK_PEERS`; `DEADSTICK_NO_PEER=1` skips it).
//! Prints roll-out steps per second and seconds per demonstration on one thread and on all
//! threads (independent demonstrations in parallel), medians of 6.
use deadstick::bench_support::median;
use deadstick::plugins::mcts::MctsConfig;
use deadstick::plugins::mcts::{ScenarioProblem, plan};
use deadstick::scenario::Scenario;
use deadstick::scenario::spawn_start;
use rand::SeedableRng;
use rayon::prelude::*;
use std::time::Instant;

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let s = Scenario::load("scenarios/default.ron").expect("scenarios/default.ron");
    let sp = ScenarioProblem::new(&s, 0).expect("problem");
    let cfg = MctsConfig::default();
    let one = |i: u32| {
        let start = spawn_start(&s, 0, i, sp.tile_m);
        let p = sp.from(start);
        let t = Instant::now();
        let r = plan(&p, &cfg, &mut rand_pcg::Pcg64Mcg::seed_from_u64(i as u64));
        (
            t.elapsed().as_secs_f64(),
            r.rollout_steps,
            r.predicted_in_field,
        )
    };
    let _ = one(100);
    let runs: Vec<(f64, u64, bool)> = (0..6).map(one).collect();
    let sec = median(runs.iter().map(|r| r.0).collect());
    let rate = median(runs.iter().map(|r| r.1 as f64 / r.0).collect());
    let in_field = runs.iter().filter(|r| r.2).count();
    let threads = rayon::current_num_threads();
    let n_par = 4 * threads as u32;
    // Each thread plans in its own reused workspace (as in `engine dataset`): warm them all
    // up, so the timing is the steady state rather than the first touch of their memory.
    rayon::broadcast(|ctx| one(300 + ctx.index() as u32));
    let t = Instant::now();
    let par: Vec<(f64, u64, bool)> = (0..n_par).into_par_iter().map(|i| one(200 + i)).collect();
    let wall = t.elapsed().as_secs_f64();
    let par_steps: u64 = par.iter().map(|r| r.1).sum();
    println!(
        "IS-MCTS, paper settings ({} x {} x {}):",
        cfg.steps, cfg.samples, cfg.horizon
    );
    println!(
        "  1 thread : {:.3} s per demonstration, {:.1}M roll-out steps/s (median of 6); {in_field}/6 plans end in the target field",
        sec,
        rate / 1e6
    );
    println!(
        "  {threads} threads: {:.3} s per demonstration, {:.1}M roll-out steps/s ({n_par} demonstrations in {:.2} s)",
        wall / n_par as f64,
        par_steps as f64 / wall / 1e6,
        wall
    );
    let peer = (|| {
        if std::env::var_os("DEADSTICK_NO_PEER").is_some() {
            return None;
        }
        let dir = std::env::var("DEADSTICK_PEERS").unwrap_or_else(|_| "../shared/peers".into());
        let py = std::env::var("DEADSTICK_PYTHON").unwrap_or_else(|_| "python3".into());
        let out = std::process::Command::new(py)
            .arg(std::path::Path::new(&dir).join("mcts_ref.py"))
            .args(["--steps", "2000", "--repeats", "3", "--threads", "1"])
            .output()
            .ok()?;
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        let line = text
            .lines()
            .find(|l| l.starts_with("seconds per demonstration"))?;
        let med: f64 = line
            .split_whitespace()
            .nth(4)?
            .trim_end_matches(',')
            .parse()
            .ok()?;
        Some(med)
    })();
    match peer {
        Some(p) => println!(
            "  numpy peer (1 core): {p:.3} s per demonstration, {:.1}M roll-out steps/s; engine/peer on one core: {:.1}x roll-out steps/s, {:.1}x seconds per demonstration",
            2.0e6 / p / 1e6,
            rate / (2.0e6 / p),
            p / sec
        ),
        None => println!("  numpy peer: not run (set DEADSTICK_PYTHON to a python with numpy)"),
    }
    println!(
        "  500 demonstrations on {threads} threads: {:.0} s (extrapolated)",
        500.0 * wall / n_par as f64
    );
}
