//! The IS-MCTS planner: deterministic, inside f_constr, consistent with the kernel, and it
//! reaches a safe touchdown in the target field from the paper's start cube.
mod common;

use deadstick::aircraft::dynamics::fly;
use deadstick::plugins::mcts::{MctsConfig, PlanProblem, ScenarioProblem, plan, state_cost};
use deadstick::prelude::*;
use deadstick::scenario::{Scenario, spawn_start};
use rand::SeedableRng;

fn problem_parts() -> (Scenario, ScenarioProblem) {
    let s = Scenario::load("scenarios/default.ron").expect("default.ron");
    let sp = ScenarioProblem::new(&s, 0).expect("problem");
    (s, sp)
}

#[test]
fn plans_are_deterministic_feasible_and_follow_the_kernel() {
    let (s, sp) = problem_parts();
    let (grid, params) = (&sp.grid, sp.params);
    let cfg = MctsConfig {
        steps: 300,
        ..Default::default()
    };
    let start = spawn_start(&s, 0, 0, 16.0);
    let p = sp.from(start);
    let a = plan(&p, &cfg, &mut rand_pcg::Pcg64Mcg::seed_from_u64(9));
    let b = plan(&p, &cfg, &mut rand_pcg::Pcg64Mcg::seed_from_u64(9));
    let c = plan(&p, &cfg, &mut rand_pcg::Pcg64Mcg::seed_from_u64(10));
    assert_eq!(a, b);
    assert_ne!(a.banks, c.banks);
    assert_eq!(a.states.len(), a.banks.len() + 1);
    assert!(a.rollout_steps > 0 && a.rollout_steps <= 300 * 100 * 10);
    for (w, &bank) in a.states.windows(2).zip(&a.banks) {
        assert!(bank.abs() <= params.bank_limit + 1e-6);
        let (x, y, z, cx, sy) = fly(
            w[0].pos.x, w[0].pos.y, w[0].pos.z, w[0].dir.x, w[0].dir.y, bank, &params, 1.0,
        );
        assert_eq!(
            (x, y, z, cx, sy),
            (w[1].pos.x, w[1].pos.y, w[1].pos.z, w[1].dir.x, w[1].dir.y)
        );
        assert!(w[1].pos.z > 0.0 && w[1].pos.z < 1024.0 && grid.contains(w[1].pos.x, w[1].pos.y));
    }
}

#[test]
fn planning_reaches_the_target_field_from_most_paper_starts() {
    let (s, sp) = problem_parts();
    let cfg = MctsConfig::default();
    let n = 10;
    let ok = (0..n)
        .filter(|&i| {
            let start = spawn_start(&s, 0, i, 16.0);
            let p = sp.from(start);
            let r = plan(&p, &cfg, &mut rand_pcg::Pcg64Mcg::seed_from_u64(i as u64));
            r.predicted_in_field && r.cost < 100.0
        })
        .count();
    assert!(ok >= 8, "only {ok}/{n} plans end in the target field");
}

#[test]
fn the_mcts_controller_lands_in_the_field_in_the_full_simulation() {
    let text = std::fs::read_to_string("scenarios/default.ron").expect("default");
    let s = Scenario::from_str_named(&text, std::path::Path::new("default.ron")).expect("valid");
    let r = deadstick::app::run_scenario(&s, &deadstick::app::RunOptions::default()).expect("runs");
    let m = r
        .summary
        .iter()
        .find(|g| g.controller == "mcts")
        .expect("an mcts group in default.ron");
    assert!(m.n >= 20);
    assert!(m.success_rate >= 0.8, "MCTS success {}", m.success_rate);
}

#[test]
fn fast_exp_matches_std_exp() {
    use deadstick::plugins::mcts::fast_exp;
    let mut x = -80.0f32;
    while x <= 80.0 {
        let (a, b) = (fast_exp(x), x.exp());
        assert!(((a - b) / b).abs() < 1e-5, "exp({x}): {a} vs {b}");
        x += 0.37;
    }
}

