//! Plans IS-MCTS demonstrations for the first starts of a scenario and prints what the planner
//! predicts: `cargo run --release --example mcts_plan -- scenarios/default.ron 10`.
use deadstick::plugins::mcts::MctsConfig;
use deadstick::plugins::mcts::{ScenarioProblem, plan};
use deadstick::scenario::Scenario;
use deadstick::scenario::spawn_start;
use rand::SeedableRng;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let s = Scenario::load(&args[1]).expect("scenario");
    let n: u32 = args.get(2).and_then(|a| a.parse().ok()).unwrap_or(10);
    let tau: f32 = args.get(3).and_then(|a| a.parse().ok()).unwrap_or(40.0);
    let sp = ScenarioProblem::new(&s, 0).expect("problem");
    let cfg = MctsConfig {
        tau_m: tau,
        ..Default::default()
    };
    for i in 0..n {
        let start = spawn_start(&s, 0, i, sp.tile_m);
        let p = sp.from(start);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(i as u64);
        let t = std::time::Instant::now();
        let r = plan(&p, &cfg, &mut rng);
        let last = r.states.last().expect("root");
        println!(
            "{i}: {:.1} ms, tree {}, steps {}, cost {:.0} m, in field {}, plan {} steps, end z {:.0} m, stop ({:.0}, {:.0})",
            t.elapsed().as_secs_f64() * 1e3,
            r.tree_size,
            r.rollout_steps,
            r.cost,
            r.predicted_in_field,
            r.banks.len(),
            last.pos.z,
            r.predicted_stop.x,
            r.predicted_stop.y
        );
    }
}
