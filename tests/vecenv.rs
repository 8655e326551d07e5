//! The vector environment (`deadstick::vecenv`): the engine's own step driven from outside,
//! with Gymnasium's auto-reset, per-episode step limits and seeded starts.
mod common;

use deadstick::app::{RunOptions, run_scenario};
use deadstick::episode::Outcome;
use deadstick::observation::OBS_DIM;
use deadstick::scenario::{Scenario, spawn_start};
use deadstick::vecenv::{AutoReset, Buffers, EnvOptions, Reward, VecEnv};
use std::path::Path;

/// A group of aircraft circling at a constant 10° bank, plus a second group to pick by name.
const SCEN: &str = r#"Scenario(
    name: "env",
    seed: 3,
    maps: [MapSpec(name: "main", seed: 7)],
    goal: Poi,
    groups: [
        GroupSpec(name: "circle", count: 12, controller: Constant(10.0)),
        GroupSpec(name: "low", count: 2, controller: Constant(0.0),
            start: StartSpec(centre_tiles: (128.0, 128.0, 8.0), half_xy_tiles: (4.0, 4.0),
                depth_tiles: 2.0, heading_deg: Uniform(0.0, 360.0))),
    ],
    limits: Limits(dt_s: 1.0, max_steps: 400, z_max_m: 1024.0),
)"#;

fn scenario() -> Scenario {
    Scenario::from_str_named(SCEN, Path::new("env.ron")).expect("scenario")
}

/// Owned result buffers for `n` environments.
struct Out {
    obs: Vec<f32>,
    rew: Vec<f64>,
    term: Vec<bool>,
    trunc: Vec<bool>,
}

impl Out {
    fn new(n: usize) -> Self {
        Out {
            obs: vec![0.0; n * OBS_DIM],
            rew: vec![0.0; n],
            term: vec![false; n],
            trunc: vec![false; n],
        }
    }

    fn bufs(&mut self) -> Buffers<'_> {
        Buffers {
            obs: &mut self.obs,
            reward: &mut self.rew,
            terminated: &mut self.term,
            truncated: &mut self.trunc,
            image: None,
        }
    }
}

fn opts(autoreset: AutoReset, max_steps: Option<u64>) -> EnvOptions {
    EnvOptions {
        autoreset,
        max_steps,
        ..EnvOptions::default()
    }
}

#[test]
fn external_actions_fly_exactly_as_the_engines_own_controller() {
    // The same starts flown by `engine run` (Constant(10°) controller) and by the environment
    // with a constant 10° action end identically: one simulation, two drivers.
    let s = scenario();
    let report = run_scenario(&s, &RunOptions::single(16)).expect("run");
    let n = 12;
    let mut env = VecEnv::new(&s, n, 0, opts(AutoReset::Disabled, None)).expect("env");
    let tile_m = s.maps[0].terrain.tile_m;
    let starts: Vec<[f32; 4]> = (0..n as u32)
        .map(|i| {
            let st = spawn_start(&s, 0, i, tile_m);
            [st.pos.x, st.pos.y, st.pos.z, st.heading()]
        })
        .collect();
    let mut out = Out::new(n);
    env.reset(None, Some(&starts), None, out.bufs())
        .expect("reset");
    let actions = vec![10f32.to_radians(); n];
    let mut ended = vec![None; n];
    for _ in 0..s.limits.max_steps {
        env.step(&actions, out.bufs()).expect("step");
        for e in env.ends() {
            assert!(ended[e.env].is_none(), "env {} ended twice", e.env);
            ended[e.env] = Some(*e);
        }
        if ended.iter().all(Option::is_some) {
            break;
        }
    }
    let mut outcomes = std::collections::HashSet::new();
    for (i, e) in ended.iter().enumerate() {
        let e = e.expect("every episode ends");
        let r = &report.aircraft[i];
        assert_eq!((r.group.as_str(), r.index), ("circle", i as u32));
        assert_eq!(e.outcome, r.outcome_kind, "env {i}");
        assert_eq!(e.steps, r.steps, "env {i}");
        assert_eq!(e.success, r.success, "env {i}");
        assert!(
            (e.distance_to_goal - r.distance_to_goal).abs() < 1e-3,
            "env {i}"
        );
        outcomes.insert(r.outcome.clone());
    }
    assert!(!outcomes.is_empty());
}

