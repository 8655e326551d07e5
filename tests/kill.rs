//! Crash consistency: `engine run`, `engine dataset` and `engine train` killed with SIGKILL at
//! random moments, then run again (a run starts over; a dataset job and a training run resume).
//! No file is ever partial under its final name, and the final outputs are byte for byte those
//! of an uninterrupted run.
mod common;

use rand::{RngExt, SeedableRng};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn engine() -> Command {
    Command::new(env!("CARGO_BIN_EXE_engine"))
}

fn tmp(name: &str) -> common::Scratch {
    common::scratch("kill", name, true)
}

/// Every file under `dir` (relative path → bytes).
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, d: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        let Ok(rd) = std::fs::read_dir(d) else {
            return;
        };
        for e in rd {
            let p = e.expect("entry").path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).expect("inside").to_path_buf();
                out.insert(rel, std::fs::read(&p).expect("read"));
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

fn is_temporary(p: &Path) -> bool {
    p.file_name().is_some_and(|n| {
        n.to_string_lossy().starts_with('.') && n.to_string_lossy().contains(".tmp")
    })
}

/// Runs `args` then `out` to the end; returns how long it took.
fn run_to_end(args: &[&str], out: &Path) -> Duration {
    let t = Instant::now();
    let st = engine()
        .args(args)
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .expect("engine runs");
    assert!(st.success(), "{args:?} failed");
    t.elapsed()
}

/// Starts `args`, kills it with SIGKILL after `after`, and waits for it.
fn run_and_kill(args: &[&str], out: &Path, after: Duration) {
    let mut child = engine()
        .args(args)
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("engine starts");
    std::thread::sleep(after);
    let _ = child.kill();
    let _ = child.wait();
}

/// Kills `args` (ending in `--out`, or in an argument the folder completes) `kills` times at
/// random moments of its run, checking after each that every file under a final name is whole
/// (equal to the reference), then runs it to the end: the outputs equal the reference's, and
/// no temporary file is left.
fn check(name: &str, args: &[&str], kills: usize) {
    // The uninterrupted run, in the folder the killed runs use afterwards (outputs may name
    // their own folder, e.g. a dataset's env_spec its scenario file).
    let out = tmp(name);
    let took = run_to_end(args, &out);
    let want = tree(&out);
    assert!(!want.is_empty());
    let out = tmp(name);
    let mut r = rand_pcg::Pcg64Mcg::seed_from_u64(0x6b11 + name.len() as u64);
    for k in 0..kills {
        let after = took.mul_f64(r.random_range(0.05..1.1));
        run_and_kill(args, &out, after);
        for (p, bytes) in tree(&out) {
            if is_temporary(&p) {
                continue;
            }
            let expected = want
                .get(&p)
                .unwrap_or_else(|| panic!("{name}: kill {k}: unexpected file {}", p.display()));
            if p.file_name().is_some_and(|n| n == "job.json") {
                // The job's progress, rewritten after every batch: whole JSON, not yet the end.
                assert!(
                    serde_json::from_slice::<serde_json::Value>(&bytes).is_ok(),
                    "{name}: kill {k}: {} is not whole",
                    p.display()
                );
                continue;
            }
            // Any other file may be missing (not written yet), never partial or different.
            assert!(
                &bytes == expected,
                "{name}: kill {k} after {after:?}: {} is not whole",
                p.display()
            );
        }
    }
    run_to_end(args, &out);
    assert_same_tree(name, &tree(&out), &want);
}

/// The final folder: no temporary file, and byte for byte the uninterrupted run's files.
fn assert_same_tree(
    name: &str,
    got: &BTreeMap<PathBuf, Vec<u8>>,
    want: &BTreeMap<PathBuf, Vec<u8>>,
) {
    let temps: Vec<_> = got.keys().filter(|p| is_temporary(p)).collect();
    assert!(temps.is_empty(), "{name}: temporary files left: {temps:?}");
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>(),
        "{name}: the same files"
    );
    for (p, bytes) in want {
        assert!(
            &got[p] == bytes,
            "{name}: {} differs from the uninterrupted run's",
            p.display()
        );
    }
}

#[test]
fn a_killed_run_leaves_no_partial_file_and_its_rerun_is_identical() {
    check(
        "run",
        &[
            "run",
            "tests/fixtures/kill_run.ron",
            "--quiet",
            "--threads",
            "1",
            "--out",
        ],
        6,
    );
}

#[test]
fn a_killed_dataset_job_resumes_without_losing_or_duplicating_episodes() {
    check(
        "dataset",
        &[
            "dataset",
            "tests/fixtures/dataset_mcts300.ron",
            "--quiet",
            "--episodes",
            "150",
            "--threads",
            "1",
            "--out",
        ],
        8,
    );
}

