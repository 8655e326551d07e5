//! The step schedule's structure: every pair of systems that touch the same data in
//! conflicting ways is ordered (bevy's ambiguity detection, as an error), no set membership is
//! redundant (hierarchy detection, as an error), and each plugin
//! registers its own components, so an app without a plugin has none of that plugin's parts.
use bevy_ecs::schedule::{LogLevel, ScheduleBuildSettings, Schedules};
use deadstick::aircraft::{AircraftId, AircraftSpawn, AircraftTable, Goal, spawn_aircraft};
use deadstick::app::DeadstickPlugins;
use deadstick::collision::Contact;
use deadstick::health::{DestroyedCrops, Health};
use deadstick::plugins::mcts::ReplayPlugin;
use deadstick::prelude::*;
use deadstick::sim::SimStatus;
use deadstick::terrain::spawn_map;

fn engine_app() -> App {
    let mut app = App::new();
    app.add_plugins((
        DeadstickPlugins {
            sim: SimConfig::default(),
        },
        ReplayPlugin,
    ));
    app.finish();
    app.cleanup();
    app
}

#[test]
fn the_step_schedule_has_no_ambiguous_system_pair_and_no_redundant_edge() {
    let mut app = engine_app();
    let world = app.world_mut();
    let result = world.resource_scope(|world, mut schedules: Mut<Schedules>| {
        let schedule = schedules.get_mut(SimSchedule).expect("the sim schedule");
        schedule.set_build_settings(ScheduleBuildSettings {
            ambiguity_detection: LogLevel::Error,
            hierarchy_detection: LogLevel::Error,
            ..Default::default()
        });
        let built = schedule.initialize(world).map(|_| ());
        built.map_err(|e| e.to_string(schedule.graph(), world))
    });
    let conflicts = result.err();
    assert_eq!(conflicts, None, "ambiguous systems in SimSchedule");
}

fn one_aircraft(app: &mut App) -> Entity {
    let grid = deadstick::bench_support::bench_map();
    let world = app.world_mut();
    spawn_map(world, MapId(0), grid, false);
    world
        .get_resource_or_init::<AircraftTable>()
        .0
        .push(GlideParams::default());
    spawn_aircraft(
        world,
        AircraftSpawn {
            state: GliderState::new(Vec3::new(1000.0, 1000.0, 500.0), 0.0),
            ty: AircraftType(0),
            map: MapId(0),
            goal: Goal {
                pos: Vec2::ZERO,
                field: 0,
            },
            id: AircraftId { group: 0, index: 0 },
            rng_seed: 1,
            surface: 0,
        },
        (),
    )
}

#[test]
fn each_plugin_attaches_its_own_components() {
    let mut full = engine_app();
    let e = one_aircraft(&mut full);
    let w = full.world();
    assert!(w.get::<Contact>(e).is_some(), "collision attaches Contact");
    assert_eq!(
        w.get::<Health>(e),
        Some(&Health::new(1)),
        "health attaches Health"
    );
    assert!(w.get::<DestroyedCrops>(e).is_some());
    assert_eq!(
        w.resource::<SimStatus>().active,
        1,
        "the episode hooks count it"
    );

    // Without the collision and health plugins their components are not there.
    let mut app = App::new();
    app.add_plugins(
        DeadstickPlugins {
            sim: SimConfig::default(),
        }
        .build()
        .disable::<deadstick::collision::CollisionPlugin>()
        .disable::<deadstick::health::HealthPlugin>(),
    );
    app.finish();
    app.cleanup();
    let e = one_aircraft(&mut app);
    let w = app.world();
    assert!(w.get::<Contact>(e).is_none());
    assert!(w.get::<Health>(e).is_none());
    assert!(w.get::<DestroyedCrops>(e).is_none());
}

#[test]
fn ending_and_despawning_a_trial_keep_the_counts() {
    let mut app = engine_app();
    let a = one_aircraft(&mut app);
    let b = one_aircraft(&mut app);
    assert_eq!(app.world().resource::<SimStatus>().active, 2);
    app.world_mut()
        .entity_mut(a)
        .remove::<deadstick::aircraft::Active>();
    let st = *app.world().resource::<SimStatus>();
    assert_eq!((st.active, st.ended), (1, 1));
    let ended = &app
        .world()
        .resource::<deadstick::episode::EndedThisStep>()
        .0;
    assert_eq!(ended, &vec![a]);
    app.world_mut().despawn(b);
    assert_eq!(app.world().resource::<SimStatus>().active, 0);
}
