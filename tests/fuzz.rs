//! Fuzzing the engine's readers of outside files, in the test suite: the scenario loader
//! (byte mutations and structured mutations of every shipped scenario and test fixture), model
//! folders, dataset Arrow files and the shard folders of `engine merge`. No input may panic,
//! abort or hang: each is read or refused with an error that names where (the file, and for a
//! scenario the line and column).
//!
//! The mutations are drawn from a fixed seed, so a failure reproduces; each target runs for
//! `DEADSTICK_FUZZ_SECONDS` (default 4) and at least a minimum of inputs. A failing input is
//! written to a temporary file whose path the failure names.
mod common;

use deadstick::dataset::{Episode, read_episode, write_episode};
use deadstick::learn::ModelSet;
use deadstick::observation::OBS_DIM;
use deadstick::results::{RunReport, merge_shards, write_report};
use deadstick::scenario::Scenario;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Longest time one input may take before it counts as a hang.
const HANG: Duration = Duration::from_secs(5);

fn tmp(name: &str) -> common::Scratch {
    common::scratch("fuzz", name, true)
}

fn budget() -> Duration {
    let s = std::env::var("DEADSTICK_FUZZ_SECONDS")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or(4.0);
    Duration::from_secs_f64(s)
}

/// Hostile replacements for numbers and strings.
const NUMBERS: &[&str] = &[
    "NaN",
    "inf",
    "-inf",
    "-1",
    "0",
    "-0.0",
    "1e39",
    "1e-45",
    "4294967296",
    "4000000000",
    "18446744073709551616",
    "99999999999999999999999",
    "8192",
    "65536",
    "1.5",
    "-3",
];
const STRINGS: &[&str] = &[
    "\"\"",
    "\"../../outside\"",
    "\"a/b\"",
    "\"/etc\"",
    "\".\"",
    "\"\\u{0}\"",
    "\"models/none\"",
    "\"\u{1F6E9}\u{fe0f}\"",
];

/// One mutation of `seed` (bytes, or tokens when the text is RON or JSON).
fn mutate(seed: &[u8], r: &mut Pcg64Mcg) -> Vec<u8> {
    let mut b = seed.to_vec();
    let rounds = 1 + r.random_range(0..3);
    for _ in 0..rounds {
        if b.is_empty() {
            b.push(b'(');
        }
        let n = b.len();
        let i = r.random_range(0..n);
        match r.random_range(0..9) {
            0 => b.truncate(i),
            1 => b[i] ^= 1 << r.random_range(0..8),
            2 => b[i] = r.random::<u8>(),
            3 => {
                b.remove(i);
            }
            4 => b.insert(
                i,
                *b"(){}[],:\"0.eE-\n\\"
                    .get(r.random_range(0..16))
                    .unwrap_or(&b'x'),
            ),
            5 => {
                // Duplicate a chunk.
                let j = (i + r.random_range(1..64)).min(n);
                let chunk = b[i..j].to_vec();
                let at = r.random_range(0..=b.len());
                b.splice(at..at, chunk);
            }
            6 | 7 => {
                // Replace a number token with a hostile one.
                let text = String::from_utf8_lossy(&b).into_owned();
                let starts: Vec<usize> = text
                    .char_indices()
                    .filter(|&(k, c)| {
                        c.is_ascii_digit()
                            && !text[..k].ends_with(|p: char| p.is_ascii_alphanumeric() || p == '.')
                    })
                    .map(|(k, _)| k)
                    .collect();
                if let Some(&k) = starts.get(r.random_range(0..starts.len().max(1))) {
                    let len = text[k..]
                        .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == 'e' || c == '-'))
                        .unwrap_or(text.len() - k);
                    let with = NUMBERS[r.random_range(0..NUMBERS.len())];
                    b = format!("{}{with}{}", &text[..k], &text[k + len..]).into_bytes();
                }
            }
            _ => {
                // Replace a string literal with a hostile one.
                let text = String::from_utf8_lossy(&b).into_owned();
                let quotes: Vec<usize> = text.match_indices('"').map(|(k, _)| k).collect();
                if quotes.len() >= 2 {
                    let q = r.random_range(0..quotes.len() / 2) * 2;
                    let (a, z) = (quotes[q], quotes[q + 1]);
                    let with = STRINGS[r.random_range(0..STRINGS.len())];
                    b = format!("{}{with}{}", &text[..a], &text[z + 1..]).into_bytes();
                }
            }
        }
    }
    b
}

