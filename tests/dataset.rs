//! `engine dataset` / `dataset-info`: a Minari dataset that the `minari` package loads,
//! deterministic across thread counts, resumable, and clear about bad input.
use std::path::{Path, PathBuf};
use std::process::Command;

fn engine() -> Command {
    Command::new(env!("CARGO_BIN_EXE_engine"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("deadstick-ds-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

/// Writes `text` (a fixture: default.ron with a lighter planner, 300 iterations, so the tests
/// stay quick) to `dir/ds.ron`.
fn scenario(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("ds.ron");
    std::fs::write(&p, text).expect("write");
    p
}

/// The fixture of the Minari and resume tests: named "ds-test".
const DS_TEST: &str = include_str!("fixtures/dataset_mcts300.ron");

fn run_dataset(file: &Path, root: &Path, episodes: u32, threads: u32) -> std::process::Output {
    engine()
        .args([
            "dataset",
            "--quiet",
            "--episodes",
            &episodes.to_string(),
            "--threads",
            &threads.to_string(),
            "--out",
        ])
        .arg(root)
        .arg(file)
        .output()
        .expect("engine runs")
}

fn episode_bytes(root: &Path, n: u32) -> Vec<Vec<u8>> {
    let data = root.join("deadstick/ds-test-v0/data");
    (0..n)
        .map(|i| {
            std::fs::read(data.join(i.to_string()).join("part-0.arrow")).expect("episode file")
        })
        .collect()
}

#[test]
fn a_small_dataset_loads_with_minari_and_is_deterministic_across_threads() {
    let dir = tmp("minari");
    let file = scenario(&dir, DS_TEST);
    let (a, b) = (dir.join("a"), dir.join("b"));
    let out = run_dataset(&file, &a, 6, 1);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = run_dataset(&file, &b, 6, 2);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        episode_bytes(&a, 6),
        episode_bytes(&b, 6),
        "1 and 2 threads give the same episodes"
    );
    let py = std::env::var("DEADSTICK_PYTHON").unwrap_or_else(|_| "python3".into());
    let check = r#"
import os, sys, minari
ds = minari.load_dataset("deadstick/ds-test-v0")
assert ds.total_episodes == 6, ds.total_episodes
n = 0
for e in ds.iterate_episodes():
    T = len(e.actions)
    assert e.observations.shape == (T + 1, 9), e.observations.shape
    assert e.actions.shape == (T, 1)
    assert e.rewards.shape == (T,) and e.rewards[-1] == 1.0 and e.rewards[:-1].sum() == 0
    assert bool(e.terminations[-1]) and not e.truncations.any()
    n += 1
assert n == 6
d2 = minari.MinariDataset(os.path.join(sys.argv[1], "deadstick/ds-test-v0/data"))
assert d2.total_episodes == 6
print("minari ok", ds.total_steps)
"#;
    let r = Command::new(&py)
        .args(["-c", check])
        .arg(&a)
        .env("MINARI_DATASETS_PATH", &a)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {py} ({e}); run the tests with scripts/test.sh"));
    assert!(
        r.status.success(),
        "minari could not load the dataset: {}{}",
        String::from_utf8_lossy(&r.stdout),
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(String::from_utf8_lossy(&r.stdout).contains("minari ok"));
    // dataset-info summarises and draws.
    let info = engine()
        .arg("dataset-info")
        .arg(a.join("deadstick/ds-test-v0"))
        .output()
        .expect("runs");
    assert!(
        info.status.success(),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(text.contains("episodes    6"), "{text}");
    let png = image::open(a.join("deadstick/ds-test-v0/trajectories.png")).expect("png");
    assert_eq!(png.width(), 1024);
}

#[test]
fn an_interrupted_job_resumes_without_duplicating_or_losing_episodes() {
    let dir = tmp("resume");
    let file = scenario(&dir, DS_TEST);
    let (fresh, resumed) = (dir.join("fresh"), dir.join("resumed"));
    assert!(run_dataset(&file, &fresh, 8, 2).status.success());
    assert!(run_dataset(&file, &resumed, 3, 2).status.success());
    // Simulate a crash after episode 4 was written but before the job file was updated.
    assert!(run_dataset(&file, &resumed, 5, 2).status.success());
    std::fs::remove_file(resumed.join("deadstick/ds-test-v0/job.json")).expect("job.json");
    assert!(run_dataset(&file, &resumed, 8, 2).status.success());
    assert_eq!(episode_bytes(&fresh, 8), episode_bytes(&resumed, 8));
    assert!(
        !resumed.join("deadstick/ds-test-v0/data/8").exists(),
        "no extra episode"
    );
}

#[test]
fn bad_input_gets_a_clear_message_and_the_run_keeps_what_it_has() {
    let dir = tmp("bad");
    // An unreachable goal: start 60 m up, far from the target field.
    let text = include_str!("fixtures/dataset_unreachable.ron");
    let file = scenario(&dir, text);
    let out = engine()
        .args([
            "dataset",
            "--quiet",
            "--episodes",
            "5",
            "--max-attempts",
            "40",
            "--out",
        ])
        .arg(dir.join("root"))
        .arg(&file)
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("kept only 0 of 5") && err.contains("unreachable")
            || err.contains("rarely reachable"),
        "{err}"
    );
    assert!(
        dir.join("root/deadstick/default-v0/data/metadata.json")
            .exists(),
        "metadata written for what it has"
    );
    // A goal in water is refused before anything is planned, naming the field.
    let m = deadstick::scenario::MapSpec::default();
    let data = deadstick::terrain::generate(&m.terrain, m.seed);
    let cell = data
        .kinds
        .iter()
        .position(|&k| k == deadstick::terrain::TerrainKind::Water as u8)
        .expect("the default map has water");
    assert_eq!(
        text.matches("goal: Poi,").count(),
        1,
        "dataset_unreachable.ron has one `goal: Poi,` to replace"
    );
    let wet = text.replace(
        "goal: Poi,",
        &format!("goal: Tile({}, {}),", cell % 256, cell / 256),
    );
    std::fs::write(&file, wet).expect("write");
    let out = engine()
        .args(["dataset", "--quiet", "--episodes", "1", "--out"])
        .arg(dir.join("r2"))
        .arg(&file)
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("field `goal`"), "{err}");
}
