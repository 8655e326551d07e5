//! The `engine` command line: determinism across thread counts, outputs and error exits.
use std::path::PathBuf;
use std::process::Command;

fn engine() -> Command {
    Command::new(env!("CARGO_BIN_EXE_engine"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("deadstick-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn same_scenario_and_seed_give_the_same_results_with_1_and_2_threads() {
    // forest_oob.ron's matrix with 2 trials per cell (every controller, map and condition),
    // plus a crowd of 40 000 scripted aircraft so the dynamics pass runs in parallel.
    let text = include_str!("fixtures/cli_threads_determinism.ron");
    let dir = tmp("det");
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let file = dir.join("det.ron");
    std::fs::write(&file, text).expect("write");
    let mut outs = Vec::new();
    for threads in ["1", "2"] {
        let dir = tmp(&format!("det{threads}"));
        let st = engine()
            .args([
                "run",
                file.to_str().expect("utf-8 path"),
                "--quiet",
                "--threads",
                threads,
                "--out",
            ])
            .arg(&dir)
            .status()
            .expect("engine runs");
        assert!(st.success());
        outs.push(std::fs::read(dir.join("results.json")).expect("results.json"));
    }
    assert!(outs[0].len() > 1000);
    assert!(
        outs[0] == outs[1],
        "results.json differs between 1 and 2 threads"
    );
}

#[test]
fn run_writes_results_and_prints_a_table() {
    let dir = tmp("run");
    let out = engine()
        .args([
            "run",
            "scenarios/default.ron",
            "--quiet",
            "--seed",
            "3",
            "--out",
        ])
        .arg(&dir)
        .output()
        .expect("engine runs");
    assert!(out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("success") && stdout.contains("scripted"),
        "{stdout}"
    );
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("results.json")).expect("json"))
            .expect("valid json");
    assert_eq!(v["scenario"]["seed"], 3);
    assert_eq!(v["aircraft"].as_array().expect("aircraft").len(), 660);
    assert!(v["summary"][0]["success_rate"].as_f64().is_some());
    assert!(dir.join("scenario.ron").exists());
}

#[test]
fn map_writes_a_png_of_the_right_size() {
    let dir = tmp("map");
    let png = dir.join("map.png");
    let st = engine()
        .args(["map", "scenarios/default.ron", "--scale", "2", "--png"])
        .arg(&png)
        .status()
        .expect("engine runs");
    assert!(st.success());
    let img = image::open(&png).expect("png");
    assert_eq!((img.width(), img.height()), (512, 512));
}

#[test]
fn bad_scenarios_exit_non_zero_with_file_line_and_field() {
    let dir = tmp("bad");
    std::fs::create_dir_all(&dir).expect("dir");
    let bad = dir.join("bad.ron");
    // default.ron with bank_limit_deg 95 in the first group.
    let text = include_str!("fixtures/cli_bad_bank_limit.ron");
    std::fs::write(&bad, text).expect("write");
    let out = engine()
        .args(["run"])
        .arg(&bad)
        .output()
        .expect("engine runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.ron:") && err.contains("groups[0].aircraft.bank_limit_deg"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(!dir.join("runs").exists());
}
