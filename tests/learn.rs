//! Learned controllers: the shipped models load and fly, model files fail clearly, training
//! writes its outputs and resumes, MBOP decisions do not depend on batching, and a model that
//! produces NaN ends only its own aircraft.
mod common;

use deadstick::app::{RunOptions, run_scenario};
use deadstick::learn::train::{TrainEvent, random_net};
use deadstick::learn::{MbopParams, ModelKind, ModelSet, NetConfig, TrainConfig, trajopt};
use deadstick::scenario::Scenario;
use std::path::Path;

const SHIPPED: &str = "models/default";

fn tmp(name: &str) -> common::Scratch {
    common::scratch("learn", name, true)
}

fn copy_models(to: &Path) {
    copy_models_from(to, &ModelKind::ALL.map(|k| (SHIPPED, k)));
}

/// Copies each (folder, kind)'s model files into the folder `to`.
fn copy_models_from(to: &Path, models: &[(&str, ModelKind)]) {
    std::fs::create_dir_all(to).expect("dir");
    for &(from, k) in models {
        for ext in ["json", "safetensors"] {
            let f = format!("{}.{ext}", k.stem());
            std::fs::copy(Path::new(from).join(&f), to.join(&f)).expect("copy model");
        }
    }
}

/// default.ron's start cube and goal with only the given groups.
fn scenario_with(groups: &str) -> Scenario {
    let text = format!(
        r#"Scenario(
    name: "learned",
    seed: 3,
    maps: [MapSpec(name: "main", seed: 7)],
    goal: Poi,
    groups: [{groups}],
    limits: Limits(dt_s: 1.0, max_steps: 1000, z_max_m: 1024.0),
)"#
    );
    Scenario::from_str_named(&text, Path::new("learned.ron")).expect("valid scenario")
}

/// Flies `n_bc` BC and `n_mbop` MBOP aircraft of the models in `dir` from held-out starts of
/// the paper's map (another start stream than the demonstrations') and returns the two
/// groups' summaries.
fn fly_bc_and_mbop(
    dir: &str,
    n_bc: u32,
    n_mbop: u32,
) -> (
    deadstick::results::GroupSummary,
    deadstick::results::GroupSummary,
) {
    let s = scenario_with(&format!(
        r#"GroupSpec(name: "bc", count: {n_bc}, start_seed: Some(424242), controller: Bc(BcConfig(model: "{dir}"))),
           GroupSpec(name: "mbop", count: {n_mbop}, controller: Mbop(MbopConfig(model: "{dir}")))"#
    ));
    let r = run_scenario(&s, &RunOptions::default()).expect("run");
    let group = |name: &str| {
        r.summary
            .iter()
            .find(|g| g.group == name)
            .cloned()
            .unwrap_or_else(|| panic!("no {name} group"))
    };
    (group("bc"), group("mbop"))
}

/// Flies `n` BC aircraft of the policy in `dir` from held-out starts of the paper's cube
/// (the start stream of [`fly_bc_and_mbop`]'s BC group) and returns their summary; none may
/// end as a controller failure.
fn fly_bc_on_the_cube(dir: &str, n: u32) -> deadstick::results::GroupSummary {
    let s = scenario_with(&format!(
        r#"GroupSpec(name: "bc", count: {n}, start_seed: Some(424242), controller: Bc(BcConfig(model: "{dir}")))"#
    ));
    let r = run_scenario(&s, &RunOptions::default()).expect("run");
    let bc = r.summary[0].clone();
    assert_eq!((bc.n, bc.controller_failure), (n as usize, 0), "{dir}");
    bc
}

#[test]
fn shipped_models_load_and_bc_lands_in_the_target_field_on_nine_starts_in_ten() {
    let set = ModelSet::load(Path::new(SHIPPED)).expect("shipped models load");
    assert!(
        set.mbop().is_ok(),
        "the shipped folder has dynamics and value"
    );
    let (bc, mbop) = fly_bc_and_mbop(SHIPPED, 200, 8);
    assert!(
        bc.success_rate >= 0.9,
        "BC lands safely in the target field on {:.1}% of held-out in-distribution starts",
        100.0 * bc.success_rate
    );
    assert_eq!(mbop.n, 8);
    assert_eq!(mbop.controller_failure, 0, "MBOP decisions stay finite");
}

#[test]
fn the_general_v2_policy_lands_on_a_map_it_never_saw() {
    // models/general was trained on terrain seeds 100000–100999; seed 7 (the paper's map)
    // and its start cube are new to it.
    let general = concat!(env!("CARGO_MANIFEST_DIR"), "/models/general");
    let set = ModelSet::load(Path::new(general)).expect("shipped general models load");
    assert_eq!(set.policy.obs(), deadstick::observation::ObsVersion::V2);
    assert!(
        set.mbop().is_ok(),
        "the general folder has dynamics and value"
    );
    assert_eq!(
        set.dynamics.as_ref().expect("dynamics").members(),
        2,
        "a head per trajectory"
    );
    let (bc, mbop) = fly_bc_and_mbop(general, 100, 4);
    assert!(
        bc.success_rate >= 0.85,
        "BC v2 lands safely in the target field on {:.1}% of starts over an unseen map",
        100.0 * bc.success_rate
    );
    assert_eq!(
        (mbop.n, mbop.controller_failure),
        (4, 0),
        "MBOP v2 decisions stay finite"
    );
}

#[test]
fn the_dart_policy_flies_a_map_it_never_saw() {
    // models/dart learnt from a noisy scripted teacher on terrain seeds 100000–100999; the
    // paper's map (seed 7) and its start cube are new to it. It has no MBOP models.
    let dart = concat!(env!("CARGO_MANIFEST_DIR"), "/models/dart");
    let set = ModelSet::load(Path::new(dart)).expect("shipped dart policy loads");
    assert_eq!(set.policy.obs(), deadstick::observation::ObsVersion::V2);
    assert!(set.mbop().is_err(), "a policy alone");
    let bc = &fly_bc_on_the_cube(dart, 100);
    eprintln!("DART policy: {:.1}% of 100 starts", 100.0 * bc.success_rate);
    // Measured 91 of 100 (the general policy: 95; the DART policy trained for 20 000 steps
    // on the previous teacher's data: 76).
    assert!(
        bc.success_rate >= 0.85,
        "the DART policy lands safely in the target field on {:.1}% of starts over an unseen map",
        100.0 * bc.success_rate
    );
}

