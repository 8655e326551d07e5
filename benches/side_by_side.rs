//! Side-by-side step harness: the same fleet stepped by the hand-written struct-of-arrays loop
//! and through the ECS (single- and multi-threaded), and the numpy peer
//! (`../shared/peers/dubins_numpy.py`, when python3 with numpy is there), in one run, printing
//! agent-steps per second (median of 5) and the ratios.
//!
//! `cargo bench --bench side_by_side` (each thread count runs in a child process, because the
//! compute task pool is process-global). Set `DEADSTICK_PEERS` to the peers folder if it is not
//! at `../shared/peers`, or `DEADSTICK_NO_PEER=1` to skip it.
use deadstick::bench_support::median;
use deadstick::bench_support::{SoaFleet, bench_map, bench_params, ecs_steps, ecs_world};
use deadstick::terrain::{TerrainParams, generate};
use std::process::Command;
use std::time::Instant;

const SIZES: [usize; 3] = [100, 10_000, 100_000];

/// Agent-steps/s of `step(k)` (k steps of n aircraft): calibrate to ~0.2 s a repeat, median of 5.
fn rate(n: usize, mut step: impl FnMut(usize)) -> f64 {
    step(10);
    let t = Instant::now();
    step(20);
    let per = t.elapsed().as_secs_f64() / 20.0;
    let k = ((0.2 / per) as usize).max(5);
    let times: Vec<f64> = (0..5)
        .map(|_| {
            let t = Instant::now();
            step(k);
            t.elapsed().as_secs_f64()
        })
        .collect();
    (n * k) as f64 / median(times)
}

fn child(threads: usize) {
    let grid = bench_map();
    let p = bench_params();
    for n in SIZES {
        let mut app = ecs_world(n, threads);
        let ecs = rate(n, |k| ecs_steps(&mut app, k));
        let soa = if threads == 1 {
            let mut f = SoaFleet::new(n);
            rate(n, |k| {
                for _ in 0..k {
                    f.step(&grid, &p, 1.0, 1024.0);
                }
            })
        } else {
            0.0
        };
        println!("ROW {threads} {n} {ecs} {soa}");
    }
}

fn si(v: f64) -> String {
    if v >= 1e9 {
        format!("{:.2}G", v / 1e9)
    } else if v >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else {
        format!("{:.0}k", v / 1e3)
    }
}

fn numpy_peer() -> Option<std::collections::HashMap<usize, f64>> {
    if std::env::var_os("DEADSTICK_NO_PEER").is_some() {
        return None;
    }
    let dir = std::env::var("DEADSTICK_PEERS").unwrap_or_else(|_| "../shared/peers".into());
    let script = std::path::Path::new(&dir).join("dubins_numpy.py");
    if !script.exists() {
        eprintln!(
            "numpy peer not found at {} (set DEADSTICK_PEERS)",
            script.display()
        );
        return None;
    }
    let py = std::env::var("DEADSTICK_PYTHON").unwrap_or_else(|_| "python3".into());
    let mut cmd = Command::new(py);
    cmd.arg(&script)
        .args(["--json", "--no-child", "--threads", "1", "--sizes"]);
    for n in SIZES {
        cmd.arg(n.to_string());
    }
    let out = cmd.output().ok()?;
    if !out.status.success() {
        eprintln!(
            "numpy peer failed: {}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        );
        return None;
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).ok()?;
    Some(
        SIZES
            .iter()
            .filter_map(|n| Some((*n, v[n.to_string()]["tuned"]["rate"].as_f64()?)))
            .collect(),
    )
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--child") {
        child(args[i + 1].parse().expect("thread count"));
        return;
    }
    let exe = std::env::current_exe().expect("exe");
    let mut rows = std::collections::HashMap::new();
    for threads in [1usize, 2] {
        let out = Command::new(&exe)
            .args(["--child", &threads.to_string()])
            .output()
            .expect("child");
        for line in String::from_utf8_lossy(&out.stdout).lines() {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.first() == Some(&"ROW") {
                let t: usize = f[1].parse().expect("t");
                let n: usize = f[2].parse().expect("n");
                rows.insert(
                    (t, n),
                    (
                        f[3].parse::<f64>().expect("ecs"),
                        f[4].parse::<f64>().expect("soa"),
                    ),
                );
            }
        }
    }
    let peer = numpy_peer();
    println!(
        "agent-steps/s, full step (kernel, tile look-up, collision, damage, termination); median of 5"
    );
    println!(
        "{:>8} {:>10} {:>10} {:>10} {:>10} {:>9} {:>12} {:>14}",
        "N", "soa_1t", "ecs_1t", "ecs_2t", "numpy_1t", "ecs/soa", "ecs_1t/numpy", "ecs_2t/core/np"
    );
    let mut summary = Vec::new();
    for n in SIZES {
        let (e1, soa) = rows[&(1, n)];
        let (e2, _) = rows[&(2, n)];
        let np = peer.as_ref().and_then(|p| p.get(&n).copied());
        let r = |a: f64, b: Option<f64>| b.map_or("-".to_string(), |b| format!("{:.1}x", a / b));
        println!(
            "{:>8} {:>10} {:>10} {:>10} {:>10} {:>9.2} {:>12} {:>14}",
            n,
            si(soa),
            si(e1),
            si(e2),
            np.map_or("-".into(), si),
            e1 / soa,
            r(e1, np),
            r(e2 / 2.0, np)
        );
        summary.push(format!(
            "N={n}: ecs/soa {:.2}, ecs_1t/numpy {}",
            e1 / soa,
            r(e1, np)
        ));
        if n == 100 {
            println!(
                "         (N=100: one world step {:.2} µs single-threaded, {:.2} µs with 2 threads)",
                1e6 * 100.0 / e1,
                1e6 * 100.0 / e2
            );
        }
    }
    for size in [256u32, 1024] {
        let p = TerrainParams {
            size,
            ..Default::default()
        };
        let _ = generate(&p, 7);
        let t: Vec<f64> = (0..7)
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(generate(&p, 7));
                t.elapsed().as_secs_f64()
            })
            .collect();
        let m = median(t);
        println!(
            "map generation {size}x{size} with objects: {:.2} ms (median of 7, all cores)",
            1e3 * m
        );
        summary.push(format!("map {size}: {:.1} ms", 1e3 * m));
    }
    println!("SUMMARY side_by_side {}", summary.join("; "));
}
