//! `engine dataset` / `dataset-info`: a Minari dataset that the `minari` package loads,
//! deterministic across thread counts, resumable, and clear about bad input.
mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn engine() -> Command {
    Command::new(env!("CARGO_BIN_EXE_engine"))
}

fn tmp(name: &str) -> common::Scratch {
    common::scratch("ds", name, true)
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

/// The dataset job of `file` into `root` for `episodes`, giving up after `max_attempts`.
fn run_dataset_limited(
    file: &Path,
    root: &Path,
    episodes: u32,
    max_attempts: u32,
) -> std::process::Output {
    engine()
        .args(["dataset", "--quiet", "--episodes", &episodes.to_string()])
        .args(["--max-attempts", &max_attempts.to_string(), "--out"])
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
    let out = run_dataset_limited(&file, &dir.join("root"), 5, 40);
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

const DS_WORLDS: &str = include_str!("fixtures/dataset_worlds.ron");

/// Runs the dataset job of `file` for `episodes` on 1 thread into `a` and on 2 into `b`.
fn run_on_1_and_2_threads(file: &Path, a: &Path, b: &Path, episodes: u32) {
    for (root, threads) in [(a, 1), (b, 2)] {
        let out = run_dataset(file, root, episodes, threads);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

/// The dataset job refuses the scenario `text` (written to `dir/ds.ron`) with an error that
/// names the file and `field`.
fn refused_naming(dir: &Path, text: &str, field: &str) {
    let out = run_dataset(&scenario(dir, text), &dir.join("refused"), 2, 2);
    assert!(!out.status.success(), "{field}: accepted");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(field) && err.contains("ds.ron"),
        "{field}: {err}"
    );
}

/// The first `n` episodes of the `ds-worlds` datasets under `a` and `b` hold the same bytes.
fn same_episodes(a: &Path, b: &Path, n: u32) {
    for i in 0..n {
        let f = format!("deadstick/ds-worlds-v0/data/{i}/part-0.arrow");
        assert_eq!(
            std::fs::read(a.join(&f)).unwrap(),
            std::fs::read(b.join(&f)).unwrap(),
            "episode {i}: 1 and 2 threads give the same bytes"
        );
    }
}

#[test]
fn a_world_distribution_gives_labelled_failures_perturbed_replays_and_many_maps() {
    use deadstick::dataset::read_episode;
    let dir = tmp("worlds");
    let file = scenario(&dir, DS_WORLDS);
    let (a, b) = (dir.join("a"), dir.join("b"));
    run_on_1_and_2_threads(&file, &a, &b, 24);
    let data = a.join("deadstick/ds-worlds-v0/data");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("metadata.json")).unwrap())
            .unwrap();
    assert_eq!(meta["observation_version"], 2);
    assert_eq!(meta["algorithm_name"], "IS-MCTS", "the planner taught it");
    assert_eq!(meta["observation_layout"].as_array().unwrap().len(), 80);
    let (mut maps, mut goals) = (
        std::collections::BTreeSet::new(),
        std::collections::BTreeSet::new(),
    );
    let (mut failures, mut perturbed) = (0, 0);
    for id in 0..24 {
        let ep = read_episode(&data, id).expect("episode");
        let t = ep.actions.len();
        assert_eq!(ep.obs_dim, 80);
        assert_eq!(ep.obs_rows(), t + 1);
        assert_eq!(ep.states.len(), t + 1, "the kinematic state of every row");
        // The observation is built from the state: its height entry is the state's z.
        assert_eq!(ep.obs(t)[3], ep.states[t][2]);
        let ret: f64 = ep.rewards.iter().sum();
        assert_eq!(ret, if ep.success { 1.0 } else { 0.0 }, "episode {id}");
        assert!(
            ep.terminations[t - 1] || ep.truncations[t - 1],
            "the last step ends it"
        );
        failures += !ep.success as u32;
        perturbed += ep.perturbed as u32;
        // Episodes alternate: the plan's flight, then its perturbed replay.
        assert_eq!(ep.perturbed, id % 2 == 1, "episode {id}");
        maps.insert(ep.map.1);
        goals.insert((ep.goal[0].to_bits(), ep.goal[1].to_bits()));
    }
    assert_eq!(perturbed, 12);
    assert!(failures > 0, "failed flights are kept, with reward 0");
    assert_eq!(
        maps.len(),
        5,
        "every map of the distribution is used: {maps:?}"
    );
    assert!(goals.len() > 5, "goals differ between attempts: {goals:?}");
    let job: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(a.join("deadstick/ds-worlds-v0/job.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(job["kept"], 24);
    assert_eq!(job["perturbed"], 12);
    same_episodes(&a, &b, 24);
    // minari reads the episodes and their `infos.state`.
    let py = std::env::var("DEADSTICK_PYTHON").unwrap_or_else(|_| "python3".into());
    let check = r#"
import minari, numpy as np
ds = minari.load_dataset("deadstick/ds-worlds-v0")
assert ds.total_episodes == 24, ds.total_episodes
assert ds.observation_space.shape == (80,), ds.observation_space
for e in ds.iterate_episodes():
    T = len(e.actions)
    assert e.observations.shape == (T + 1, 80), e.observations.shape
    st = np.asarray(e.infos["state"])
    assert st.shape[1] == 4 and st.shape[0] in (T, T + 1), st.shape
print("minari ok")
"#;
    let r = Command::new(&py)
        .args(["-c", check])
        .env("MINARI_DATASETS_PATH", &a)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {py} ({e}); run the tests with scripts/test.sh"));
    assert!(
        r.status.success(),
        "{}{}",
        String::from_utf8_lossy(&r.stdout),
        String::from_utf8_lossy(&r.stderr)
    );
}

#[test]
fn impossible_world_distributions_are_refused_naming_the_field_or_counted() {
    let dir = tmp("worlds-bad");
    let cases = [
        (
            "FieldPrior(grass: 0.4, orchard: 0.15, crops: 0.2, forest: 0.25),",
            "FieldPrior(grass: 0.0, orchard: 0.15, crops: 0.2, forest: 0.25),",
            "dataset.priors[0].grass",
        ),
        (
            "range_m: (200.0, 1200.0), height_m: (150.0, 500.0)",
            "range_m: (9000.0, 9500.0), height_m: (150.0, 500.0)",
            "dataset.start.range_m",
        ),
        (
            "wind_mps: (0.0, 5.0)",
            "wind_mps: (0.0, 40.0)",
            "dataset.wind_mps",
        ),
        ("maps: 5,", "maps: 0,", "dataset.maps"),
    ];
    for (from, to, field) in cases {
        assert_eq!(DS_WORLDS.matches(from).count(), 1, "{from}");
        refused_naming(&dir, &DS_WORLDS.replace(from, to), field);
    }
    // Goals no field can hold: every attempt fails to draw a world, and the error says why.
    let text = DS_WORLDS.replace(
        "AnyField(min_side_tiles: 4)",
        "AnyField(min_side_tiles: 500)",
    );
    let text = text.replace("goals: [Poi, ", "goals: [");
    let file = scenario(&dir, &text);
    let out = run_dataset_limited(&file, &dir.join("r3"), 3, 10);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no world: no grass field is large enough for the goal 10"),
        "{err}"
    );
}

#[test]
fn learner_states_add_expert_plans_from_where_the_policy_flew() {
    use deadstick::dataset::read_episode;
    let dir = tmp("learner");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/general");
    let with = |learner: &str| {
        let from = "        perturb_deg: 15.0,\n";
        assert_eq!(DS_WORLDS.matches(from).count(), 1);
        DS_WORLDS.replace(from, &format!("{from}        learner: Some({learner}),\n"))
    };
    let text = with(&format!("LearnerStates(model: {:?}, states: 2)", model));
    let file = scenario(&dir, &text);
    let (a, b) = (dir.join("a"), dir.join("b"));
    run_on_1_and_2_threads(&file, &a, &b, 16);
    let data = a.join("deadstick/ds-worlds-v0/data");
    // Per attempt: the plan's flight, its perturbed replay, then two plans from the
    // learner's states, in the attempt's world.
    for id in 0..16u64 {
        let ep = read_episode(&data, id).expect("episode");
        let first = read_episode(&data, id - id % 4).expect("episode");
        let k = id % 4;
        assert_eq!(ep.perturbed, k == 1, "episode {id}");
        assert_eq!(ep.from_learner, k >= 2, "episode {id}");
        assert_eq!(ep.attempt, first.attempt, "episode {id}");
        assert_eq!((ep.map.clone(), ep.goal), (first.map.clone(), first.goal));
        assert_eq!(ep.states[0], ep.start, "episode {id}");
        if ep.from_learner {
            assert!(ep.start[2] >= 20.0, "episode {id}: {:?}", ep.start);
            assert_ne!(ep.start, first.start, "a state the learner flew to");
            assert_ne!(ep.seed, first.seed, "its own planner seed");
        }
    }
    let job: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(a.join("deadstick/ds-worlds-v0/job.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(job["from_learner"], 8);
    assert!(job["learner_successes"].as_u64().unwrap() <= 8);
    same_episodes(&a, &b, 16);
    // Bad input names the field.
    for (learner, field) in [
        (
            "LearnerStates(model: \"no/such/model\")".to_string(),
            "dataset.learner.model",
        ),
        (
            format!("LearnerStates(model: {:?}, states: 0)", model),
            "dataset.learner.states",
        ),
    ] {
        refused_naming(&dir, &with(&learner), field);
    }
}

#[test]
fn failures_only_draws_learner_states_only_where_the_learner_failed() {
    use deadstick::dataset::read_episode;
    use std::collections::{BTreeMap, BTreeSet};
    let dir = tmp("learner_failures");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/general");
    let from = "        perturb_deg: 15.0,\n";
    assert_eq!(DS_WORLDS.matches(from).count(), 1);
    // Per attempt, the learner states' starts, of each kind of draw.
    let starts = |model: &Path, extra: &str, name: &str| {
        let text = DS_WORLDS.replace(
            from,
            &format!(
                "{from}        learner: Some(LearnerStates(model: {model:?}, states: 2{extra})),\n"
            ),
        );
        let root = dir.join(name);
        let out = run_dataset(&scenario(&dir, &text), &root, 40, 2);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let data = root.join("deadstick/ds-worlds-v0/data");
        let mut by: BTreeMap<u64, Vec<[u32; 4]>> = BTreeMap::new();
        let mut attempts = BTreeSet::new();
        for id in 0..40u64 {
            let ep = read_episode(&data, id).expect("episode");
            attempts.insert(ep.attempt);
            if ep.from_learner {
                by.entry(ep.attempt)
                    .or_default()
                    .push(ep.start.map(f32::to_bits));
            }
        }
        (by, attempts)
    };
    let (all, in_all) = starts(&model, "", "all");
    let (failed, in_failed) = starts(&model, ", failures_only: true", "failed");
    // The attempts both runs hold whole (the last of a run may be cut at 40 episodes).
    let last = |s: &BTreeSet<u64>| *s.iter().next_back().expect("attempts");
    let common: Vec<u64> = in_all
        .intersection(&in_failed)
        .copied()
        .filter(|&a| a != last(&in_all) && a != last(&in_failed))
        .collect();
    // Where the learner failed, the same states are drawn (the draw is keyed by the attempt);
    // where it landed in the field, none.
    let (mut kept, mut skipped) = (0, 0);
    for a in &common {
        match failed.get(a) {
            Some(s) => {
                assert_eq!(Some(s), all.get(a), "attempt {a}");
                kept += 1;
            }
            None => skipped += 1,
        }
    }
    assert!(
        kept > 0 && skipped > 0,
        "{kept} attempts with states, {skipped} without: {all:?} against {failed:?}"
    );
    // Which side is kept: a learner that only circles (models/general with its last layer
    // a constant full bank) never lands in the field, so every attempt keeps its states; a
    // filter that kept the successes instead would keep none.
    let circling = dir.join("circling");
    std::fs::create_dir_all(&circling).unwrap();
    std::fs::copy(model.join("policy.json"), circling.join("policy.json")).unwrap();
    let bytes = std::fs::read(model.join("policy.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let top = st
        .names()
        .into_iter()
        .filter_map(|n| {
            n.strip_prefix("m0.l")?
                .strip_suffix(".weight")?
                .parse::<usize>()
                .ok()
        })
        .max()
        .expect("layers");
    let (w, b) = (format!("m0.l{top}.weight"), format!("m0.l{top}.bias"));
    let mut owned: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, t) in st.tensors() {
        let data = if name == w {
            vec![0u8; t.data().len()]
        } else if name == b {
            10f32.to_le_bytes().repeat(t.data().len() / 4)
        } else {
            t.data().to_vec()
        };
        owned.push((name, t.shape().to_vec(), data));
    }
    let views = owned.iter().map(|(n, shape, d)| {
        let v = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), d);
        (n.clone(), v.expect("a view"))
    });
    let file = safetensors::serialize(views, None).unwrap();
    std::fs::write(circling.join("policy.safetensors"), file).unwrap();
    let (circled, in_circled) = starts(&circling, ", failures_only: true", "circled");
    let whole: Vec<u64> = in_circled
        .iter()
        .copied()
        .filter(|&a| a != last(&in_circled))
        .collect();
    assert!(whole.len() >= 5, "{in_circled:?}");
    for a in &whole {
        assert_eq!(
            circled.get(a).map(Vec::len),
            Some(2),
            "attempt {a}: {circled:?}"
        );
    }
}

#[test]
fn smoothed_plans_are_the_demonstrations_when_they_still_land() {
    use deadstick::dataset::read_episode;
    let dir = tmp("smooth");
    let from = "        perturb_deg: 15.0,\n";
    let roughness = |text: &str, root: &Path| -> (f64, serde_json::Value) {
        let file = scenario(&dir, text);
        let out = run_dataset(&file, root, 16, 2);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let data = root.join("deadstick/ds-worlds-v0/data");
        // Mean squared bank change per step over the plans' flights (not the perturbed).
        let (mut sum, mut n) = (0f64, 0usize);
        for id in (0..16).step_by(2) {
            let ep = read_episode(&data, id).expect("episode");
            assert!(!ep.perturbed);
            for w in ep.actions.windows(2) {
                sum += ((w[1] - w[0]) as f64).powi(2);
                n += 1;
            }
        }
        let job: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(root.join("deadstick/ds-worlds-v0/job.json")).unwrap(),
        )
        .unwrap();
        (sum / n as f64, job)
    };
    let (raw, job_raw) = roughness(DS_WORLDS, &dir.join("raw"));
    let smooth_text = DS_WORLDS.replace(from, &format!("{from}        smooth_steps: 9,\n"));
    let (smooth, job) = roughness(&smooth_text, &dir.join("smooth"));
    assert!(job_raw.get("smoothed").is_none(), "{job_raw}");
    let kept = job["smoothed"].as_u64().expect("counted");
    assert!(kept >= 4, "most smoothed plans still land: {job}");
    assert!(
        smooth < 0.5 * raw,
        "smoothed demonstrations change bank less: {smooth} vs {raw}"
    );
    // Out of range: refused, naming the field.
    let bad = DS_WORLDS.replace(from, &format!("{from}        smooth_steps: 99,\n"));
    refused_naming(&dir, &bad, "dataset.smooth_steps");
}

/// `text` with its one occurrence of `from` replaced by `to`.
fn swap(text: &str, from: &str, to: &str) -> String {
    assert_eq!(text.matches(from).count(), 1, "{from}");
    text.replace(from, to)
}

/// The fixture's worlds observed in v3, taught by the scripted controller with noise
/// (σ = 5°) on its commands.
fn noisy_scripted_v3() -> String {
    swap(
        &swap(
            &swap(DS_WORLDS, "observation: 2,", "observation: 3,"),
            "controller: Mcts(MctsConfig(steps: 300)),",
            "controller: Scripted(ScriptedConfig()),",
        ),
        "        perturb_deg: 15.0,\n",
        "        perturb_deg: 15.0,\n        teacher_noise_deg: 5.0,\n",
    )
}

#[test]
fn a_noisy_scripted_teacher_labels_its_clean_commands_and_v3_shows_the_strip_it_lands_on() {
    use deadstick::dataset::read_episode;
    let dir = tmp("teacher");
    let text = noisy_scripted_v3();
    let file = scenario(&dir, &text);
    let (a, b) = (dir.join("a"), dir.join("b"));
    run_on_1_and_2_threads(&file, &a, &b, 24);
    same_episodes(&a, &b, 24);
    let data = a.join("deadstick/ds-worlds-v0/data");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("metadata.json")).unwrap())
            .unwrap();
    assert_eq!(meta["observation_version"], 3);
    assert_eq!(
        meta["algorithm_name"], "scripted",
        "the teacher, for minari"
    );
    let layout = meta["observation_layout"].as_array().unwrap();
    assert_eq!(layout.len(), 88);
    assert_eq!(layout[80], "strip_forward_m");
    let (mut relabelled, mut flying, mut successes) = (0, 0, 0);
    for id in 0..24 {
        let ep = read_episode(&data, id).expect("episode");
        assert_eq!(ep.obs_dim, 88);
        let t_len = ep.actions.len();
        // The strip is one strip on the ground: its threshold, placed from every row's state
        // and the row's strip entries, stays put, and so do its length and course.
        let thr = |t: usize| {
            let (o, s) = (ep.obs(t), ep.states[t]);
            let (sn, cs) = s[3].sin_cos();
            (
                s[0] + cs * o[80] - sn * o[81],
                s[1] + sn * o[80] + cs * o[81],
                o[86],
            )
        };
        let first = thr(0);
        assert!(first.2 > 0.0, "episode {id}: a strip with a length");
        for t in 0..=t_len {
            let p = thr(t);
            assert!(
                (p.0 - first.0).abs() < 0.5 && (p.1 - first.1).abs() < 0.5 && p.2 == first.2,
                "episode {id}, row {t}: {p:?} against {first:?}"
            );
        }
        // The applied bank of step t is the previous bank of row t + 1. A perturbed replay's
        // actions are what it flew; the teacher's flight is labelled with its clean commands.
        for t in 0..t_len {
            let applied = ep.obs(t + 1)[7];
            if ep.perturbed {
                assert_eq!(ep.actions[t], applied, "episode {id}, step {t}");
            } else if ep.states[t + 1][2] > 0.0 {
                flying += 1;
                relabelled += ((ep.actions[t] - applied).abs() > 1e-4) as u32;
            }
        }
        successes += (ep.success && !ep.perturbed) as u32;
    }
    assert!(
        relabelled * 2 > flying,
        "{relabelled} of {flying} flying steps carry a label other than the noisy bank flown"
    );
    assert!(successes > 0, "the noisy teacher still lands");
    // Noise needs a closed-loop teacher; its settings are checked.
    let noisy_mcts = swap(
        DS_WORLDS,
        "        perturb_deg: 15.0,\n",
        "        perturb_deg: 15.0,\n        teacher_noise_deg: 5.0,\n",
    );
    refused_naming(&dir, &noisy_mcts, "dataset.teacher_noise_deg");
    let bad_rho = swap(
        &text,
        "teacher_noise_deg: 5.0,\n",
        "teacher_noise_deg: 5.0,\n        teacher_noise_rho: 1.0,\n",
    );
    refused_naming(&dir, &bad_rho, "dataset.teacher_noise_rho");
}