#[test]
fn next_step_autoreset_and_the_per_episode_step_limit() {
    let s = scenario();
    let n = 3;
    let mut env = VecEnv::new(&s, n, 9, opts(AutoReset::NextStep, Some(5))).expect("env");
    let mut out = Out::new(n);
    env.reset(Some(&[Some(9)]), None, None, out.bufs())
        .expect("reset");
    let first = out.obs.clone();
    let a = vec![0.0f32; n];
    for t in 0..5 {
        env.step(&a, out.bufs()).expect("step");
        assert_eq!(out.term, vec![false; n]);
        assert_eq!(out.trunc, vec![t == 4; n], "step {t}");
    }
    assert!(
        env.ends()
            .iter()
            .all(|e| e.outcome == Outcome::TimedOut && e.steps == 5)
    );
    // The next step resets: reward 0, flags down, the observation is episode 1's start.
    env.step(&a, out.bufs()).expect("step");
    assert_eq!(out.trunc, vec![false; n]);
    assert_eq!(out.rew, vec![0.0; n]);
    assert_ne!(out.obs, first);
    let after_reset = out.obs.clone();
    // A seeded reset replays episode 0, then the stream goes on to episode 1 again.
    env.reset(Some(&[Some(9)]), None, None, out.bufs())
        .expect("reset");
    assert_eq!(out.obs, first);
    for _ in 0..6 {
        env.step(&a, out.bufs()).expect("step");
    }
    assert_eq!(out.obs, after_reset);
}

#[test]
fn same_step_autoreset_keeps_the_final_observation() {
    let s = scenario();
    let n = 2;
    let mut env = VecEnv::new(&s, n, 1, opts(AutoReset::SameStep, Some(3))).expect("env");
    let mut out = Out::new(n);
    env.reset(None, None, None, out.bufs()).expect("reset");
    let a = vec![0.0f32; n];
    let mut prev = out.obs.clone();
    for _ in 0..3 {
        prev.clone_from(&out.obs);
        env.step(&a, out.bufs()).expect("step");
    }
    assert_eq!(out.trunc, vec![true; n]);
    // The final observation is one step of straight flight on from the previous one; the
    // returned one is the new start.
    let fo = env.final_obs();
    for i in 0..n {
        let (p, f) = (&prev[i * OBS_DIM..], &fo[i * OBS_DIM..]);
        let moved = ((f[0] - p[0]).powi(2) + (f[1] - p[1]).powi(2)).sqrt();
        assert!((20.0..40.0).contains(&moved), "env {i} moved {moved} m");
        assert_ne!(
            &out.obs[i * OBS_DIM..(i + 1) * OBS_DIM],
            &fo[i * OBS_DIM..(i + 1) * OBS_DIM]
        );
    }
}

#[test]
fn results_do_not_depend_on_threads_or_on_other_environments() {
    let s = scenario();
    let run = |n: usize, threads: usize| -> Vec<(Vec<f32>, Vec<f64>, Vec<bool>)> {
        let mut env = VecEnv::new(
            &s,
            n,
            4,
            EnvOptions {
                threads,
                reward: Reward::Shaped { scale_m: 1000.0 },
                ..EnvOptions::default()
            },
        )
        .expect("env");
        let mut out = Out::new(n);
        env.reset(None, None, None, out.bufs()).expect("reset");
        (0..300)
            .map(|t| {
                let a: Vec<f32> = (0..n)
                    .map(|i| ((t * 7 + i * 13) % 11) as f32 * 0.05 - 0.25)
                    .collect();
                env.step(&a, out.bufs()).expect("step");
                (
                    out.obs[..2 * OBS_DIM].to_vec(),
                    out.rew[..2].to_vec(),
                    out.term[..2].to_vec(),
                )
            })
            .collect()
    };
    let one = run(2, 1);
    assert_eq!(one, run(2, 2));
    // Environments 0 and 1 fly the same episodes beside 40 others.
    assert_eq!(one, run(42, 1));
    assert!(
        one.iter().any(|(_, _, t)| t.iter().any(|&x| x)),
        "episodes end in the run"
    );
}

