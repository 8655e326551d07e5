//! A recording written by `engine run --rrd` passes `rerun rrd verify`, and `rerun rrd print`
//! lists the entities a user looks for. Needs the Rerun CLI: `scripts/test.sh` installs it
//! (rerun-sdk 0.36.3 from PyPI) and points `DEADSTICK_RERUN` at it.
#![cfg(feature = "rerun")]
mod common;

use std::process::Command;

fn rerun_cli() -> String {
    std::env::var("DEADSTICK_RERUN").unwrap_or_else(|_| "rerun".into())
}

/// `engine run FILE --rrd DIR/run.rrd`, which must succeed; the recording's path.
fn record(dir: &std::path::Path, file: &std::path::Path) -> std::path::PathBuf {
    let rrd = dir.join("run.rrd");
    let st = Command::new(env!("CARGO_BIN_EXE_engine"))
        .args(["run", "--quiet", "--out"])
        .arg(dir.join("out"))
        .arg(file)
        .arg("--rrd")
        .arg(&rrd)
        .status()
        .expect("engine runs");
    assert!(st.success());
    rrd
}

#[test]
fn engine_run_writes_a_recording_that_rerun_verifies_and_lists() {
    let dir = common::scratch("rrd", "run", true);
    // default.ron with 20 scripted aircraft carrying a 64 × 64 camera and 20 bc aircraft.
    let text = include_str!("fixtures/recording_small_camera.ron");
    let file = dir.join("small.ron");
    std::fs::write(&file, text).expect("write");
    let rrd = record(&dir, &file);
    assert!(rrd.exists(), "the recording is in place after the run");
    let verify = Command::new(rerun_cli())
        .args(["rrd", "verify"])
        .arg(&rrd)
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "cannot run `{} rrd verify` ({e}); run the tests with scripts/test.sh",
                rerun_cli()
            )
        });
    assert!(
        verify.status.success(),
        "rrd verify failed: {}{}",
        String::from_utf8_lossy(&verify.stdout),
        String::from_utf8_lossy(&verify.stderr)
    );
    let print = Command::new(rerun_cli())
        .args(["rrd", "print", "-vv"])
        .arg(&rrd)
        .output()
        .expect("rrd print");
    assert!(print.status.success());
    let text = String::from_utf8_lossy(&print.stdout).to_string()
        + &String::from_utf8_lossy(&print.stderr);
    for entity in [
        "/maps/main/image",
        "/world/main/ground",
        "/world/main/obstacles",
        "/world/main/goal",
        "/world/main/target_field",
        "/world/aircraft/scripted",
        "/world/aircraft/constant",
        "/world/paths/scripted",
        "/aircraft/scripted/0/altitude",
        "/aircraft/scripted/0/bank",
        "/aircraft/scripted/0/health",
        "/events",
        "/camera/scripted/0",
    ] {
        assert!(
            text.contains(entity),
            "`rerun rrd print` does not list {entity}"
        );
    }
    for timeline in ["step", "sim_time"] {
        assert!(
            text.contains(&format!("index_name: {timeline}")),
            "no {timeline} timeline"
        );
    }
}

/// Writes `text` as `NAME.ron` in a fresh folder, records it (`record`), and returns the
/// folder, the recording and what `rerun rrd print -vv` says of it.
fn record_text(name: &str, text: &str) -> (common::Scratch, std::path::PathBuf, String) {
    let dir = common::scratch("rrd", name, true);
    let file = dir.join(format!("{name}.ron"));
    std::fs::write(&file, text).expect("write");
    let rrd = record(&dir, &file);
    let print = Command::new(rerun_cli())
        .args(["rrd", "print", "-vv"])
        .arg(&rrd)
        .output()
        .expect("rrd print");
    let printed = String::from_utf8_lossy(&print.stdout).to_string()
        + &String::from_utf8_lossy(&print.stderr);
    (dir, rrd, printed)
}

#[test]
fn a_recording_shows_the_landing_strips_chosen_for_best_reachable_goals() {
    let (_dir, rrd, text) = record_text(
        "sites",
        r#"Scenario(
    name: "sites",
    goal: BestReachable(),
    groups: [GroupSpec(
        name: "any", count: 8, controller: Scripted(ScriptedConfig()),
        start: StartSpec(centre_tiles: (128.0, 128.0, 20.0), half_xy_tiles: (100.0, 100.0), depth_tiles: 5.0),
    )],
)"#,
    );
    let verify = Command::new(rerun_cli())
        .args(["rrd", "verify"])
        .arg(&rrd)
        .status()
        .expect("rrd verify runs");
    assert!(verify.success());
    assert!(
        text.contains("/world/main/sites") && text.contains("LineStrips3D"),
        "`rerun rrd print` does not list the chosen strips"
    );
}

#[test]
fn a_recording_shows_the_sites_chosen_again_in_flight() {
    // Aircraft holding their heading from 420 m lose their first site and choose again.
    let (dir, _, text) = record_text(
        "rechosen",
        r#"Scenario(
    name: "rechosen",
    seed: 11,
    goal: BestReachable(recheck_s: 10.0),
    groups: [GroupSpec(
        name: "straight", count: 12, controller: Constant(0.0),
        start: StartSpec(centre_tiles: (128.0, 128.0, 26.25), half_xy_tiles: (90.0, 90.0), depth_tiles: 0.0),
    )],
)"#,
    );
    let results: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("out/results.json")).expect("results"),
    )
    .expect("json");
    let changes: u64 = results["aircraft"]
        .as_array()
        .expect("aircraft")
        .iter()
        .map(|a| a["site_changes"].as_u64().unwrap_or(0))
        .sum();
    assert!(changes > 0, "no aircraft chose again");
    assert!(
        text.contains("/world/main/sites_rechosen"),
        "`rerun rrd print` does not list the strips chosen again"
    );
}
