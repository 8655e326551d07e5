//! `engine run` throughput with the Rerun recording on and off, side by side in one run:
//! the same scenario (1 000 aircraft: 500 scripted, 500 constant-bank, the default map),
//! median wall time of 5 runs each, including writing and closing the `.rrd` file.
//! `cargo bench --bench recording`.
use deadstick::app::{RunOptions, run_scenario_with};
use deadstick::bench_support::median;
use deadstick::plugins::rerun::{RerunConfig, RerunSink};
use deadstick::scenario::Scenario;
use std::time::Instant;

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let text = std::fs::read_to_string("scenarios/default.ron")
        .expect("scenarios/default.ron")
        .replace("count: 200,", "count: 500,");
    let s = Scenario::from_str_named(&text, std::path::Path::new("bench.ron")).expect("valid");
    let dir = std::env::temp_dir().join(format!("deadstick-bench-rrd-{}", std::process::id()));
    let threads: usize = std::env::var("DEADSTICK_THREADS")
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let mut rows = Vec::new();
    for (label, record) in [("off", false), ("on", true)] {
        let mut times = Vec::new();
        for i in 0..6 {
            let mut opts = RunOptions {
                threads,
                ..Default::default()
            };
            if record {
                opts.recording = Some(
                    RerunConfig::default()
                        .with_sink(RerunSink::File(dir.join(format!("r{i}.rrd")))),
                );
            }
            let t = Instant::now();
            let mut sim_done = 0.0;
            let r = run_scenario_with(&s, &opts, |ended, total| {
                if ended == total && sim_done == 0.0 {
                    sim_done = t.elapsed().as_secs_f64();
                }
            })
            .expect("run");
            let dt = t.elapsed().as_secs_f64();
            assert_eq!(r.aircraft.len(), 1000);
            if i > 0 {
                times.push((sim_done, dt));
            }
        }
        let sim = median(times.iter().map(|t| t.0).collect());
        let all = median(times.iter().map(|t| t.1).collect());
        let size = if record {
            std::fs::metadata(dir.join("r5.rrd")).map_or(0, |m| m.len())
        } else {
            0
        };
        println!(
            "recording {label:>3}: simulation done after {:.1} ms, run with its outputs closed {:.1} ms (median of 5, {threads} threads){}",
            1e3 * sim,
            1e3 * all,
            if record {
                format!(", {:.1} MB .rrd", size as f64 / 1e6)
            } else {
                String::new()
            }
        );
        rows.push((sim, all));
    }
    println!(
        "SUMMARY recording (1 000 aircraft): simulation throughput with recording = {:.2} of without; end to end including writing the .rrd = {:.2}",
        rows[0].0 / rows[1].0,
        rows[0].1 / rows[1].1
    );
    let _ = std::fs::remove_dir_all(&dir);
}