#[test]
fn group_choice_and_bad_input_are_clear() {
    let s = scenario();
    let low = VecEnv::new(
        &s,
        2,
        0,
        EnvOptions {
            group: Some("low".into()),
            ..EnvOptions::default()
        },
    )
    .expect("env");
    assert!(low.max_steps() == 400 && low.bank_limit() > 0.0);
    let err = |r: Result<VecEnv, deadstick::vecenv::EnvError>| match r {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    };
    let e = err(VecEnv::new(
        &s,
        2,
        0,
        EnvOptions {
            group: Some("x".into()),
            ..EnvOptions::default()
        },
    ));
    assert!(
        e.contains("no group `x`") && e.contains("circle, low"),
        "{e}"
    );
    let e = err(VecEnv::new(&s, 0, 0, EnvOptions::default()));
    assert!(e.contains("num_envs = 0"), "{e}");
    let e = err(VecEnv::new(
        &s,
        1,
        0,
        EnvOptions {
            camera: true,
            ..EnvOptions::default()
        },
    ));
    assert!(e.contains("no `camera`"), "{e}");
    // BestReachable on a map where no strip holds the roll is refused naming the map.
    assert_eq!(SCEN.matches("goal: Poi,").count(), 1);
    let water = Scenario::from_str_named(
        &SCEN
            .replace("goal: Poi,", "goal: BestReachable(),")
            .replace(
                "limits:",
                "landing: LandingSpec(sites: SiteOptions(roll_margin_m: 20000.0)),\n    limits:",
            ),
        Path::new("env.ron"),
    )
    .expect("scenario");
    let e = err(VecEnv::new(&water, 1, 0, EnvOptions::default()));
    assert!(
        e.contains("no admissible landing site") && e.contains("main"),
        "{e}"
    );
    let mut env = VecEnv::new(&s, 2, 0, EnvOptions::default()).expect("env");
    let mut out = Out::new(2);
    let e = env.step(&[0.0], out.bufs()).expect_err("short actions");
    assert!(e.to_string().contains("1 actions for 2"), "{e}");
    let e = env
        .step(&[0.0, f32::INFINITY], out.bufs())
        .expect_err("inf");
    assert!(e.to_string().contains("actions[1] is inf"), "{e}");
    let e = env
        .reset(
            None,
            Some(&[[0.0; 4], [100.0, 100.0, 2000.0, 0.0]]),
            None,
            out.bufs(),
        )
        .expect_err("bad start");
    assert!(e.to_string().contains("starts[0]"), "{e}");
    let mut short = Out::new(1);
    let e = env
        .step(&[0.0, 0.0], short.bufs())
        .expect_err("short buffers");
    assert!(e.to_string().contains("observation buffer"), "{e}");
}

#[test]
fn environments_that_cannot_fit_in_memory_are_refused_before_allocating() {
    // 4e9 environments of ~2 KB each: about 8 TB, refused with the estimate, no abort.
    let e = VecEnv::new(
        &scenario(),
        4_000_000_000,
        0,
        opts(AutoReset::NextStep, None),
    )
    .err()
    .expect("refused");
    let m = e.to_string();
    assert!(
        m.contains("num_envs = 4000000000") && m.contains("GB of memory"),
        "{m}"
    );
}