#[test]
fn stripless_goals_keep_the_worlds_whose_field_holds_no_strip_with_blank_strip_entries() {
    use deadstick::dataset::read_episode;
    use deadstick::observation::v3;
    let dir = tmp("stripless");
    // The fixture's small fields (4 tiles a side and up) are often too short for any strip.
    let v3_text = noisy_scripted_v3();
    let kept = swap(
        &v3_text,
        "        teacher_noise_deg: 5.0,\n",
        "        teacher_noise_deg: 5.0,\n        stripless_goals: true,\n",
    );
    let job = |root: &Path| -> serde_json::Value {
        serde_json::from_str(
            &std::fs::read_to_string(root.join("deadstick/ds-worlds-v0/job.json")).unwrap(),
        )
        .unwrap()
    };
    const NO_STRIP: &str = "no world: no strip through the goal holds the roll";
    // Without the option, such goals have no world: the job counts them.
    let plain = dir.join("plain");
    let out = run_dataset(&scenario(&dir, &v3_text), &plain, 24, 2);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let refused = job(&plain)["failed"][NO_STRIP].as_u64().unwrap_or(0);
    assert!(
        refused > 0,
        "the fixture has goals without a strip: {}",
        job(&plain)
    );
    // With it, they are kept, the same on 1 and 2 threads, and their rows say "no strip".
    let (a, b) = (dir.join("a"), dir.join("b"));
    run_on_1_and_2_threads(&scenario(&dir, &kept), &a, &b, 64);
    same_episodes(&a, &b, 64);
    assert!(job(&a)["failed"].get(NO_STRIP).is_none(), "{}", job(&a));
    let mut blank = [1.0f32; v3::STRIP];
    v3::blank_strip(&mut blank);
    let data = a.join("deadstick/ds-worlds-v0/data");
    let mut stripless = 0;
    for id in 0..64 {
        let ep = read_episode(&data, id).expect("episode");
        let strip = |t: usize| ep.obs(t)[80..80 + v3::STRIP].to_vec();
        if strip(0) == blank {
            // Every row of the episode: a strip that is not there does not appear later.
            for t in 0..=ep.actions.len() {
                assert_eq!(strip(t), blank, "episode {id}, row {t}");
            }
            stripless += 1;
        } else {
            assert!(strip(0)[6] > 0.0, "episode {id}: a strip with a length");
        }
    }
    assert!(
        stripless > 0,
        "no episode with a stripless goal in the first 64"
    );
    // Only observation 3 describes a strip.
    let v2_text = swap(
        DS_WORLDS,
        "        perturb_deg: 15.0,\n",
        "        perturb_deg: 15.0,\n        stripless_goals: true,\n",
    );
    refused_naming(&dir, &v2_text, "dataset.stripless_goals");
}