/// A training checkpoint (`<kind>.last.safetensors`).
fn checkpoint(p: &Path) -> bool {
    p.to_string_lossy().ends_with(".last.safetensors")
}

/// Files a training run rewrites after every evaluation; each is written atomically, so a
/// kill leaves the previous whole version (checked: a model file must load).
fn rewritten(p: &Path, bytes: &[u8]) -> bool {
    let n = p.file_name().map(|n| n.to_string_lossy().into_owned());
    match n.as_deref() {
        Some("losses.csv") => true,
        Some("losses.png") => {
            assert!(
                image::load_from_memory(bytes).is_ok(),
                "{} is not whole",
                p.display()
            );
            true
        }
        Some(n) if n.ends_with(".json") && p.parent().is_some_and(|d| d.ends_with("models")) => {
            assert!(
                serde_json::from_slice::<serde_json::Value>(bytes).is_ok(),
                "{} is not whole",
                p.display()
            );
            true
        }
        Some(n)
            if n.ends_with(".safetensors") && p.parent().is_some_and(|d| d.ends_with("models")) =>
        {
            assert!(
                candle_core::safetensors::load_buffer(bytes, &candle_core::Device::Cpu).is_ok(),
                "{} is not whole",
                p.display()
            );
            true
        }
        _ => false,
    }
}

#[test]
fn a_killed_training_run_resumes_to_byte_identical_models() {
    // A small dataset, made once and copied into each folder.
    let data = tmp("train-data");
    let st = engine()
        .args([
            "dataset",
            "tests/fixtures/learn_tiny_mcts200.ron",
            "--quiet",
        ])
        .args(["--episodes", "6", "--threads", "1", "--out"])
        .arg(data.join("ds"))
        .stdout(Stdio::null())
        .status()
        .expect("engine runs");
    assert!(st.success(), "the dataset job failed");
    let files = tree(&data);
    let prepare = move |dir: &Path| {
        for (p, bytes) in &files {
            let to = dir.join(p);
            std::fs::create_dir_all(to.parent().expect("parent")).expect("mkdir");
            std::fs::write(to, bytes).expect("copy");
        }
        // Two models, frequent checkpoints, so kills land between and within evaluations.
        std::fs::write(
            dir.join("train.ron"),
            "TrainConfig(dataset: \"ds\", out: \"models\", models: [Policy, Value], \
             net: NetConfig(hidden: [48, 48], ensemble: 2), batch: 128, max_steps: 1500, \
             eval_every: 100, patience: 1000)",
        )
        .expect("train.ron");
    };
    check_train(&prepare);
}

/// [`check`] for `engine train DIR/train.ron`: the folder is part of the file argument.
fn check_train(prepare: &dyn Fn(&Path)) {
    let name = "train";
    let reference = tmp(&format!("{name}-ref"));
    prepare(&reference);
    let run = |dir: &Path| {
        let mut c = engine();
        // Run inside the folder: a model's metadata names its dataset by the path given.
        c.current_dir(dir)
            .args(["train", "train.ron"])
            .arg("--quiet")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .env("RAYON_NUM_THREADS", "1");
        c
    };
    let t = Instant::now();
    assert!(run(&reference).status().expect("runs").success());
    let took = t.elapsed();
    let want = tree(&reference);
    let out = tmp(name);
    prepare(&out);
    let mut r = rand_pcg::Pcg64Mcg::seed_from_u64(0x7a11);
    let mut resumed = 0;
    for k in 0..8 {
        let after = took.mul_f64(r.random_range(0.05..1.0));
        let mut child = run(&out).spawn().expect("starts");
        std::thread::sleep(after);
        let _ = child.kill();
        let _ = child.wait();
        for (p, bytes) in tree(&out) {
            if is_temporary(&p) {
                continue;
            }
            if checkpoint(&p) {
                resumed += 1;
                assert!(
                    candle_core::safetensors::load_buffer(&bytes, &candle_core::Device::Cpu)
                        .is_ok(),
                    "kill {k}: {} is not whole",
                    p.display()
                );
                continue;
            }
            if rewritten(&p, &bytes) {
                continue;
            }
            if p.to_string_lossy().ends_with(".state.json") {
                assert!(
                    serde_json::from_slice::<serde_json::Value>(&bytes).is_ok(),
                    "kill {k}: {} is not whole",
                    p.display()
                );
                continue;
            }
            assert!(
                want.get(&p) == Some(&bytes),
                "kill {k} after {after:?}: {} is not whole or unexpected",
                p.display()
            );
        }
    }
    assert!(resumed > 0, "no kill left a checkpoint to resume from");
    assert!(run(&out).status().expect("runs").success());
    assert_same_tree(name, &tree(&out), &want);
}
