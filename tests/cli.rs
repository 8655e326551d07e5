//! The `engine` command line: determinism across thread counts, outputs and error exits.
mod common;

use std::process::Command;

fn engine() -> Command {
    Command::new(env!("CARGO_BIN_EXE_engine"))
}

fn tmp(name: &str) -> common::Scratch {
    common::scratch("cli", name, false)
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

#[test]
fn an_unknown_matrix_kernel_choice_is_refused_before_anything_runs() {
    let dir = tmp("matmul");
    let out = engine()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("DEADSTICK_MATMUL", "avx9000")
        .args(["run", "scenarios/gym.ron", "--quiet", "--out"])
        .arg(&dir)
        .output()
        .expect("engine runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("DEADSTICK_MATMUL=\"avx9000\"") && err.contains("\"fma\""),
        "{err}"
    );
    assert!(!dir.exists(), "nothing written");
    // The two accepted values, and what this machine makes of `fma`.
    use deadstick::learn::{MatmulKernels, matmul_kernels_from_env_value as parse};
    assert_eq!(parse(""), Ok(MatmulKernels::Native));
    assert_eq!(parse("native"), Ok(MatmulKernels::Native));
    #[cfg(target_arch = "x86_64")]
    let fma_here = std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
        && std::arch::is_x86_feature_detected!("f16c");
    #[cfg(not(target_arch = "x86_64"))]
    let fma_here = false;
    match parse("fma") {
        Ok(k) => assert!(fma_here && k == MatmulKernels::Fma),
        Err(e) => assert!(!fma_here && e.contains("AVX2"), "{e}"),
    }
    // The choice can change in a process (this test binary does no inference of its own,
    // so nothing else here reads it).
    use deadstick::learn::{matmul_kernels, set_matmul_kernels};
    set_matmul_kernels(MatmulKernels::Native).expect("native is always there");
    assert_eq!(matmul_kernels(), MatmulKernels::Native);
    match set_matmul_kernels(MatmulKernels::Fma) {
        Ok(()) => assert!(fma_here && matmul_kernels() == MatmulKernels::Fma),
        Err(e) => assert!(
            !fma_here && e.contains("AVX2") && matmul_kernels() == MatmulKernels::Native,
            "{e}"
        ),
    }
    set_matmul_kernels(MatmulKernels::Native).expect("native");
}

/// A small valid scenario (the default map, two constant-bank aircraft), built here.
fn small(name: &str, extra: &str) -> String {
    format!(
        r#"Scenario(
    name: "{name}",
    groups: [GroupSpec(name: "g", count: 2, controller: Constant(0.0))],
    {extra}
)"#
    )
}

fn run_text(dir: &std::path::Path, text: &str, args: &[&str]) -> std::process::Output {
    std::fs::create_dir_all(dir).expect("dir");
    let file = dir.join("s.ron");
    std::fs::write(&file, text).expect("write");
    engine()
        .current_dir(dir)
        .arg("run")
        .arg(&file)
        .args(["--quiet"])
        .args(args)
        .output()
        .expect("engine runs")
}

#[test]
fn names_and_folders_that_would_escape_the_run_folder_are_refused() {
    let dir = tmp("names");
    let cases = [
        (small("../../outside", ""), "field `name`"),
        (small("a/b", ""), "field `name`"),
        (small(".hidden", ""), "field `name`"),
        (
            small("ok", "outputs: Outputs(dir: Some(\"../elsewhere\")),"),
            "field `outputs.dir`",
        ),
        (
            small("ok", "outputs: Outputs(dir: Some(\"/tmp/abs\")),"),
            "field `outputs.dir`",
        ),
        (
            small("ok", "").replace("name: \"g\"", "name: \"../g\""),
            "field `groups[0].name`",
        ),
        (
            small("ok", "maps: [MapSpec(name: \"m/../x\")],"),
            "field `maps[0].name`",
        ),
    ];
    for (text, field) in cases {
        let out = run_text(&dir, &text, &[]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(
            err.contains(field) && err.contains("s.ron:"),
            "{field}: {err}"
        );
    }
    let parent = dir.parent().expect("tmp has a parent");
    assert!(!parent.join("outside").exists(), "nothing written outside");
    assert!(
        !dir.join("runs").exists(),
        "nothing written for a refused scenario"
    );
    // A plain name runs, under runs/<name>.
    let out = run_text(&dir, &small("fine-1.0", ""), &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dir.join("runs/fine-1.0/results.json").exists());
}

#[test]
fn a_byte_order_mark_is_accepted_and_os_errors_are_printed_once() {
    let dir = tmp("bom");
    let out = run_text(&dir, &format!("\u{feff}{}", small("bom", "")), &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = engine()
        .args(["run", "no/such/file.ron"])
        .output()
        .expect("engine runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(err.contains("no/such/file.ron"), "{err}");
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
}

#[test]
fn a_recording_goes_into_a_new_folder_or_the_run_does_not_start() {
    let dir = tmp("rrd");
    let out = run_text(
        &dir,
        &small("rec", ""),
        &["--rrd", "missing-folder/deeper/x.rrd"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rrd = dir.join("missing-folder/deeper/x.rrd");
    assert!(
        std::fs::metadata(&rrd).expect("the recording").len() > 1000,
        "a whole recording"
    );
    // A folder that cannot be made (a file is in the way): refused before flying, exit 2.
    std::fs::write(dir.join("blocker"), b"x").expect("write");
    let out = run_text(&dir, &small("rec2", ""), &["--rrd", "blocker/x.rrd"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("cannot record"), "{err}");
    assert!(
        !dir.join("runs/rec2").exists(),
        "no run without its recording"
    );
}

#[test]
fn runs_that_would_not_fit_in_memory_are_refused_before_allocating() {
    let dir = tmp("mem");
    let huge = small("huge", "").replace("count: 2,", "count: 4000000000,");
    let out = run_text(&dir, &huge, &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("field `groups[0].count`") && err.contains("TB of memory"),
        "{err}"
    );
    assert!(!err.contains("memory allocation"), "{err}");
    // A 8192² map with tile entities on an 8 GB budget (a 16 GB laptop): refused, naming the
    // map and the way out; without tile entities it fits the same budget.
    let big = small(
        "big",
        "maps: [MapSpec(terrain: TerrainParams(size: 8192))],",
    );
    let file = dir.join("big.ron");
    std::fs::write(&file, &big).expect("write");
    let out = engine()
        .current_dir(&dir)
        .env("DEADSTICK_MEMORY_BUDGET_MB", "8000")
        .args(["run", "--quiet"])
        .arg(&file)
        .output()
        .expect("engine runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("field `maps[0].terrain.size`") && err.contains("tile_entities: false"),
        "{err}"
    );
    let s = deadstick::scenario::Scenario::from_str_named(
        &big.replace("size: 8192", "size: 8192, tile_entities: false"),
        std::path::Path::new("big.ron"),
    )
    .expect("valid");
    let e = deadstick::scenario::memory::estimate(&s);
    assert!(e.bytes < 8000 << 20, "{e:?}");
}