#[test]
fn best_reachable_goals_are_chosen_per_environment_at_every_start() {
    use deadstick::aircraft::dynamics::GliderState;
    use deadstick::observation::{ObsVersion, v2, v3};
    use deadstick::sites::{Rank, catalogue, choose_or_longest};
    use glam::Vec3;
    // Starts anywhere over the map, so the environments choose different sites.
    let text = SCEN
        .replace("goal: Poi,", "goal: BestReachable(rank: Weighted(200.0)),")
        .replace(
            "GroupSpec(name: \"circle\", count: 12, controller: Constant(10.0)),",
            "GroupSpec(name: \"circle\", count: 12, controller: Constant(10.0), \
             start: StartSpec(centre_tiles: (128.0, 128.0, 20.0), half_xy_tiles: (110.0, 110.0), \
             depth_tiles: 10.0, heading_deg: Uniform(0.0, 360.0))),",
        );
    let s = Scenario::from_str_named(&text, Path::new("env.ron")).expect("scenario");
    let n = 6;
    // The same environments twice: v3 sees the strip, v1 shows the absolute start state.
    let build = |observation| {
        let o = EnvOptions {
            observation,
            ..opts(AutoReset::NextStep, Some(5))
        };
        let env = VecEnv::new(&s, n, 11, o).expect("env");
        let mut out = Out::new(n);
        out.obs = vec![0.0; n * env.obs_dim()];
        (env, out)
    };
    let (mut e3, mut o3) = build(ObsVersion::V3);
    let (mut e1, mut o1) = build(ObsVersion::V1);
    e3.reset(None, None, None, o3.bufs()).expect("reset");
    e1.reset(None, None, None, o1.bufs()).expect("reset");
    let grid = deadstick::terrain::MapGrid::new(
        "main",
        7,
        &s.maps[0].terrain,
        deadstick::terrain::generate(&s.maps[0].terrain, 7),
    );
    let p = s.groups[0].aircraft.params();
    let cat = catalogue(&grid, &p, &s.landing.sites);
    let dim = e3.obs_dim();
    // Each environment's site is the engine's own choice from its start, and its v3
    // observation describes that very strip.
    let check = |e3: &VecEnv, e1: &VecEnv, o3: &Out, o1: &Out| -> Vec<[f32; 2]> {
        (0..n)
            .map(|i| {
                let r = &o1.obs[i * OBS_DIM..];
                let st = GliderState::new(Vec3::new(r[0], r[1], r[2]), r[3]);
                let (site, f) =
                    choose_or_longest(&cat, &st, &p, &s.landing.reach, Rank::Weighted(200.0))
                        .expect("a site");
                assert_eq!(e3.site(i), Some(site), "env {i}");
                assert_eq!(e1.site(i), Some(site), "env {i}");
                assert_eq!(e3.goal(i), site.aim().to_array(), "env {i}");
                let got = e3.feasibility(i).expect("feasibility");
                assert_eq!(got.goal_reachable, f.goal_reachable, "env {i}");
                let (a, b) = (got.margin_m.expect("margin"), f.margin_m.expect("margin"));
                assert!((a - b).abs() < 0.01, "env {i}: margin {a} against {b}");
                let ctx =
                    v2::Context::new(&grid, site.aim(), site.field, &p).with_strip(Some(site));
                let want = v3::observation(&ctx, r[0], r[1], r[2], r[3], 0.0);
                for (k, (x, y)) in o3.obs[i * dim..(i + 1) * dim].iter().zip(&want).enumerate() {
                    assert!((x - y).abs() < 1e-3, "env {i} entry {k}: {x} against {y}");
                }
                site.aim().to_array()
            })
            .collect()
    };
    let first = check(&e3, &e1, &o3, &o1);
    let distinct: std::collections::HashSet<[u32; 2]> =
        first.iter().map(|g| g.map(f32::to_bits)).collect();
    assert!(
        distinct.len() > 2,
        "{} distinct goals of {n}",
        distinct.len()
    );
    // Truncated after 5 steps, each environment starts again (next step) and chooses again.
    for _ in 0..6 {
        e3.step(&vec![0.0; n], o3.bufs()).expect("step");
        e1.step(&vec![0.0; n], o1.bufs()).expect("step");
    }
    let second = check(&e3, &e1, &o3, &o1);
    assert_ne!(first, second);
}

#[test]
fn a_fixed_goals_strip_follows_the_scenarios_catalogue_options() {
    use deadstick::observation::ObsVersion;
    // forest_oob's forest_b: every approach to the goal field that starts on the map crosses
    // trees, so its strip exists only with the catalogue's displaced thresholds (the default)
    // and not with `displace_m: 0`; the environment's v3 strip follows the scenario's choice.
    let map = common::FOREST_B;
    let text = |landing: &str| {
        format!(
            r#"Scenario(
    name: "env",
    seed: 3,
    maps: [{map}],
    goal: Poi,
    {landing}
    groups: [GroupSpec(name: "circle", count: 2, controller: Constant(10.0))],
    limits: Limits(dt_s: 1.0, max_steps: 400, z_max_m: 1024.0),
)"#
        )
    };
    let strip = |landing: &str| {
        let s = Scenario::from_str_named(&text(landing), Path::new("env.ron")).expect("scenario");
        let o = EnvOptions {
            observation: ObsVersion::V3,
            ..opts(AutoReset::NextStep, Some(5))
        };
        let env = VecEnv::new(&s, 2, 11, o).expect("env");
        let m = &s.maps[0];
        let grid = deadstick::terrain::MapGrid::new(
            &m.name,
            m.seed,
            &m.terrain,
            deadstick::terrain::generate(&m.terrain, m.seed),
        );
        let goal = deadstick::scenario::resolve_goal(&grid, &s.goal).expect("goal");
        let want = deadstick::sites::goal_site(
            &grid,
            goal.pos,
            goal.field,
            &s.groups[0].aircraft.params(),
            &s.landing.sites,
        );
        assert_eq!(env.site(0), want);
        assert_eq!(env.site(1), want);
        want
    };
    assert!(strip("").is_some(), "a displaced strip by default");
    assert_eq!(
        strip("landing: LandingSpec(sites: SiteOptions(displace_m: 0.0)),"),
        None,
        "no strip when the scenario keeps thresholds at the runs' ends"
    );
}
