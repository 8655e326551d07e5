//! Each collision, damage and termination rule in a real headless App.
mod common;
use common::*;
use deadstick::health::{DestroyedCrops, Health, SharedDestruction};
use deadstick::prelude::*;
use deadstick::scenario::ControllerSpec;

fn east(x: f32, y: f32, z: f32) -> GliderState {
    GliderState::new(Vec3::new(x, y, z), 0.0)
}

const LEVEL: ControllerSpec = ControllerSpec::constant(0.0);

#[test]
fn tree_below_its_height_is_a_crash() {
    let mut app = test_app(500);
    add_map(
        &mut app,
        flat_map(
            128,
            TerrainKind::Grass,
            &[(10, 12, ObstacleKind::ForestTree, 20.0)],
        ),
    );
    let a = add_aircraft(&mut app, east(100.0, 200.0, 10.0), LEVEL, 5, 0);
    step(&mut app, 20);
    let r = outcome(&app, a);
    assert_eq!(
        r.outcome,
        Outcome::Crashed(CrashCause::Tree),
        "even with 5 health"
    );
    assert_eq!(r.reward, 0.0);
    assert!(
        r.stop.x >= 160.0 && r.stop.x < 220.0,
        "crashed at the tree, x = {}",
        r.stop.x
    );
}

#[test]
fn flying_over_a_tree_above_its_height_is_fine_and_landing_ends_the_trial() {
    let mut app = test_app(500);
    add_map(
        &mut app,
        flat_map(
            128,
            TerrainKind::Grass,
            &[(10, 12, ObstacleKind::ForestTree, 20.0)],
        ),
    );
    let a = add_aircraft(&mut app, east(100.0, 200.0, 40.0), LEVEL, 1, 0);
    step(&mut app, 60);
    let r = outcome(&app, a);
    assert_eq!(r.outcome, Outcome::Landed);
    assert_eq!(r.reward, 1.0);
    // 40 m of height at 9.09:1, then a 245 m roll.
    let expect = 100.0 + 40.0 / 3.85 * 35.0 + 245.0;
    assert!(
        (r.stop.x - expect).abs() < 2.0,
        "stopped at {} (expected {expect})",
        r.stop.x
    );
}

#[test]
fn a_35_m_step_does_not_tunnel_through_a_tree_tile() {
    // The aircraft jumps from x = 150 to 185 within one step at 5 m: the tree tile (160–176 m)
    // lies strictly between the two end points.
    let mut app = test_app(50);
    add_map(
        &mut app,
        flat_map(
            64,
            TerrainKind::Grass,
            &[(10, 12, ObstacleKind::AppleTree, 6.0)],
        ),
    );
    let a = add_aircraft(&mut app, east(150.0, 200.0, 8.0), LEVEL, 1, 0);
    step(&mut app, 3);
    assert_eq!(outcome(&app, a).outcome, Outcome::Crashed(CrashCause::Tree));
}

#[test]
fn rocks_and_stumps_cost_one_health_point() {
    for kind in [ObstacleKind::Rock, ObstacleKind::Stump] {
        let mut app = test_app(500);
        add_map(
            &mut app,
            flat_map(64, TerrainKind::Grass, &[(12, 12, kind, 1.0)]),
        );
        // Touches down at ~109 m, rolls over the obstacle at 192–208 m.
        let tough = add_aircraft(&mut app, east(100.0, 200.0, 1.0), LEVEL, 2, 0);
        let frail = add_aircraft(&mut app, east(100.0, 200.0, 1.0), LEVEL, 1, 1);
        step(&mut app, 40);
        assert_eq!(outcome(&app, tough).outcome, Outcome::Landed, "{kind:?}");
        assert_eq!(
            app.world().get::<Health>(tough).expect("health").hp,
            1,
            "{kind:?}"
        );
        assert_eq!(
            outcome(&app, frail).outcome,
            Outcome::Crashed(CrashCause::Damage),
            "{kind:?}"
        );
    }
}

#[test]
fn crops_damage_and_are_destroyed_for_that_aircraft_only() {
    let mut app = test_app(500);
    add_map(
        &mut app,
        flat_map(64, TerrainKind::Crops, &[(12, 12, ObstacleKind::Crop, 1.2)]),
    );
    let a = add_aircraft(&mut app, east(100.0, 200.0, 1.0), LEVEL, 2, 0);
    let b = add_aircraft(&mut app, east(100.0, 200.0, 1.0), LEVEL, 2, 1);
    step(&mut app, 40);
    for e in [a, b] {
        assert_eq!(outcome(&app, e).outcome, Outcome::Landed);
        assert_eq!(
            app.world().get::<Health>(e).expect("health").hp,
            1,
            "each aircraft hits its own crop"
        );
        assert_eq!(
            app.world().get::<DestroyedCrops>(e).expect("crops").0,
            vec![0]
        );
    }
}

#[test]
fn shared_destruction_removes_a_crop_for_everyone() {
    let mut app = test_app(500);
    app.world_mut().init_resource::<SharedDestruction>();
    add_map(
        &mut app,
        flat_map(64, TerrainKind::Crops, &[(12, 12, ObstacleKind::Crop, 1.2)]),
    );
    let a = add_aircraft(&mut app, east(100.0, 200.0, 1.0), LEVEL, 1, 0);
    let b = add_aircraft(&mut app, east(100.0, 200.0, 1.0), LEVEL, 1, 1);
    step(&mut app, 40);
    let crashed = [a, b]
        .iter()
        .filter(|e| outcome(&app, **e).outcome == Outcome::Crashed(CrashCause::Damage))
        .count();
    assert_eq!(crashed, 1, "only the first aircraft finds the crop");
}