#[test]
fn the_cost_sees_trees_under_the_final_glide_and_in_the_ground_roll() {
    // A 64 × 64 grass field of 16 m tiles with a north–south row of 20 m trees at tile
    // column 30 (480–496 m). Gliding east at 35 m/s, 3.85 m/s sink (9.1 m per metre of
    // height), a ground roll of 245 m.
    let trees: Vec<_> = (0..64)
        .map(|y| (30, y, ObstacleKind::ForestTree, 20.0))
        .collect();
    let grid = common::flat_map(64, TerrainKind::Grass, &trees);
    let params = GlideParams::default();
    let p = PlanProblem {
        start: GliderState::new(Vec3::new(100.0, 512.0, 100.0), 0.0),
        params: &params,
        grid: &grid,
        goal: Vec2::new(800.0, 520.0),
        field: 0,
        z_max: 1024.0,
        dt: 1.0,
    };
    let ratio = params.airspeed / params.sink_rate;
    // The state whose straight glide touches down at `x` m, from 30 m up.
    let at = |x: f32| {
        let z = 30.0;
        state_cost(&p, x - z * ratio, 520.0, z, 1.0, 0.0)
    };
    let (clear_cost, _, clear) = at(740.0); // the trees are 244 m back: 26.8 m up there
    assert!(
        clear,
        "a touchdown well past the trees, rolling out on grass, is a landing"
    );
    let (short_cost, _, short) = at(510.0); // the trees are 14–30 m back: 1.5–3.3 m up there
    assert!(
        !short,
        "a final glide through the treetops is not a landing"
    );
    let (_, _, rolls_into) = at(300.0); // touchdown before the trees, the roll runs into them
    assert!(!rolls_into, "a ground roll into the trees is not a landing");
    // Every clear stop in the field ranks before every other one, however far from the goal.
    assert!(clear_cost < short_cost);
    assert!(short_cost > grid.extent * std::f32::consts::SQRT_2);
}

#[test]
fn plans_predict_where_the_simulation_stops_in_a_crosswind() {
    // The plan's predicted stop is where its straight glide and ground roll end. Flown in the
    // kernel's full step (touchdown and roll included) with the plan's banks and wings level
    // after them, the aircraft must stop there, wind and all: a touchdown drawn along the
    // heading alone misses it by the crosswind times the time to the ground (hundreds of
    // metres from these heights at 8 m/s), and the planner then lands in the trees.
    let (s, mut sp) = problem_parts();
    sp.params.wind = Vec2::new(5.0, -6.0);
    let cfg = MctsConfig {
        steps: 300,
        ..Default::default()
    };
    for i in 0..6 {
        let start = spawn_start(&s, 0, i, 16.0);
        let p = sp.from(start);
        let r = plan(&p, &cfg, &mut rand_pcg::Pcg64Mcg::seed_from_u64(i as u64));
        let mut st = start;
        let mut k = 0;
        while st.phase != Phase::Stopped && k < 4000 {
            let bank = r.banks.get(k).copied().unwrap_or(0.0);
            st = deadstick::aircraft::dynamics::step(&st, bank, &sp.params, 1.0, sp.dt);
            k += 1;
        }
        assert_eq!(st.phase, Phase::Stopped, "start {i} never stopped");
        let end = r.states.last().expect("a plan has its start at least");
        let miss = st.pos.truncate().distance(r.predicted_stop);
        assert!(
            miss < 5.0,
            "start {i}: stopped {miss:.0} m from the predicted stop (plan ends {:.0} m up)",
            end.pos.z
        );
    }
}

#[test]
fn a_final_glide_that_clips_a_trees_tile_is_no_landing() {
    // A 15 m tree on one 16 m tile of a grass map, and final glides on a diagonal course
    // that pass it at every lateral offset, some through its middle and some across a corner
    // of its tile. The cost must call a glide clear exactly when the aircraft is nowhere
    // below the tree's top over its tile: the collision pass's rule, checked here by
    // sampling the glide every 5 cm. (Points a tile apart missed the corners.)
    let grid = common::flat_map(
        64,
        TerrainKind::Grass,
        &[(20, 20, ObstacleKind::ForestTree, 15.0)],
    );
    let params = GlideParams::default();
    let ratio = params.airspeed / params.sink_rate;
    let dir = Vec2::new(1.0, 1.0).normalize();
    let perp = Vec2::new(-dir.y, dir.x);
    let centre = Vec2::new(328.0, 328.0);
    let p = PlanProblem {
        start: GliderState::new(Vec3::new(100.0, 100.0, 100.0), 0.0),
        params: &params,
        grid: &grid,
        goal: centre + dir * 300.0,
        field: 0,
        z_max: 1024.0,
        dt: 1.0,
    };
    let below_a_treetop = |touchdown: Vec2| {
        (0..=3000).any(|k| {
            let s = k as f32 * 0.05;
            grid.obstacle_height_at(touchdown - dir * s) > s / ratio
        })
    };
    let (mut blocked, mut clear) = (0, 0);
    for along in [40.0f32, 70.0, 100.0] {
        for j in -64..=64 {
            let touchdown = centre + dir * along + perp * (j as f32 * 0.25);
            let z = 30.0;
            let from = touchdown - dir * (z * ratio);
            let (_, _, ok) = state_cost(&p, from.x, from.y, z, dir.x, dir.y);
            let hit = below_a_treetop(touchdown);
            assert_eq!(
                ok,
                !hit,
                "touchdown {along} m past the tree, {} m off its centre: cost says clear = {ok}",
                j as f32 * 0.25
            );
            if hit { blocked += 1 } else { clear += 1 }
        }
    }
    assert!(
        blocked > 30 && clear > 30,
        "{blocked} blocked, {clear} clear"
    );
}