/// Runs `f` on inputs from `next` for the time budget (and at least `min` inputs); returns the
/// number of inputs. A panic, a hang or a bad error fails with the input saved.
fn fuzz(
    name: &str,
    min: usize,
    mut next: impl FnMut(&mut Pcg64Mcg) -> Vec<u8>,
    mut f: impl FnMut(&[u8]) -> Result<(), String>,
) -> usize {
    let mut r = Pcg64Mcg::seed_from_u64(0x00f0_22ed ^ name.len() as u64);
    let t0 = Instant::now();
    let mut n = 0;
    let current = std::env::temp_dir().join(format!("deadstick-fuzz-{name}-current"));
    while n < min || t0.elapsed() < budget() {
        let input = next(&mut r);
        // Kept on disk while it runs: an abort (which no test can catch) leaves it behind.
        std::fs::write(&current, &input).expect("save the input");
        let t = Instant::now();
        let outcome = catch_unwind(AssertUnwindSafe(|| f(&input)));
        let took = t.elapsed();
        let problem = match outcome {
            Err(p) => Some(format!(
                "panicked: {}",
                p.downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default()
            )),
            Ok(Err(m)) => Some(m),
            Ok(Ok(())) if took > HANG => Some(format!("took {took:?}")),
            Ok(Ok(())) => None,
        };
        if let Some(problem) = problem {
            let saved = std::env::temp_dir().join(format!("deadstick-fuzz-{name}-failure"));
            std::fs::write(&saved, &input).expect("save the input");
            panic!("{name}: input {n} ({}): {problem}", saved.display());
        }
        n += 1;
    }
    let _ = std::fs::remove_file(&current);
    n
}

/// The scenario texts of the repository: the shipped ones and the test fixtures.
fn scenario_corpus() -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for dir in ["scenarios", "tests/fixtures"] {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .expect(dir)
            .map(|e| e.expect("entry").path())
            .filter(|p| p.extension().is_some_and(|x| x == "ron"))
            .collect();
        files.sort();
        out.extend(files.iter().map(|p| std::fs::read(p).expect("read")));
    }
    assert!(
        out.len() >= 8,
        "the corpus holds the shipped scenarios and fixtures"
    );
    out
}

/// `file:line:col: ` at the start of an error.
fn located(msg: &str, file: &str) -> bool {
    let Some(rest) = msg.strip_prefix(&format!("{file}:")) else {
        return false;
    };
    let mut parts = rest.splitn(3, ':');
    let line = parts.next().and_then(|v| v.parse::<usize>().ok());
    let col = parts.next().and_then(|v| v.parse::<usize>().ok());
    line.is_some_and(|l| l >= 1) && col.is_some_and(|c| c >= 1) && parts.next().is_some()
}

#[test]
fn scenario_files_never_panic_and_every_refusal_has_a_location() {
    let corpus = scenario_corpus();
    let (mut ok, mut refused) = (0, 0);
    let n = fuzz(
        "scenario",
        2000,
        |r| mutate(&corpus[r.random_range(0..corpus.len())], r),
        |input| {
            let text = String::from_utf8_lossy(input);
            match Scenario::from_str_named(&text, Path::new("fuzz.ron")) {
                Ok(s) => {
                    ok += 1;
                    let _ = deadstick::scenario::memory::estimate(&s);
                    Ok(())
                }
                Err(e) => {
                    refused += 1;
                    let m = e.to_string();
                    if located(&m, "fuzz.ron") {
                        Ok(())
                    } else {
                        Err(format!("refused without a location: {m}"))
                    }
                }
            }
        },
    );
    assert!(n >= 2000);
    assert!(ok > 0 && refused > 0, "{ok} accepted, {refused} refused");
}

#[test]
fn model_folders_never_panic_and_errors_name_the_file() {
    let dir = tmp("models");
    let names = [
        "policy.json",
        "policy.safetensors",
        "dynamics.json",
        "dynamics.safetensors",
        "value.json",
        "value.safetensors",
    ];
    let originals: Vec<Vec<u8>> = names
        .iter()
        .map(|f| std::fs::read(Path::new("models/default").join(f)).expect("shipped model"))
        .collect();
    let which = std::cell::Cell::new(0usize);
    fuzz(
        "model",
        300,
        |r| {
            which.set(r.random_range(0..names.len()));
            // JSON files get token mutations too; weights only byte mutations.
            mutate(&originals[which.get()], r)
        },
        |input| {
            for (f, orig) in names.iter().zip(&originals) {
                std::fs::write(dir.join(f), orig).expect("restore");
            }
            std::fs::write(dir.join(names[which.get()]), input).expect("write");
            match ModelSet::load(&dir) {
                Ok(m) => {
                    let rows = vec![0.5f32; 3 * m.policy.in_dim()];
                    let _ = m.policy.predict_rows(&rows);
                    match m.mbop() {
                        Ok((d, v)) => {
                            let _ = d.predict_rows(&vec![0.5f32; 2 * d.in_dim()]);
                            let _ = v.predict_rows(&vec![0.5f32; 2 * v.in_dim()]);
                            Ok(())
                        }
                        // Every file is written, so a loaded folder has all three models.
                        Err(e) => Err(format!("loaded, but without MBOP's models: {e}")),
                    }
                }
                Err(e) => {
                    let m = e.to_string();
                    if m.contains(&dir.display().to_string()) {
                        Ok(())
                    } else {
                        Err(format!("the error names no file: {m}"))
                    }
                }
            }
        },
    );
}