#[test]
fn the_v3_dart_policy_lands_on_unseen_maps_with_and_without_a_strip_through_the_goal() {
    // models/dart3 reads observation v3 (v2 and the goal's strip) and learnt on terrain seeds
    // 100000–100999, where every goal had a strip. The paper's cube is new to it, and so is
    // forest_oob's forest_high, a forest-heavy map (below).
    let dart3 = concat!(env!("CARGO_MANIFEST_DIR"), "/models/dart3");
    let set = ModelSet::load(Path::new(dart3)).expect("shipped dart3 policy loads");
    assert_eq!(set.policy.obs(), deadstick::observation::ObsVersion::V3);
    assert!(
        set.mbop().is_ok(),
        "the dart3 folder has dynamics and value"
    );
    let bc = &fly_bc_on_the_cube(dart3, 100);
    eprintln!(
        "v3 DART policy on the cube: {:.1}% of 100 starts",
        100.0 * bc.success_rate
    );
    // Measured 98 of 100 (the v2 DART policy: 91).
    assert!(
        bc.success_rate >= 0.9,
        "the v3 DART policy lands in the target field on {:.1}% of the cube's starts",
        100.0 * bc.success_rate
    );
    // forest_b's goal field: trees at its edge stand above the glide under every approach
    // that starts on the map, so its strips have displaced thresholds; with `displace_m: 0`
    // it holds none and the strip entries are blank.
    let map = common::FOREST_B;
    let fly = |landing: &str| {
        let text = format!(
            r#"Scenario(
    name: "forest_b",
    seed: 3,
    maps: [{map}],
    goal: Poi,
    {landing}
    groups: [GroupSpec(name: "bc", count: 30, start_seed: Some(424242),
        controller: Bc(BcConfig(model: "{dart3}")),
        start: StartSpec(centre_tiles: (160.0, 90.0, 63.0), half_xy_tiles: (25.0, 25.0),
            depth_tiles: 3.0, heading_deg: Fixed(270.0)))],
    limits: Limits(dt_s: 1.0, max_steps: 1200, z_max_m: 1024.0),
)"#
        );
        let s = Scenario::from_str_named(&text, Path::new("forest_b.ron")).expect("valid scenario");
        run_scenario(&s, &RunOptions::default()).expect("run")
    };
    // Every aircraft's feasibility record has a margin for the goal's strip, or every one
    // has none.
    let all_with_strip = |r: &deadstick::results::RunReport, strip: bool| {
        r.aircraft
            .iter()
            .all(|a| a.feasibility.is_some_and(|f| f.margin_m.is_some() == strip))
    };
    let displaced = fly("");
    assert!(
        all_with_strip(&displaced, true),
        "the goal's field holds a strip past the trees"
    );
    let blank = fly("landing: LandingSpec(sites: SiteOptions(displace_m: 0.0)),");
    assert!(
        all_with_strip(&blank, false),
        "without displaced thresholds no strip runs through the goal's field"
    );
    let (with, without) = (&displaced.summary[0], &blank.summary[0]);
    eprintln!(
        "v3 DART policy on forest_b: {:.1}% of 30 starts with the displaced strip, {:.1}% with blank strip entries",
        100.0 * with.success_rate,
        100.0 * without.success_rate
    );
    // Measured 27 of 30 with the displaced strip and 21 of 30 with blank entries.
    assert!(
        with.success_rate >= 0.85 && with.success > without.success,
        "the v3 DART policy lands in the field of the displaced strip from {:.1}% of starts \
         ({:.1}% with blank strip entries)",
        100.0 * with.success_rate,
        100.0 * without.success_rate
    );
    assert!(
        without.success_rate >= 0.6,
        "the v3 DART policy lands in the target field on {:.1}% of starts whose goal has no strip",
        100.0 * without.success_rate
    );
}

#[test]
fn the_dagger_policy_stays_on_an_unseen_map_where_its_learner_left_it() {
    // models/dagger3 is one DAgger round on models/dart3 (the scripted expert flew on from
    // states models/dart3 flew to). On forest_oob's unseen_b (seed 6006, forest-heavy), where
    // models/dart3 leaves the map from 11 of 60 starts, both fly the same 60 starts of the
    // paper's cube.
    let root = env!("CARGO_MANIFEST_DIR");
    let group = |name: &str, model: &str| {
        format!(
            r#"GroupSpec(name: "{name}", count: 60, start_seed: Some(424242),
        controller: Bc(BcConfig(model: "{root}/models/{model}")),
        start: StartSpec(centre_tiles: (128.0, 128.0, 64.0), half_xy_tiles: (10.0, 10.0),
            depth_tiles: 10.0, heading_deg: Uniform(0.0, 360.0)))"#
        )
    };
    let text = format!(
        r#"Scenario(
    name: "unseen_b",
    seed: 3,
    maps: [MapSpec(name: "unseen_b", seed: 6006, terrain: TerrainParams(
        prior: FieldPrior(grass: 0.25, orchard: 0.15, crops: 0.1, forest: 0.5)))],
    goal: Poi,
    groups: [{}, {}],
    limits: Limits(dt_s: 1.0, max_steps: 1200, z_max_m: 1024.0),
)"#,
        group("dart3", "dart3"),
        group("dagger3", "dagger3")
    );
    let s = Scenario::from_str_named(&text, Path::new("unseen_b.ron")).expect("valid scenario");
    let r = run_scenario(&s, &RunOptions::default()).expect("run");
    let (dart3, dagger3) = (&r.summary[0], &r.summary[1]);
    eprintln!(
        "unseen_b: dart3 {} landed, {} off the map; dagger3 {} landed, {} off the map",
        dart3.success, dart3.out_of_bounds, dagger3.success, dagger3.out_of_bounds
    );
    for g in [dart3, dagger3] {
        assert_eq!((g.n, g.controller_failure), (60, 0));
    }
    assert!(
        dagger3.out_of_bounds < dart3.out_of_bounds && dagger3.success > dart3.success,
        "the DAgger round keeps more flights on the map and in the field: {} / {} off the map, {} / {} landed",
        dagger3.out_of_bounds,
        dart3.out_of_bounds,
        dagger3.success,
        dart3.success
    );
    let bc = &fly_bc_on_the_cube(&format!("{root}/models/dagger3"), 100);
    assert!(
        bc.success_rate >= 0.9,
        "the DAgger policy lands in the target field on {:.1}% of the cube's starts",
        100.0 * bc.success_rate
    );
}