/// `goal_strip: Any` lands each attempt on one of its goal's strips drawn for it: the same
/// worlds and starts as the default job, with other strips named in some of them (the
/// strip entries of the first row differ where the v2 entries agree), the same bytes on 1
/// and 2 threads; and only observation 3 has strips to choose.
#[test]
fn goal_strip_any_draws_among_the_goals_strips() {
    use deadstick::dataset::read_episode;
    let dir = tmp("goal-strip");
    let v3_text = noisy_scripted_v3();
    let any = swap(
        &v3_text,
        "        teacher_noise_deg: 5.0,\n",
        "        teacher_noise_deg: 5.0,\n        goal_strip: Any,\n",
    );
    let plain = dir.join("plain");
    let out = run_dataset(&scenario(&dir, &v3_text), &plain, 32, 2);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (a, b) = (dir.join("a"), dir.join("b"));
    run_on_1_and_2_threads(&scenario(&dir, &any), &a, &b, 32);
    same_episodes(&a, &b, 32);
    let first = |root: &Path, id: u64| {
        read_episode(&root.join("deadstick/ds-worlds-v0/data"), id)
            .expect("episode")
            .obs(0)
            .to_vec()
    };
    let mut other = 0;
    for id in 0..32 {
        let (p, q) = (first(&plain, id), first(&a, id));
        assert_eq!(p[..80], q[..80], "episode {id}: the same world and start");
        if p[80..] != q[80..] {
            other += 1;
        }
    }
    assert!(
        other > 0,
        "no attempt of 32 landed on another strip than the most slack's"
    );
    let v2_text = swap(
        DS_WORLDS,
        "        perturb_deg: 15.0,\n",
        "        perturb_deg: 15.0,\n        goal_strip: Any,\n",
    );
    refused_naming(&dir, &v2_text, "dataset.goal_strip");
}

