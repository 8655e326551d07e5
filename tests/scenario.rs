//! Scenario files: every shipped file runs, and bad input gets an error naming the file,
//! line, column and field.
use deadstick::app::{RunError, RunOptions, run_scenario};
use deadstick::scenario::{Scenario, ScenarioError};
use std::path::Path;

const GOOD: &str = r#"Scenario(
    name: "t",
    groups: [
        GroupSpec(
            name: "a",
            count: 4,
            controller: Constant(5.0),
            aircraft: AircraftSpec(
                bank_limit_deg: 30.0,
            ),
        ),
    ],
)
"#;

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::from_str_named(text, Path::new("test.ron"))
}

fn invalid(text: &str) -> (usize, usize, String, String) {
    match parse(text) {
        Err(ScenarioError::Invalid {
            line,
            col,
            field,
            message,
            ..
        }) => (line, col, field, message),
        other => panic!("expected an Invalid error, got {other:?}"),
    }
}

#[test]
fn a_good_scenario_parses() {
    let s = parse(GOOD).expect("valid");
    assert_eq!(s.groups[0].count, 4);
}

#[test]
fn bank_limit_of_90_degrees_is_refused_at_its_line() {
    let (line, col, field, msg) = invalid(&GOOD.replace("30.0", "90.0"));
    assert_eq!(field, "groups[0].aircraft.bank_limit_deg");
    assert_eq!((line, col), (9, 17));
    assert!(msg.contains("(0, 90)"), "{msg}");
    let text = parse(&GOOD.replace("30.0", "90.0"))
        .unwrap_err()
        .to_string();
    assert!(
        text.starts_with("test.ron:9:17: field `groups[0].aircraft.bank_limit_deg`"),
        "{text}"
    );
}

#[test]
fn negative_speed_is_refused() {
    let bad = GOOD.replace(
        "bank_limit_deg: 30.0,",
        "bank_limit_deg: 30.0,\n                airspeed_mps: -3.0,",
    );
    let (line, _, field, _) = invalid(&bad);
    assert_eq!(field, "groups[0].aircraft.airspeed_mps");
    assert_eq!(line, 10);
}

#[test]
fn a_start_outside_the_map_is_refused() {
    let bad = GOOD.replace(
        "controller: Constant(5.0),",
        "controller: Constant(5.0),\n            start: StartSpec(centre_tiles: (250.0, 128.0, 60.0)),",
    );
    let (line, _, field, msg) = invalid(&bad);
    assert_eq!(field, "groups[0].start.centre_tiles");
    assert_eq!(line, 8);
    assert!(msg.contains("not inside"), "{msg}");
}

