//! Evaluation matrices: same starts per cell, a report with intervals, shards that merge into
//! the single run's report, and clear errors before flying.
mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn engine() -> Command {
    Command::new(env!("CARGO_BIN_EXE_engine"))
}

fn tmp(name: &str) -> common::Scratch {
    common::scratch("eval", name, true)
}

const MATRIX: &str = r#"Scenario(
    name: "matrix",
    seed: 5,
    maps: [MapSpec(name: "main", seed: 7)],
    goal: Poi,
    evaluation: Some(Evaluation(
        conditions: [
            Condition(name: "cube"),
            Condition(name: "wind", aircraft: Some(AircraftSpec(wind_mps: (5.0, 0.0)))),
        ],
        controllers: [
            EvalController(name: "scripted", controller: Scripted(ScriptedConfig())),
            EvalController(name: "bc", controller: Bc(BcConfig(model: "models/default"))),
            EvalController(name: "mcts", controller: Mcts(MctsConfig(steps: 100))),
        ],
        seeds: 2,
        per_cell: 4,
    )),
)"#;

/// `MATRIX` with its one occurrence of `from` replaced by `to` (panics unless it occurs once).
fn matrix_with(from: &str, to: &str) -> String {
    assert_eq!(MATRIX.matches(from).count(), 1, "MATRIX has one {from:?}");
    MATRIX.replace(from, to)
}

fn write(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("matrix.ron");
    std::fs::write(&p, text).expect("write scenario");
    p
}

fn run(file: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    engine()
        .args(["run", "--quiet", "--out"])
        .arg(out)
        .args(extra)
        .arg(file)
        .output()
        .expect("engine runs")
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).expect("read")).expect("json")
}

/// Writes `text` as `dir/name.ron`, runs it into `dir/name` with `extra` options and returns
/// its aircraft records.
fn aircraft(dir: &Path, name: &str, text: &str, extra: &[&str]) -> Vec<serde_json::Value> {
    let file = dir.join(format!("{name}.ron"));
    std::fs::write(&file, text).expect("write");
    let out = dir.join(name);
    let o = run(&file, &out, extra);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    json(&out.join("results.json"))["aircraft"]
        .as_array()
        .expect("aircraft")
        .clone()
}

#[test]
fn shards_merge_into_the_report_of_a_single_run() {
    let dir = tmp("shards");
    let file = write(&dir, MATRIX);
    let single = dir.join("single");
    let out = run(&file, &single, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("Wilson") && stdout.contains("wind"),
        "{stdout}"
    );
    let mut shards = Vec::new();
    for i in 0..3 {
        let d = dir.join(format!("shard{i}"));
        let o = run(&file, &d, &["--shard", &format!("{i}/3")]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        shards.push(d);
    }
    let merged = dir.join("merged");
    let o = engine()
        .arg("merge")
        .args(&shards)
        .arg("--out")
        .arg(&merged)
        .output()
        .expect("merge runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read_to_string(single.join("summary.csv")).expect("single csv"),
        std::fs::read_to_string(merged.join("summary.csv")).expect("merged csv"),
        "merged summary equals the single run's"
    );
    let (a, b) = (
        json(&single.join("results.json")),
        json(&merged.join("results.json")),
    );
    assert_eq!(a["aircraft"], b["aircraft"]);
    assert_eq!(a["evaluation"], b["evaluation"]);
    assert_eq!(
        a["aircraft"].as_array().expect("aircraft").len(),
        2 * 3 * 2 * 4
    );
    // The report: 2 conditions × 3 controllers, each over 2 seeds × 4 trials.
    let rows = a["evaluation"].as_array().expect("rows");
    assert_eq!(rows.len(), 6);
    for r in rows {
        assert_eq!(r["n"], 8);
        assert_eq!(r["seeds"], 2);
        let (lo, hi, rate) = (
            r["wilson_lo"].as_f64().expect("lo"),
            r["wilson_hi"].as_f64().expect("hi"),
            r["rate"].as_f64().expect("rate"),
        );
        assert!(lo <= rate && rate <= hi, "{r}");
    }
    let png = image::open(single.join("success.png")).expect("chart");
    assert!(png.width() >= 640);
    // An incomplete set of shards is refused.
    let o = engine()
        .arg("merge")
        .args(&shards[..2])
        .arg("--out")
        .arg(dir.join("partial"))
        .output()
        .expect("merge runs");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("shard 2/3 is missing"));
}

