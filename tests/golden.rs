//! Golden results: every shipped scenario (one shard of the long ones) gives byte for byte the
//! `results.json` recorded in `tests/golden/` (the learned controllers fly with gemm's FMA
//! kernels called by name, the same on every x86-64 CPU that has them), the proof that a refactor changes no behaviour.
//! `tests/golden/README.md` says how they were recorded and how to re-record them when a change
//! of behaviour is meant. Run in release (`scripts/test.sh`); the four runs take about 50 s.
mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

/// What the fixtures hold instead of the crate root: the engine writes the model folders of the
/// resolved scenario (`scenario.groups[..].controller.model`) as absolute paths.
const ROOT: &str = "$CRATE_ROOT";

fn engine() -> Command {
    Command::new(env!("CARGO_BIN_EXE_engine"))
}

fn tmp(name: &str) -> common::Scratch {
    common::scratch("golden", name, false)
}

/// The crate root as the engine resolves paths under it (canonical).
fn crate_root() -> PathBuf {
    std::fs::canonicalize(env!("CARGO_MANIFEST_DIR")).expect("crate root")
}

/// `text` with every JSON string that starts with `root/` starting with `$CRATE_ROOT/` instead.
fn normalise(text: &str, root: &Path) -> String {
    let quoted = serde_json::to_string(root.to_str().expect("utf-8 crate root")).expect("json");
    // `"/path/to/crate` without its closing quote.
    let open = &quoted[..quoted.len() - 1];
    text.replace(&format!("{open}/"), &format!("\"{ROOT}/"))
}

/// The 1-based number of the first line where `a` and `b` differ, and that line of each.
fn first_difference<'a>(a: &'a str, b: &'a str) -> (usize, &'a str, &'a str) {
    let (mut la, mut lb) = (a.split('\n'), b.split('\n'));
    let mut n = 1;
    loop {
        match (la.next(), lb.next()) {
            (Some(x), Some(y)) if x == y => n += 1,
            (x, y) => {
                return (
                    n,
                    x.unwrap_or("<end of file>"),
                    y.unwrap_or("<end of file>"),
                );
            }
        }
    }
}

/// The fixtures that fly learned (BC or MBOP) aircraft: the engine flies them with gemm's
/// AVX2/FMA kernels called by name (`DEADSTICK_MATMUL=fma`, `learn::MatmulKernels`), which
/// give the same bits on every x86-64 CPU that has them, AVX-512 or not.
const LEARNED: [&str; 3] = [
    "default",
    "forest_oob_shard_1_of_17",
    "paper_fig9_shard_9_of_13",
];

/// The folder of fixture `fixture` under the crate root `root`.
fn fixture_dir(root: &Path, fixture: &str) -> PathBuf {
    root.join("tests/golden").join(fixture)
}

/// The fixture's file, `results.json`. A learned fixture needs the FMA kernels: elsewhere
/// (no x86-64 CPU with AVX2, FMA and F16C) its learned flights would differ in their last
/// digits, and it fails with a message that says so.
fn golden_file(root: &Path, fixture: &str) -> PathBuf {
    if LEARNED.contains(&fixture) {
        assert!(
            deadstick::learn::matmul_kernels_from_env_value("fma").is_ok(),
            "{fixture}: this machine cannot run gemm's FMA kernels, with which the golden \
             learned flights were recorded (tests/golden/README.md, \"Machine\")"
        );
    }
    fixture_dir(root, fixture).join("results.json")
}

/// Runs `engine run <scenario> --quiet --threads 2 <extra>` from the crate root and compares
/// its results.json with the fixture's file for this machine's kernels ([`golden_file`]).
fn check(fixture: &str, scenario: &str, extra: &[&str]) {
    let root = crate_root();
    let out = tmp(fixture);
    let run = engine()
        .current_dir(&root)
        .env(deadstick::learn::MATMUL_ENV, "fma")
        .args(["run", scenario, "--quiet", "--threads", "2"])
        .args(extra)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("engine runs");
    assert!(
        run.status.success(),
        "{fixture}: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    let produced = out.join("results.json");
    let got = normalise(
        &std::fs::read_to_string(&produced).expect("results.json"),
        &root,
    );
    let golden = golden_file(&root, fixture);
    let want =
        std::fs::read_to_string(&golden).unwrap_or_else(|e| panic!("{}: {e}", golden.display()));
    if got != want {
        let normalised = out.join("results.normalised.json");
        std::fs::write(&normalised, &got).expect("write");
        let (line, w, g) = first_difference(&want, &got);
        panic!(
            "{fixture}: results.json differs from {} from line {line} on\n  \
             golden:   {w}\n  produced: {g}\nproduced file: {}\n\
             (the same with the crate root written as {ROOT}: {})",
            golden.display(),
            produced.display(),
            normalised.display()
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn default_gives_its_golden_results() {
    check("default", "scenarios/default.ron", &[]);
}

#[test]
fn gym_gives_its_golden_results() {
    check("gym", "scenarios/gym.ron", &[]);
}

#[test]
fn forest_oob_shard_1_of_17_gives_its_golden_results() {
    // 12 of the 192 cells: every controller (mcts, bc, mbop and bc_v2 twice), all 8
    // conditions between them.
    check(
        "forest_oob_shard_1_of_17",
        "scenarios/forest_oob.ron",
        &["--shard", "1/17"],
    );
}

#[test]
fn paper_fig9_shard_9_of_13_gives_its_golden_results() {
    // scripted/1 and bc_v2/3: an MBOP cell (100 aircraft) alone flies for about 2 minutes.
    check(
        "paper_fig9_shard_9_of_13",
        "scenarios/paper_fig9.ron",
        &["--shard", "9/13"],
    );
}