#[test]
fn dataset_files_never_panic_and_errors_name_the_file() {
    let data = tmp("dataset");
    let t = 6;
    let ep = Episode {
        id: 0,
        attempt: 3,
        seed: 9,
        start: [100.0, 200.0, 300.0, 0.5],
        goal: [1000.0, 1000.0],
        map: ("main".into(), 7),
        field: 3,
        wind: [1.0, -2.0],
        success: true,
        perturbed: false,
        from_learner: false,
        obs_dim: OBS_DIM,
        observations: (0..=t).flat_map(|i| [i as f32; OBS_DIM]).collect(),
        states: (0..=t).map(|i| [i as f32, 1.0, 2.0, 0.5]).collect(),
        actions: (0..t).map(|i| 0.1 * i as f32).collect(),
        rewards: (0..t).map(|i| (i + 1 == t) as u8 as f64).collect(),
        terminations: (0..t).map(|i| i + 1 == t).collect(),
        truncations: vec![false; t],
    };
    write_episode(&data, &ep).expect("write");
    let files = ["0/part-0.arrow", "0/metadata.json"];
    let originals: Vec<Vec<u8>> = files
        .iter()
        .map(|f| std::fs::read(data.join(f)).expect("written"))
        .collect();
    assert_eq!(read_episode(&data, 0).expect("reads back"), ep);
    let which = std::cell::Cell::new(0usize);
    fuzz(
        "dataset",
        1000,
        |r| {
            which.set(r.random_range(0..files.len()));
            mutate(&originals[which.get()], r)
        },
        |input| {
            for (f, orig) in files.iter().zip(&originals) {
                std::fs::write(data.join(f), orig).expect("restore");
            }
            std::fs::write(data.join(files[which.get()]), input).expect("write");
            match read_episode(&data, 0) {
                Ok(_) => Ok(()),
                Err(e) => {
                    let m = e.to_string();
                    if m.contains(&data.display().to_string()) {
                        Ok(())
                    } else {
                        Err(format!("the error names no file: {m}"))
                    }
                }
            }
        },
    );
}

#[test]
fn shard_folders_never_panic_and_errors_name_the_folder() {
    let text = r#"Scenario(
    name: "shards",
    groups: [
        GroupSpec(name: "a", count: 2, controller: Constant(0.0)),
        GroupSpec(name: "b", count: 2, controller: Constant(5.0)),
    ],
)"#;
    let s = Scenario::from_str_named(text, Path::new("shards.ron")).expect("valid");
    let base = tmp("shards");
    let mut dirs = Vec::new();
    for i in 0..2u32 {
        let mut flown = s.clone();
        for (k, g) in flown.groups.iter_mut().enumerate() {
            if k as u32 != i {
                g.count = 0;
            }
        }
        let r = deadstick::app::run_scenario(&flown, &deadstick::app::RunOptions::single(16))
            .expect("runs");
        let d = base.join(format!("s{i}"));
        write_report(&RunReport::new(s.clone(), r.aircraft, Some((i, 2))), &d).expect("write");
        dirs.push(d);
    }
    let merged = merge_shards(&dirs).expect("the shards merge");
    assert_eq!(merged.aircraft.len(), 4);
    let originals: Vec<Vec<u8>> = dirs
        .iter()
        .map(|d| std::fs::read(d.join("results.json")).expect("written"))
        .collect();
    let which = std::cell::Cell::new(0usize);
    fuzz(
        "shards",
        300,
        |r| {
            which.set(r.random_range(0..dirs.len()));
            mutate(&originals[which.get()], r)
        },
        |input| {
            for (d, orig) in dirs.iter().zip(&originals) {
                std::fs::write(d.join("results.json"), orig).expect("restore");
            }
            std::fs::write(dirs[which.get()].join("results.json"), input).expect("write");
            match merge_shards(&dirs) {
                Ok(_) => Ok(()),
                Err(e) => {
                    let m = e.to_string();
                    if dirs.iter().any(|d| m.contains(&d.display().to_string()))
                        || m.starts_with("shard ")
                    {
                        Ok(())
                    } else {
                        Err(format!("the error names no folder: {m}"))
                    }
                }
            }
        },
    );
}