#[test]
fn unknown_fields_are_rejected_with_their_name_and_place() {
    let bad = GOOD.replace("count: 4,", "count: 4,\n            colour: 3,");
    match parse(&bad) {
        Err(e @ ScenarioError::Parse { line, .. }) => {
            assert_eq!(line, 7);
            assert!(e.to_string().contains("colour"), "{e}");
            assert!(e.to_string().starts_with("test.ron:7:"), "{e}");
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn syntax_errors_name_the_place() {
    let bad = GOOD.replace("count: 4,", "count: 4,,");
    let e = parse(&bad).unwrap_err();
    assert!(matches!(e, ScenarioError::Parse { line: 6, .. }), "{e}");
}

#[test]
fn a_missing_file_names_the_file() {
    let e = Scenario::load("no/such/file.ron").unwrap_err();
    assert!(e.to_string().contains("no/such/file.ron"), "{e}");
}

#[test]
fn a_goal_in_water_is_refused_before_flying() {
    // Find a water tile of the default map, then aim at it.
    let s = parse(GOOD).expect("valid");
    let m = &s.maps[0];
    let data = deadstick::terrain::generate(&m.terrain, m.seed);
    let cell = data
        .kinds
        .iter()
        .position(|&k| k == deadstick::terrain::TerrainKind::Water as u8)
        .expect("the default map has water");
    let (x, y) = (cell as u32 % 256, cell as u32 / 256);
    let bad = GOOD.replace(
        "name: \"t\",",
        &format!("name: \"t\",\n    goal: Tile({x}, {y}),"),
    );
    let s = parse(&bad).expect("parses; water is found when the map is generated");
    let e = run_scenario(
        &s,
        &RunOptions {
            threads: 1,
            steps_per_update: 16,
            ..Default::default()
        },
    )
    .unwrap_err();
    match e {
        RunError::Scenario(ScenarioError::Invalid {
            line,
            field,
            message,
            ..
        }) => {
            assert_eq!(field, "goal");
            assert_eq!(line, 3);
            assert!(message.contains("water"), "{message}");
        }
        other => panic!("expected Invalid, got {other:?}"),
    }
}

#[test]
fn every_shipped_scenario_loads_and_flies() {
    let mut n = 0;
    for entry in std::fs::read_dir("scenarios").expect("scenarios/") {
        let path = entry.expect("entry").path();
        if path.extension().is_none_or(|e| e != "ron") {
            continue;
        }
        let mut s = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
        // Every map, goal and controller of the file flies, with a few aircraft per group
        // (the full files take minutes: their results are in the README).
        for g in &mut s.groups {
            g.count = g.count.min(3);
        }
        let r = run_scenario(
            &s,
            &RunOptions {
                threads: 2,
                steps_per_update: 32,
                ..Default::default()
            },
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let total: u32 = s.groups.iter().map(|g| g.count).sum();
        assert_eq!(r.aircraft.len(), total as usize, "{}", path.display());
        assert!(
            r.aircraft.iter().all(|a| a.steps > 0),
            "every aircraft ended: {}",
            path.display()
        );
        n += 1;
    }
    assert!(n >= 2, "default.ron and forest_oob.ron at least");
}

#[test]
fn scripted_lands_a_clear_majority_of_paper_starts_in_the_target_field() {
    let s = Scenario::load("scenarios/default.ron").expect("default.ron");
    let r = run_scenario(
        &s,
        &RunOptions {
            threads: 2,
            steps_per_update: 32,
            ..Default::default()
        },
    )
    .expect("runs");
    let scripted = r
        .summary
        .iter()
        .find(|g| g.controller == "scripted")
        .expect("scripted group");
    assert!(scripted.n >= 100);
    assert!(
        scripted.success_rate > 0.75,
        "scripted success {}",
        scripted.success_rate
    );
    let constant = r
        .summary
        .iter()
        .find(|g| g.controller.starts_with("constant"))
        .expect("constant group");
    assert!(constant.success_rate < scripted.success_rate);
}

#[test]
fn groups_with_the_same_start_distribution_fly_the_same_starts() {
    let s = Scenario::load("scenarios/default.ron").expect("default.ron");
    let r = run_scenario(
        &s,
        &RunOptions {
            threads: 1,
            steps_per_update: 32,
            ..Default::default()
        },
    )
    .expect("runs");
    let a: Vec<_> = r
        .aircraft
        .iter()
        .filter(|a| a.group == "scripted")
        .map(|a| a.start)
        .collect();
    let b: Vec<_> = r
        .aircraft
        .iter()
        .filter(|a| a.group == "constant")
        .map(|a| a.start)
        .collect();
    assert_eq!(a, b);
    // And they lie in the paper's cube.
    for p in a {
        assert!((1888.0..=2208.0).contains(&p[0]) && (1888.0..=2208.0).contains(&p[1]));
        assert!((864.0..=1024.0).contains(&p[2]));
    }
}

#[test]
fn the_readme_example_scenario_is_valid_and_matches_the_defaults() {
    let readme = std::fs::read_to_string("README.md").expect("README.md");
    let start = readme.find("```ron\n").expect("a ron block in README.md") + 7;
    let end = start + readme[start..].find("```").expect("closed block");
    let s = Scenario::from_str_named(&readme[start..end], Path::new("README.md"))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        s.maps[0].terrain,
        deadstick::terrain::TerrainParams::default()
    );
    assert_eq!(
        s.groups[0].aircraft,
        deadstick::scenario::AircraftSpec::default()
    );
    assert_eq!(s.limits, deadstick::scenario::Limits::default());
    match &s.groups[0].controller {
        deadstick::scenario::ControllerSpec::Scripted(c) => {
            assert_eq!(*c, deadstick::plugins::scripted::ScriptedConfig::default())
        }
        other => panic!("expected Scripted, got {other:?}"),
    }
}

/// `AnyPoint` goals lie on clear grass in the field drawn, spread over it (not only at its
/// square's centre, where `AnyField` puts them), and the same seed draws the same goals.
#[test]
fn any_point_goals_are_clear_grass_spread_over_their_field() {
    let text = r#"Scenario(
        name: "w",
        maps: [MapSpec(name: "m", seed: 7)],
        dataset: Some(Worlds(
            observation: 3,
            first_seed: 500,
            maps: 3,
            goals: [AnyPoint(min_side_tiles: 8)],
            start: AroundGoal(range_m: (300.0, 2000.0), height_m: (250.0, 800.0)),
        )),
        groups: [GroupSpec(name: "s", count: 1, controller: Scripted(ScriptedConfig()))],
    )"#;
    let s = parse(text).expect("parses");
    let w = s.dataset.as_ref().expect("a world distribution");
    let base = &s.maps[0].terrain;
    let maps: Vec<_> = (0..3).map(|k| w.make_map(base, k)).collect();
    let draw = |i: u64| {
        let mw = &maps[w.map_of(i) as usize];
        (w.draw(s.seed, i, mw, &s.groups[0], 0).expect("a world"), mw)
    };
    let (mut off_centre, n) = (0, 90);
    for i in 0..n {
        let (world, mw) = draw(i);
        let (g, field) = world.goal;
        let grid = &mw.grid;
        assert_eq!(
            grid.kind_at(g.x, g.y),
            deadstick::terrain::TerrainKind::Grass,
            "goal {i}"
        );
        assert_eq!(grid.field_at(g.x, g.y), field, "goal {i} is in its field");
        let cell = (g.y / grid.tile_m) as usize * grid.size as usize + (g.x / grid.tile_m) as usize;
        assert_eq!(grid.data.cell_obstacle[cell], u32::MAX, "goal {i} is clear");
        let centre = mw
            .fields
            .iter()
            .find(|f| f.1 == field)
            .expect("a field of the list")
            .0;
        if g.distance(centre) > 2.0 * grid.tile_m {
            off_centre += 1;
        }
        assert_eq!(draw(i).0.goal, world.goal, "the same draw again");
    }
    assert!(
        off_centre * 10 >= n * 8,
        "{off_centre} of {n} goals away from the centre"
    );
}