/// An attempt's episodes do not depend on the batch it ran in: the same job in batches of
/// 3 attempts and of `BATCH` (which shrinks near the end) writes the same files byte for byte.
#[test]
fn the_batch_size_changes_no_byte_of_a_dataset() {
    use deadstick::jobs::dataset::{BATCH, DatasetJob, generate_dataset};
    let dir = tmp("batches");
    let file = scenario(&dir, DS_WORLDS);
    let s = deadstick::scenario::Scenario::load(&file).expect("fixture loads");
    let mut runs = Vec::new();
    for batch in [3, BATCH] {
        let root = dir.join(format!("b{batch}"));
        let job = DatasetJob {
            root: root.clone(),
            name: s.name.clone(),
            episodes: 20,
            max_attempts: 300,
            batch,
            group: None,
        };
        let st = generate_dataset(&s, &job, 2, |_| {}).expect("the job runs");
        assert_eq!(st.kept, 20);
        runs.push(root);
    }
    let files = |root: &Path| -> Vec<(PathBuf, Vec<u8>)> {
        let data = root.join("deadstick/ds-worlds-v0/data");
        let mut v: Vec<(PathBuf, Vec<u8>)> = (0..20)
            .map(|i| PathBuf::from(i.to_string()).join("part-0.arrow"))
            .map(|p| (p.clone(), std::fs::read(data.join(&p)).expect("written")))
            .collect();
        v.push((
            "job.json".into(),
            std::fs::read(root.join("deadstick/ds-worlds-v0/job.json")).expect("job file"),
        ));
        v
    };
    assert_eq!(files(&runs[0]), files(&runs[1]));
}