#[test]
fn corrupt_truncated_and_mismatched_model_files_are_clear_errors() {
    let dir = tmp("corrupt");
    // Missing folder.
    let e = ModelSet::load(&dir.join("nope")).expect_err("missing");
    assert!(e.to_string().contains("nope"), "{e}");
    // Truncated weights.
    let t = dir.join("truncated");
    copy_models(&t);
    let w = t.join("policy.safetensors");
    let bytes = std::fs::read(&w).expect("read");
    std::fs::write(&w, &bytes[..bytes.len() / 2]).expect("truncate");
    let e = ModelSet::load(&t).expect_err("truncated");
    assert!(
        e.to_string().contains("policy.safetensors") && e.to_string().contains("safetensors"),
        "{e}"
    );
    // Garbage.
    std::fs::write(&w, b"not a model").expect("garbage");
    let e = ModelSet::load(&t).expect_err("garbage");
    assert!(e.to_string().contains("policy.safetensors"), "{e}");
    // Metadata that does not match the weights.
    let m = dir.join("mismatch");
    copy_models(&m);
    let meta = m.join("dynamics.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&meta).expect("read")).expect("json");
    v["net"]["hidden"] = serde_json::json!([7, 7]);
    std::fs::write(&meta, v.to_string()).expect("write");
    let e = ModelSet::load(&m).expect_err("mismatch");
    assert!(
        e.to_string().contains("dynamics.safetensors") && e.to_string().contains("shape"),
        "{e}"
    );
    // Normalisation in the metadata that disagrees with the one stored beside the weights.
    let n = dir.join("norm");
    copy_models(&n);
    let meta = n.join("value.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&meta).expect("read")).expect("json");
    v["output"]["mean"] = serde_json::json!([12.5]);
    std::fs::write(&meta, v.to_string()).expect("write");
    let e = ModelSet::load(&n).expect_err("normalisation mismatch");
    assert!(
        e.to_string().contains("value.safetensors") && e.to_string().contains("norm.out_mean"),
        "{e}"
    );
    // A model of another observation version is refused at load, naming its file.
    let o = dir.join("obs_version");
    copy_models(&o);
    let meta = o.join("policy.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&meta).expect("read")).expect("json");
    v["observation_version"] = serde_json::json!(4);
    std::fs::write(&meta, v.to_string()).expect("write");
    let e = ModelSet::load(&o).expect_err("an unknown observation version");
    assert!(
        e.to_string().contains("policy.json") && e.to_string().contains("observation version 4"),
        "{e}"
    );
    // A v1 folder whose policy claims v2 does not match its own weights: refused, named.
    v["observation_version"] = serde_json::json!(2);
    std::fs::write(&meta, v.to_string()).expect("write");
    let e = ModelSet::load(&o).expect_err("a v1 policy labelled v2");
    assert!(e.to_string().contains("policy.safetensors"), "{e}");
    // A scenario naming a broken folder is refused before flying, naming the field.
    let text = format!(
        r#"Scenario(name: "x", groups: [GroupSpec(name: "bc", count: 1, controller: Bc(BcConfig(model: "{}")))])"#,
        m.join("missing").display()
    );
    let e = Scenario::from_str_named(&text, Path::new("x.ron")).expect_err("refused");
    assert!(e.to_string().contains("groups[0].controller"), "{e}");
}

#[test]
fn a_model_that_gives_nan_ends_only_its_own_aircraft() {
    let dir = tmp("nan");
    let bad = dir.join("bad");
    copy_models(&bad);
    let meta = bad.join("policy.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&meta).expect("read")).expect("json");
    // Tiny input scales overflow the first layer: the policy's output is not finite. The
    // normalisation is stored twice (metadata and weights file) and must agree.
    v["input"]["std"] = serde_json::json!(vec![1e-38f32; 9]);
    std::fs::write(&meta, v.to_string()).expect("write");
    let wpath = bad.join("policy.safetensors");
    let mut t = candle_core::safetensors::load(&wpath, &candle_core::Device::Cpu).expect("load");
    t.insert(
        "norm.in_std".into(),
        candle_core::Tensor::from_slice(&[1e-38f32; 9], 9, &candle_core::Device::Cpu).expect("t"),
    );
    candle_core::safetensors::save(&t, &wpath).expect("save");
    let s = scenario_with(&format!(
        r#"GroupSpec(name: "bad", count: 5, controller: Bc(BcConfig(model: "{}"))),
           GroupSpec(name: "good", count: 20, controller: Bc(BcConfig(model: "{SHIPPED}")))"#,
        bad.display()
    ));
    let r = run_scenario(&s, &RunOptions::default()).expect("run");
    let badg = r.summary.iter().find(|g| g.group == "bad").expect("bad");
    let good = r.summary.iter().find(|g| g.group == "good").expect("good");
    assert_eq!(
        badg.controller_failure, 5,
        "every aircraft of the NaN model fails"
    );
    assert_eq!(good.controller_failure, 0);
    assert!(good.success > 0, "the others fly on and land");
}

/// MBOP's policy heads (`policy_heads`): trajectory n is proposed by policy member n mod K
/// alone. With one trajectory, no noise and no mixing, the first planned action is member
/// 0's own bank, and without heads the members' mean; the two members disagree, so a flag
/// that changed nothing would be seen.
#[test]
fn mbop_policy_heads_propose_each_trajectory_with_one_member() {
    use deadstick::learn::Scratch;
    let net = NetConfig {
        hidden: vec![32, 32],
        ensemble: 2,
    };
    let pi = random_net(ModelKind::Policy, &net, 11).expect("pi");
    let f = random_net(ModelKind::Dynamics, &net, 12).expect("f");
    let v = random_net(ModelKind::Value, &net, 13).expect("v");
    let heads = MbopParams {
        n: 1,
        horizon: 3,
        sigma: 0.0,
        beta: 0.0,
        policy_heads: true,
        ..Default::default()
    };
    let obs: Vec<f32> = (0..9).map(|i| (i as f32 * 0.61).cos()).collect();
    let noise = vec![0.0f32; heads.n * heads.horizon];
    let first = |p: &MbopParams| {
        let mut plan = vec![0.0f32; p.horizon];
        let ok = trajopt(&pi, &f, &v, p, 0.5, &obs, &mut plan, &noise).expect("a decision");
        assert_eq!(ok, vec![true]);
        plan[0]
    };
    let mut x1 = obs.clone();
    x1.push(1.0);
    let member = |m: usize| {
        let mut out = Vec::new();
        pi.predict_member_aug_into(m, &x1, &mut out, &mut Scratch::default())
            .expect("member");
        out[0].clamp(-1.0, 1.0)
    };
    let mean = pi.predict_rows(&obs).expect("mean")[0].clamp(-1.0, 1.0);
    assert!(
        (member(0) - member(1)).abs() > 1e-3,
        "{} and {}",
        member(0),
        member(1)
    );
    assert!(
        (first(&heads) - member(0)).abs() < 1e-6,
        "{} against member 0's {}",
        first(&heads),
        member(0)
    );
    let without = MbopParams {
        policy_heads: false,
        ..heads
    };
    assert!(
        (first(&without) - mean).abs() < 1e-6,
        "{} against the mean {mean}",
        first(&without)
    );
}

/// Aircraft flown by one model folder share a batch only when every MBOP setting is the same:
/// a group whose settings differ from another's in one field alone (`policy_heads`, the
/// newest) flies in the other's world exactly as it flies on its own, and differently from
/// the other (the same starts; no action noise, so only the settings tell the flights apart).
#[test]
fn groups_that_differ_in_one_setting_fly_each_with_its_own() {
    let t = tmp("setting_keys");
    let dir = t.join("models");
    copy_models_from(
        &dir,
        &[
            ("models/dagger3x5", ModelKind::Policy),
            ("models/dart3", ModelKind::Dynamics),
            ("models/dart3", ModelKind::Value),
        ],
    );
    let mbop = |name: &str, heads: bool| {
        format!(
            r#"GroupSpec(name: "{name}", count: 3, start_seed: Some(4242), controller: Mbop(MbopConfig(model: {dir:?}, n: 20, sigma: 0.0, beta: 0.0, replan_every: 5, policy_heads: {heads})))"#
        )
    };
    let fly = |groups: &[String]| {
        let r =
            run_scenario(&scenario_with(&groups.join(", ")), &RunOptions::default()).expect("run");
        move |name: &str| -> Vec<_> {
            r.aircraft
                .iter()
                .filter(|a| a.group == name)
                .map(|a| (a.start, a.steps, a.stop, a.outcome.clone()))
                .collect()
        }
    };
    let (a, b) = (mbop("a", false), mbop("b", true));
    let together = fly(&[a.clone(), b.clone()]);
    let (first, second) = (together("a"), together("b"));
    assert_eq!(second.len(), 3, "{b}");
    assert_eq!(
        second,
        fly(std::slice::from_ref(&b))("b"),
        "{b} flies as on its own"
    );
    assert_eq!(
        first,
        fly(std::slice::from_ref(&a))("a"),
        "{a} flies as on its own"
    );
    assert!(
        first.iter().zip(&second).all(|(x, y)| x.0 == y.0),
        "the same starts"
    );
    assert_ne!(
        first, second,
        "{a} and {b}: the setting changes the flights"
    );
}

#[test]
fn mbop_decisions_do_not_depend_on_batching() {
    let net = NetConfig {
        hidden: vec![32, 32],
        ensemble: 2,
    };
    let pi = random_net(ModelKind::Policy, &net, 1).expect("pi");
    let f = random_net(ModelKind::Dynamics, &net, 2).expect("f");
    let v = random_net(ModelKind::Value, &net, 3).expect("v");
    let p = MbopParams {
        n: 16,
        horizon: 5,
        ..Default::default()
    };
    let obs: Vec<f32> = (0..3 * 9).map(|i| (i as f32 * 0.37).sin()).collect();
    let noise: Vec<f32> = (0..3 * p.n * p.horizon)
        .map(|i| (i as f32 * 1.3).cos())
        .collect();
    let mut together = vec![0.1f32; 3 * p.horizon];
    let ok = trajopt(&pi, &f, &v, &p, 0.5, &obs, &mut together, &noise).expect("batch");
    assert_eq!(ok, vec![true; 3]);
    assert!(
        together.iter().all(|a| (-1.0..=1.0).contains(a)),
        "actions are clipped"
    );
    for b in 0..3 {
        let mut alone = vec![0.1f32; p.horizon];
        let nb = &noise[b * p.n * p.horizon..(b + 1) * p.n * p.horizon];
        trajopt(
            &pi,
            &f,
            &v,
            &p,
            0.5,
            &obs[b * 9..(b + 1) * 9],
            &mut alone,
            nb,
        )
        .expect("one");
        for (x, y) in alone
            .iter()
            .zip(&together[b * p.horizon..(b + 1) * p.horizon])
        {
            assert_eq!(
                x.to_bits(),
                y.to_bits(),
                "aircraft {b}: {x} alone vs {y} in the batch"
            );
        }
    }
}

#[test]
fn mbop_v2_decisions_rebuild_observations_and_do_not_depend_on_batching() {
    // Observation v3 (v2 and the strip) rebuilds its imagined observations the same way.
    for v in [
        deadstick::observation::ObsVersion::V2,
        deadstick::observation::ObsVersion::V3,
    ] {
        mbop_egocentric(v);
    }
}

fn mbop_egocentric(v: deadstick::observation::ObsVersion) {
    use deadstick::learn::mbop::trajopt_v2;
    use deadstick::learn::train::random_net_of;
    use deadstick::observation::v2;
    let net = NetConfig {
        hidden: vec![32, 32],
        ensemble: 3,
    };
    let pi = random_net_of(ModelKind::Policy, &net, 1, v).expect("pi");
    let f = random_net_of(ModelKind::Dynamics, &net, 2, v).expect("f");
    let val = random_net_of(ModelKind::Value, &net, 3, v).expect("v");
    assert_eq!(
        (pi.in_dim(), f.in_dim(), f.out_dim()),
        (v.dim(), v.dim() + 1, 5)
    );
    let m = deadstick::scenario::MapSpec::default();
    let grid = deadstick::terrain::MapGrid::new(
        &m.name,
        m.seed,
        &m.terrain,
        deadstick::terrain::generate(&m.terrain, m.seed),
    );
    let params = deadstick::aircraft::dynamics::GlideParams::default();
    // The PoI: a goal with a strip through it.
    let poi = deadstick::scenario::resolve_goal(&grid, &deadstick::scenario::GoalSpec::Poi)
        .expect("a PoI");
    let (goal, field) = (poi.pos, poi.field);
    let strip = v.sees_strip().then(|| {
        deadstick::sites::goal_site(&grid, goal, field, &params, &Default::default())
            .expect("a strip")
    });
    let ctx = v2::Context::new(&grid, goal, field, &params).with_strip(strip);
    let p = MbopParams {
        n: 12,
        horizon: 4,
        ..Default::default()
    };
    let kins: Vec<[f32; 5]> = (0..3)
        .map(|b| {
            [
                1500.0 + 100.0 * b as f32,
                1800.0,
                400.0,
                0.3 * b as f32,
                0.0,
            ]
        })
        .collect();
    let noise: Vec<f32> = (0..3 * p.n * p.horizon)
        .map(|i| (i as f32 * 1.3).cos())
        .collect();
    let mut together = vec![0.1f32; 3 * p.horizon];
    let ctxs = vec![ctx; 3];
    let ok =
        trajopt_v2(&pi, &f, &val, &p, 0.5, &kins, &ctxs, &mut together, &noise).expect("batch");
    assert_eq!(ok, vec![true; 3]);
    for b in 0..3 {
        let mut alone = vec![0.1f32; p.horizon];
        let nb = &noise[b * p.n * p.horizon..(b + 1) * p.n * p.horizon];
        trajopt_v2(
            &pi,
            &f,
            &val,
            &p,
            0.5,
            &kins[b..b + 1],
            &ctxs[..1],
            &mut alone,
            nb,
        )
        .expect("one");
        let t = &together[b * p.horizon..(b + 1) * p.horizon];
        assert_eq!(
            alone.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            t.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            "aircraft {b}"
        );
    }
    // v1 models cannot fly a v2 decision.
    let pi1 = random_net(ModelKind::Policy, &net, 1).expect("pi1");
    let err = trajopt_v2(&pi1, &f, &val, &p, 0.5, &kins, &ctxs, &mut together, &noise)
        .expect_err("v1 policy refused");
    assert!(err.to_string().contains("version 2"), "{err}");
}

#[test]
fn a_rows_prediction_is_bit_identical_whatever_the_batch_and_threads() {
    // The shipped sizes (2 × 256) with an ensemble, and layers deeper than gemm's one pass of
    // 512 (before the dynamics' narrow output, whose depth blocks change with the rows); a
    // policy's one-column output and the dynamics' several; batches that cross inference
    // blocks and pass 256 rows (where gemm changes its kernels for a one-column output).
    let sizes = [vec![256, 256], vec![600, 600]];
    for (hidden, kind) in sizes
        .iter()
        .flat_map(|h| [(h, ModelKind::Policy), (h, ModelKind::Dynamics)])
    {
        let net = NetConfig {
            hidden: hidden.clone(),
            ensemble: 2,
        };
        let pi = random_net(kind, &net, 11).expect("net");
        let o = pi.out_dim();
        let d = pi.in_dim();
        let n = 6 * deadstick::learn::BLOCK + 17;
        let rows: Vec<f32> = (0..n * d).map(|i| (i as f32 * 0.618).sin() * 3.0).collect();
        let all = pi.predict_rows(&rows).expect("batch");
        assert_eq!(all.len(), n * o);
        let alone: Vec<f32> = rows
            .chunks(d)
            .flat_map(|r| pi.predict_rows(r).expect("one"))
            .collect();
        let reversed: Vec<f32> = {
            let rev: Vec<f32> = rows.chunks(d).rev().flatten().copied().collect();
            let out = pi.predict_rows(&rev).expect("reversed");
            out.chunks(o).rev().flatten().copied().collect()
        };
        let one_thread = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("pool")
            .install(|| pi.predict_rows(&rows).expect("1 thread"));
        // What MBOP multiplies: the whole batch as one chunk of rows ending with a one.
        let chunk: Vec<f32> = rows
            .chunks(d)
            .flat_map(|r| r.iter().copied().chain([1.0]))
            .collect();
        let mut whole = Vec::new();
        pi.predict_aug_into(&chunk, &mut whole, &mut Default::default())
            .expect("chunk");
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let w = format!("{kind:?} {hidden:?}");
        assert_eq!(bits(&all), bits(&alone), "{w}: alone vs in a batch of {n}");
        assert_eq!(
            bits(&all),
            bits(&reversed),
            "{w}: another position in the batch"
        );
        assert_eq!(bits(&all), bits(&one_thread), "{w}: 1 thread vs the pool");
        assert_eq!(bits(&all), bits(&whole), "{w}: one chunk of {n} rows");
        assert!(all.iter().all(|v| v.is_finite()));
        let e = pi.predict_rows(&rows[..d + 1]).expect_err("a partial row");
        assert!(e.to_string().contains(&format!("not rows of {d}")), "{e}");
    }
}

/// A small dataset in `dir/ds`: `episodes` demonstrations from a light planner (200
/// iterations).
fn tiny_dataset(dir: &Path, episodes: u32) {
    let file = dir.join("tiny.ron");
    std::fs::write(&file, include_str!("fixtures/learn_tiny_mcts200.ron")).expect("write");
    engine_ok(
        std::process::Command::new(env!("CARGO_BIN_EXE_engine"))
            .args([
                "dataset",
                "--quiet",
                "--episodes",
                &episodes.to_string(),
                "--out",
            ])
            .arg(dir.join("ds"))
            .arg(&file),
    );
}

/// Runs an `engine` command; it must succeed (its error output is shown if not).
fn engine_ok(c: &mut std::process::Command) {
    let out = c.output().expect("engine runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn training_writes_the_same_model_on_one_thread_and_on_two() {
    // The products of the training step run on gemm's threads; at the default recipe's
    // sizes (2 × 256, batch 256) they are split between the threads.
    let data = tmp("train-threads");
    tiny_dataset(&data, 6);
    let run = |threads: &str| {
        let dir = data.join(format!("t{threads}"));
        std::fs::create_dir_all(&dir).expect("mkdir");
        std::fs::write(
            dir.join("train.ron"),
            "TrainConfig(dataset: \"../ds\", out: \"models\", models: [Policy, Dynamics], \
             net: NetConfig(hidden: [256, 256]), batch: 256, max_steps: 40, eval_every: 20)",
        )
        .expect("train.ron");
        engine_ok(
            std::process::Command::new(env!("CARGO_BIN_EXE_engine"))
                .current_dir(&dir)
                .args(["train", "train.ron", "--quiet"])
                .env("RAYON_NUM_THREADS", threads),
        );
        ["policy", "dynamics"].map(|k| {
            std::fs::read(dir.join(format!("models/{k}.safetensors"))).expect("model written")
        })
    };
    let (one, two) = (run("1"), run("2"));
    assert!(
        one[0] == two[0],
        "the policy differs between 1 and 2 threads"
    );
    assert!(
        one[1] == two[1],
        "the dynamics differ between 1 and 2 threads"
    );
}

#[test]
fn training_writes_models_and_curves_and_resumes_where_it_stopped() {
    let dir = tmp("train");
    tiny_dataset(&dir, 6);
    let mut cfg = TrainConfig::new("ds", "models");
    cfg.net = NetConfig {
        hidden: vec![16, 16],
        ensemble: 2,
    };
    cfg.max_steps = 60;
    cfg.eval_every = 10;
    cfg.batch = 64;
    cfg.patience = 100;
    cfg.models = vec![ModelKind::Policy];
    // Stop after the second evaluation, as an interrupted run would.
    let mut evals = 0;
    let first = deadstick::learn::train(&cfg, &dir, &mut |ev| match ev {
        TrainEvent::Eval { .. } => {
            evals += 1;
            evals < 2
        }
        _ => true,
    })
    .expect("first run");
    assert_eq!(first[0].1.step, 20);
    assert!(!first[0].1.done);
    let mut start = None;
    let second = deadstick::learn::train(&cfg, &dir, &mut |ev| {
        if let TrainEvent::Start { step, .. } = ev {
            start = Some(step);
        }
        true
    })
    .expect("resumed run");
    assert_eq!(start, Some(20), "resumes at the checkpoint");
    let st = &second[0].1;
    assert!(st.done && st.step == 60);
    let steps: Vec<u64> = st.history.iter().map(|h| h.0).collect();
    assert_eq!(
        steps,
        vec![10, 20, 30, 40, 50, 60],
        "no evaluation lost or repeated"
    );
    let models = dir.join("models");
    let csv = std::fs::read_to_string(models.join("losses.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 1 + 6);
    let png = image::open(models.join("losses.png")).expect("png");
    assert!(png.width() > 100 && png.height() > 100);
    let net =
        deadstick::learn::Net::load(&models, ModelKind::Policy).expect("trained policy loads");
    // Under the cosine the model is the last weights (Keep::Auto).
    assert_eq!(net.meta.step, 60);
    // The interrupted and resumed run wrote the bytes an uninterrupted one writes (AdamW's
    // moments are in the checkpoint).
    let mut straight = cfg.clone();
    straight.out = "straight".into();
    deadstick::learn::train(&straight, &dir, &mut |_| true).expect("uninterrupted run");
    // (The checkpoint's metadata names the `out` folder, so only the weights compare.)
    let a = std::fs::read(models.join("policy.safetensors")).expect("resumed");
    let b = std::fs::read(dir.join("straight/policy.safetensors")).expect("uninterrupted");
    assert!(
        a == b,
        "the resumed run's weights differ from the uninterrupted one's"
    );
    // A finished model is not trained again; another configuration in the folder is refused.
    let again = deadstick::learn::train(&cfg, &dir, &mut |_| true).expect("again");
    assert_eq!(again[0].1, *st);
    cfg.lr = 0.5;
    let e = deadstick::learn::train(&cfg, &dir, &mut |_| true).expect_err("other config");
    assert!(e.to_string().contains("another configuration"), "{e}");
    // A dataset of another observation version is refused, naming its metadata file.
    let md = dir.join("ds/deadstick/tiny-v0/data/metadata.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&md).expect("read")).expect("json");
    assert_eq!(v["observation_version"], 1, "datasets record their version");
    v["observation_version"] = serde_json::json!(4);
    std::fs::write(&md, v.to_string()).expect("write");
    let fresh = TrainConfig {
        out: "fresh".into(),
        ..straight
    };
    let e = deadstick::learn::train(&fresh, &dir, &mut |_| true).expect_err("other version");
    assert!(
        e.to_string().contains("metadata.json") && e.to_string().contains("observation version 4"),
        "{e}"
    );
    // Episodes of 9 values under metadata that says version 2 (80 values): refused, named.
    v["observation_version"] = serde_json::json!(2);
    std::fs::write(&md, v.to_string()).expect("write");
    let fresh2 = TrainConfig {
        out: "fresh2".into(),
        ..fresh
    };
    let e = deadstick::learn::train(&fresh2, &dir, &mut |_| true).expect_err("sizes differ");
    assert!(e.to_string().contains("size 9"), "{e}");
}

#[test]
fn the_kept_weights_are_the_last_or_the_best_as_configured() {
    use deadstick::learn::{Keep, LrSchedule};
    let dir = tmp("keep");
    tiny_dataset(&dir, 4);
    // A high constant rate on a tiny dataset: the validation loss is noisy, so the best
    // evaluation is rarely the last.
    let mut cfg = TrainConfig {
        net: NetConfig {
            hidden: vec![16],
            ensemble: 1,
        },
        max_steps: 200,
        eval_every: 10,
        batch: 16,
        lr: 0.05,
        models: vec![ModelKind::Policy],
        ..TrainConfig::new("ds", "best")
    };
    let mut distinct = 0;
    for (keep, schedule, out, last) in [
        (Keep::Best, LrSchedule::Cosine, "best", false),
        (Keep::Last, LrSchedule::Constant, "last", true),
        (Keep::Auto, LrSchedule::Constant, "auto_constant", false),
        (Keep::Auto, LrSchedule::Cosine, "auto_cosine", true),
    ] {
        cfg.keep = keep;
        cfg.lr_schedule = schedule;
        cfg.out = out.into();
        let st = deadstick::learn::train(&cfg, &dir, &mut |_| true).expect("trains");
        let st = &st[0].1;
        let net = deadstick::learn::Net::load(&dir.join(out), ModelKind::Policy).expect("loads");
        let want = if last { st.step } else { st.best_step };
        assert_eq!(
            net.meta.step, want,
            "{keep:?} {schedule:?}: {:?}",
            st.history
        );
        let val = st
            .history
            .iter()
            .find(|h| h.0 == want)
            .expect("evaluated")
            .2;
        assert_eq!(net.meta.val_loss, val, "{keep:?} {schedule:?}");
        distinct += (st.best_step != st.step) as u32;
    }
    assert!(
        distinct > 0,
        "some run's best weights are not its last: the test tells them apart"
    );
    // The default is not written into the configuration (older runs resume).
    let json = serde_json::to_value(TrainConfig::new("a", "b")).expect("json");
    assert!(json.get("keep").is_none(), "{json}");
}

/// A judge that scores each candidate by its training step from a table, so a test knows
/// which checkpoint must win; it records the steps it was shown.
struct ByStep {
    scores: std::collections::HashMap<u64, u64>,
    seen: Vec<u64>,
}

impl deadstick::learn::train::Judge for ByStep {
    fn judge(&mut self, dir: &Path) -> Result<(u64, u64), deadstick::learn::LearnError> {
        let net = deadstick::learn::Net::load(dir, ModelKind::Policy)?;
        self.seen.push(net.meta.step);
        Ok((self.scores[&net.meta.step], 50))
    }
}

#[test]
fn select_keeps_the_checkpoint_that_lands_most_and_resumes_its_choice() {
    use deadstick::learn::train::{Select, train_judged};
    let dir = tmp("select");
    tiny_dataset(&dir, 4);
    let cfg = TrainConfig {
        net: NetConfig {
            hidden: vec![16],
            ensemble: 1,
        },
        max_steps: 100,
        eval_every: 10,
        batch: 16,
        models: vec![ModelKind::Policy],
        select: Some(Select {
            scenario: "unused.ron".into(),
            from_step: 40,
            every: 20,
        }),
        ..TrainConfig::new("ds", "sel")
    };
    // Steps 60 and 80 tie for the most landings: the later one wins.
    let scores = std::collections::HashMap::from([(40, 30), (60, 41), (80, 41), (100, 12)]);
    let mut judge = ByStep {
        scores: scores.clone(),
        seen: vec![],
    };
    // Interrupted after the evaluation of step 60, as a killed run would be.
    let first = train_judged(
        &cfg,
        &dir,
        &mut |ev| !matches!(ev, TrainEvent::Eval { step: 60, .. }),
        Some(&mut judge),
    )
    .expect("first run");
    assert_eq!(first[0].1.step, 60);
    assert_eq!(judge.seen, vec![40, 60]);
    let mut judge = ByStep {
        scores,
        seen: vec![],
    };
    let mut best = vec![];
    let second = train_judged(
        &cfg,
        &dir,
        &mut |ev| {
            if let TrainEvent::Judged { step, best: b, .. } = ev {
                best.push((step, b));
            }
            true
        },
        Some(&mut judge),
    )
    .expect("resumed run");
    assert_eq!(judge.seen, vec![80, 100], "no checkpoint judged twice");
    assert_eq!(best, vec![(80, true), (100, false)]);
    let st = &second[0].1;
    assert_eq!(
        st.judged,
        vec![(40, 30, 50), (60, 41, 50), (80, 41, 50), (100, 12, 50)]
    );
    assert_eq!(st.selected(), Some((80, 41, 50)));
    let net = deadstick::learn::Net::load(&dir.join("sel"), ModelKind::Policy).expect("loads");
    assert_eq!(net.meta.step, 80, "the model is the chosen checkpoint");
    let val = st.history.iter().find(|h| h.0 == 80).expect("evaluated").2;
    assert_eq!(net.meta.val_loss, val);
    // Without a judge a `select` run is refused, not trained by another rule.
    let e = deadstick::learn::train(&cfg, &dir, &mut |_| true).unwrap_err();
    assert!(e.to_string().contains("select"), "{e}");
}

#[test]
fn engine_train_chooses_the_policy_by_its_landings_on_a_scenario() {
    let dir = tmp("select_cli");
    tiny_dataset(&dir, 4);
    // The first controller is not a BC one: the judge flies the first Bc controller's cells.
    let scenario = dir.join("judge.ron");
    std::fs::write(
        &scenario,
        r#"Scenario(
    name: "judge",
    seed: 5,
    maps: [MapSpec(name: "main", seed: 7)],
    goal: Poi,
    evaluation: Some(Evaluation(
        conditions: [Condition(name: "cube"), Condition(name: "low", start: Some(StartSpec(
            centre_tiles: (128.0, 128.0, 30.0), half_xy_tiles: (10.0, 10.0), depth_tiles: 10.0,
            heading_deg: Uniform(0.0, 360.0))))],
        controllers: [
            EvalController(name: "scripted", controller: Scripted(ScriptedConfig())),
            EvalController(name: "bc", controller: Bc(BcConfig(model: "models/default"))),
        ],
        seeds: 1,
        per_cell: 3,
    )),
    limits: Limits(dt_s: 1.0, max_steps: 1000, z_max_m: 1024.0),
)"#,
    )
    .expect("write");
    let train = dir.join("sel.train.ron");
    std::fs::write(
        &train,
        r#"TrainConfig(
    dataset: "ds",
    out: "sel",
    models: [Policy],
    net: NetConfig(hidden: [16]),
    batch: 16,
    max_steps: 40,
    eval_every: 10,
    select: Some(Select(scenario: "judge.ron", from_step: 20, every: 10)),
)"#,
    )
    .expect("write");
    let engine_train = || {
        std::process::Command::new(env!("CARGO_BIN_EXE_engine"))
            .args(["train", "--quiet"])
            .arg(&train)
            .output()
            .expect("engine runs")
    };
    let out = engine_train();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("on 6 starts of judge.ron"), "{text}");
    for step in [20, 30, 40] {
        assert!(text.contains(&format!("step {step}: ")), "{text}");
    }
    let state: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("sel/policy.state.json")).expect("state"),
    )
    .expect("json");
    let judged: Vec<(u64, u64, u64)> =
        serde_json::from_value(state["judged"].clone()).expect("judged");
    assert_eq!(judged.iter().map(|j| j.0).collect::<Vec<_>>(), [20, 30, 40]);
    assert!(judged.iter().all(|j| j.2 == 6 && j.1 <= 6), "{judged:?}");
    // The most landings; of a tie the later step (max_by_key returns the last maximum).
    let best = judged.iter().max_by_key(|j| j.1).expect("judged").0;
    let net = deadstick::learn::Net::load(&dir.join("sel"), ModelKind::Policy).expect("loads");
    assert_eq!(net.meta.step, best, "{judged:?}");
    assert!(
        text.contains(&format!("the model is step {best}'s weights")),
        "{text}"
    );
    // A scenario with no BC controller is refused, naming the file and the field.
    std::fs::write(
        &scenario,
        std::fs::read_to_string(&scenario)
            .expect("read")
            .replace(
                r#"Bc(BcConfig(model: "models/default"))"#,
                "Scripted(ScriptedConfig())",
            )
            .replace(r#"name: "bc""#, r#"name: "scripted2""#),
    )
    .expect("write");
    std::fs::remove_dir_all(dir.join("sel")).expect("clean");
    let out = engine_train();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("judge.ron") && err.contains("select.scenario") && err.contains("Bc"),
        "{err}"
    );
}

/// `scripts/fold_ensemble.py` (how models/dagger3x5 is made): the fold of two shipped
/// single-member v3 policies, whose standardisations differ, predicts the mean of their banks
/// on rows about their inputs' mean; a member of another observation version is refused,
/// naming its folder, and writes nothing.
#[test]
fn the_folded_ensemble_predicts_the_mean_of_its_members() {
    use deadstick::learn::Net;
    let t = tmp("fold");
    let py = std::env::var("DEADSTICK_PYTHON").unwrap_or_else(|_| "python3".into());
    let fold = |out: &Path, members: &[&str]| {
        std::process::Command::new(&py)
            .arg("scripts/fold_ensemble.py")
            .arg(out)
            .args(members)
            .output()
            .expect("python runs")
    };
    let out = t.join("fold");
    let r = fold(&out, &["models/dart3", "models/dagger3"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let load = |d: &Path| Net::load(d, ModelKind::Policy).expect("a policy loads");
    let (a, b, f) = (
        load(Path::new("models/dart3")),
        load(Path::new("models/dagger3")),
        load(&out),
    );
    assert_eq!(f.members(), 2);
    assert_eq!(f.in_dim(), a.in_dim());
    assert_ne!(
        a.meta.input.mean, b.meta.input.mean,
        "the members' standardisations differ"
    );
    let d = a.in_dim();
    let rows: Vec<f32> = (0..64 * d)
        .map(|i| {
            let j = i % d;
            a.meta.input.mean[j] + a.meta.input.std[j] * (i as f32 * 0.7137).sin()
        })
        .collect();
    let predict = |n: &Net| n.predict_rows(&rows).expect("predicts");
    let (pa, pb, pf) = (predict(&a), predict(&b), predict(&f));
    assert!(
        pa.iter().zip(&pb).any(|(x, y)| (x - y).abs() > 0.05),
        "the members disagree somewhere, so a fold that kept one would be seen"
    );
    for ((x, y), z) in pa.iter().zip(&pb).zip(&pf) {
        let mean = 0.5 * (x + y);
        assert!(
            (z - mean).abs() <= 1e-4 * (1.0 + mean.abs()),
            "{z} against the mean {mean}"
        );
    }
    let mixed = t.join("mixed");
    let r = fold(&mixed, &["models/dart3", "models/default"]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    assert!(
        err.contains("models/default") && err.contains("observation v1"),
        "{err}"
    );
    assert!(!mixed.join("policy.safetensors").exists());
}