#[test]
fn touching_down_in_water_is_a_crash_but_flying_over_it_is_fine() {
    let size = 128u32;
    let mut data = flat_map(size, TerrainKind::Grass, &[]).into_data();
    for y in 0..size {
        for x in 0..40 {
            data.kinds[(y * size + x) as usize] = TerrainKind::Water as u8;
        }
    }
    let grid = MapGrid::new(
        "water",
        0,
        &deadstick::terrain::TerrainParams {
            size,
            ..Default::default()
        },
        data,
    );
    let mut app = test_app(500);
    add_map(&mut app, grid);
    let wet = add_aircraft(&mut app, east(100.0, 200.0, 5.0), LEVEL, 3, 0);
    // Over water from x = 100 until 640 m, touches down on grass after 40 m of height.
    let dry = add_aircraft(&mut app, east(100.0, 400.0, 70.0), LEVEL, 1, 1);
    step(&mut app, 60);
    assert_eq!(
        outcome(&app, wet).outcome,
        Outcome::Crashed(CrashCause::Water)
    );
    assert_eq!(outcome(&app, dry).outcome, Outcome::Landed);
}

#[test]
fn leaving_the_map_or_the_ceiling_is_out_of_bounds() {
    let mut app = test_app(500);
    add_map(&mut app, flat_map(64, TerrainKind::Grass, &[]));
    let west = add_aircraft(
        &mut app,
        GliderState::new(Vec3::new(50.0, 500.0, 500.0), std::f32::consts::PI),
        LEVEL,
        1,
        0,
    );
    let climber = add_aircraft_with(
        &mut app,
        east(500.0, 500.0, 1020.0),
        LEVEL,
        1,
        1,
        GlideParams {
            sink_rate: -5.0,
            ..Default::default()
        },
    );
    step(&mut app, 5);
    assert_eq!(outcome(&app, west).outcome, Outcome::OutOfBounds);
    assert_eq!(outcome(&app, west).steps, 2);
    assert_eq!(outcome(&app, climber).outcome, Outcome::OutOfBounds);
    assert_eq!(outcome(&app, climber).steps, 1);
}

#[test]
fn the_step_limit_times_out_and_ended_aircraft_stop_moving() {
    let mut app = test_app(5);
    add_map(&mut app, flat_map(128, TerrainKind::Grass, &[]));
    let a = add_aircraft(
        &mut app,
        GliderState::new(Vec3::new(1000.0, 1000.0, 800.0), 0.0),
        ControllerSpec::constant(20.0),
        1,
        0,
    );
    step(&mut app, 10);
    let r = outcome(&app, a);
    assert_eq!(r.outcome, Outcome::TimedOut);
    assert_eq!(r.steps, 5);
    let s = state_of(&mut app, a);
    assert_eq!(s.pos, r.stop, "no system moves an ended aircraft");
    assert!((800.0 - s.pos.z - 5.0 * 3.85).abs() < 1e-3);
}

/// The step check of the planner and the scripted look-ahead (`step_clear`) skips its tile
/// walk on three bounds, and each must imply the walk's verdict. On a generated map with
/// forests, orchards and crops, for 200 000 steps up to `top_reach_m` long from random points,
/// 0–30 m up and descending (a quarter of them within 2 mm of the tallest obstacle they
/// cross, where the bound's margin matters): no tile a step crosses holds an obstacle taller
/// than `obstacle_top_near` at its start, and `step_clear` gives the walk's verdict.
#[test]
fn the_step_checks_bounds_never_change_its_verdict() {
    use deadstick::collision::glide::{above_top, step_clear, step_walk_clear};
    use deadstick::collision::traverse_cells;
    use rand::{RngExt, SeedableRng};
    let t = deadstick::terrain::TerrainParams::default();
    let grid = MapGrid::new("m", 7, &t, deadstick::terrain::generate(&t, 7));
    let mut r = rand_pcg::Pcg64Mcg::seed_from_u64(3);
    let reach = grid.top_reach_m();
    let (mut by_top, mut blocked) = (0u32, 0u32);
    for i in 0..200_000 {
        let (x0, y0) = (
            r.random::<f32>() * grid.extent,
            r.random::<f32>() * grid.extent,
        );
        let (a, len) = (
            r.random::<f32>() * std::f32::consts::TAU,
            r.random::<f32>() * reach,
        );
        let (x, y) = (x0 + len * a.cos(), y0 + len * a.sin());
        let mut tallest = 0f32;
        traverse_cells(&grid, Vec2::new(x0, y0), Vec2::new(x, y), |c, _| {
            tallest = tallest.max(grid.cell_obstacle_height(c));
        });
        let top = grid.obstacle_top_near(x0, y0);
        assert!(
            tallest <= top,
            "({x0}, {y0}) → ({x}, {y}): {tallest} > {top}"
        );
        let z = if i % 4 == 0 {
            tallest + r.random::<f32>() * 2e-3
        } else {
            r.random::<f32>() * 30.0
        };
        let z0 = z + r.random::<f32>() * 4.0;
        let walk = step_walk_clear(&grid, x0, y0, z0, x, y, z);
        assert_eq!(
            step_clear(&grid, x0, y0, z0, x, y, z),
            walk,
            "({x0}, {y0}, {z0}) → ({x}, {y}, {z})"
        );
        by_top += above_top(z0, z, top) as u32;
        blocked += !walk as u32;
    }
    // The bound decides often, and the walk has obstacles to find.
    assert!(by_top > 20_000 && blocked > 2_000, "{by_top} {blocked}");
}