#[test]
fn every_controller_of_a_cell_flies_the_same_starts() {
    let dir = tmp("starts");
    let file = write(&dir, &matrix_with("per_cell: 4", "per_cell: 3"));
    let out_dir = dir.join("run");
    let out = run(&file, &out_dir, &["--shard", "0/1"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&out_dir.join("results.json"));
    let starts = |group: &str| -> Vec<serde_json::Value> {
        v["aircraft"]
            .as_array()
            .expect("aircraft")
            .iter()
            .filter(|a| a["group"] == group)
            .map(|a| a["start"].clone())
            .collect()
    };
    let s0 = starts("cube/scripted/0");
    assert_eq!(s0.len(), 3);
    assert_eq!(s0, starts("cube/bc/0"));
    assert_eq!(s0, starts("cube/mcts/0"));
    assert_ne!(s0, starts("cube/scripted/1"), "seeds draw other starts");
    assert_ne!(
        s0,
        starts("wind/scripted/0"),
        "conditions draw their own starts"
    );
}

#[test]
fn seed_on_the_command_line_draws_the_starts_of_a_file_with_that_seed() {
    // `engine run --seed N` on a matrix must fly what the file written with `seed: N` flies:
    // other starts than the file's own seed, still shared by every controller of a cell.
    let dir = tmp("cli_seed");
    let small = matrix_with("per_cell: 4", "per_cell: 3");
    let own = aircraft(&dir, "own", &small, &[]);
    let flag = aircraft(&dir, "flag", &small, &["--seed", "9"]);
    let file = aircraft(&dir, "file", &small.replace("seed: 5,", "seed: 9,"), &[]);
    assert_eq!(own.len(), 2 * 3 * 2 * 3);
    assert_eq!(flag, file, "--seed 9 flies as the file with seed 9");
    let starts = |a: &[serde_json::Value], group: &str| -> Vec<serde_json::Value> {
        a.iter()
            .filter(|r| r["group"] == group)
            .map(|r| r["start"].clone())
            .collect()
    };
    for g in ["cube/scripted/0", "wind/scripted/1"] {
        assert_eq!(starts(&flag, g).len(), 3);
        assert_ne!(
            starts(&flag, g),
            starts(&own, g),
            "{g}: --seed draws other starts"
        );
    }
    assert_eq!(starts(&flag, "cube/scripted/0"), starts(&flag, "cube/bc/0"));
    assert_eq!(
        starts(&flag, "cube/scripted/0"),
        starts(&flag, "cube/mcts/0")
    );
}

#[test]
fn a_cell_flies_the_same_whatever_else_the_matrix_holds() {
    // Streams are keyed by what identifies a trial (condition, controller, seed, index), not
    // by the cell's position: adding a controller and a condition and reordering both must
    // not move any trial of the cells that did not change.
    let dir = tmp("keyed");
    let small = matrix_with("per_cell: 4", "per_cell: 3");
    let grown = small
        .replace(
            "conditions: [\n            Condition(name: \"cube\"),",
            "conditions: [\n            Condition(name: \"low\", start: Some(StartSpec(centre_tiles: (128.0, 128.0, 40.0), half_xy_tiles: (10.0, 10.0), depth_tiles: 5.0, heading_deg: Uniform(0.0, 360.0)))),\n            Condition(name: \"cube\"),",
        )
        .replace(
            "controllers: [\n",
            "controllers: [\n            EvalController(name: \"mcts_light\", controller: Mcts(MctsConfig(steps: 50))),\n",
        );
    assert_ne!(grown, small, "the matrix grew");
    let a = aircraft(&dir, "small", &small, &[]);
    let b = aircraft(&dir, "grown", &grown, &[]);
    assert_eq!(b.len(), 3 * 4 * 2 * 3);
    let mut compared = 0;
    for r in &a {
        let same = b
            .iter()
            .find(|x| x["group"] == r["group"] && x["index"] == r["index"])
            .unwrap_or_else(|| {
                panic!(
                    "{} {} missing from the grown matrix",
                    r["group"], r["index"]
                )
            });
        assert_eq!(r, same, "{} {} moved", r["group"], r["index"]);
        compared += 1;
    }
    assert_eq!(compared, 2 * 3 * 2 * 3);
}

#[test]
fn bad_matrices_and_shards_are_refused_before_flying() {
    let dir = tmp("bad");
    let cases = [
        (
            matrix_with(
                r#"            Condition(name: "cube"),
            Condition(name: "wind", aircraft: Some(AircraftSpec(wind_mps: (5.0, 0.0)))),"#,
                "",
            ),
            "evaluation.conditions",
        ),
        (
            matrix_with(r#"model: "models/default""#, r#"model: "models/none""#),
            "evaluation.controllers[1].controller",
        ),
        (
            matrix_with("per_cell: 4", "per_cell: 0"),
            "evaluation.per_cell",
        ),
    ];
    for (text, field) in cases {
        let file = write(&dir, &text);
        let o = run(&file, &dir.join("out"), &[]);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(field) && err.contains("matrix.ron:"),
            "{field}: {err}"
        );
    }
    let file = write(&dir, MATRIX);
    for (shard, msg) in [
        ("3/3", "out of range"),
        ("x/2", "not a number"),
        ("0/99", "99 shards"),
    ] {
        let o = run(&file, &dir.join("out"), &["--shard", shard]);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(msg), "{shard}: {err}");
    }
    assert!(
        !dir.join("out").join("results.json").exists(),
        "nothing flew"
    );
}
