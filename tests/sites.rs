//! Landing sites: the catalogue's strips are what it claims, reachability agrees with the
//! glide's physics and with the full simulation, `BestReachable` goals and feasibility reach
//! the results, sweeps expand into curves, and bad input is refused naming the field.
mod common;

use deadstick::aircraft::dynamics::{GlideParams, GliderState};
use deadstick::sites::{
    Rank, ReachOptions, Site, SiteCatalogue, SiteOptions, catalogue, choose, reach_site,
};
use deadstick::terrain::{MapGrid, TerrainKind, TerrainParams, generate};
use glam::{Vec2, Vec3};
use std::path::{Path, PathBuf};
use std::process::Command;

fn engine() -> Command {
    Command::new(env!("CARGO_BIN_EXE_engine"))
}

fn tmp(name: &str) -> common::Scratch {
    common::scratch("sites", name, true)
}

fn map(seed: u64) -> MapGrid {
    let t = TerrainParams {
        tile_entities: false,
        ..Default::default()
    };
    MapGrid::new("main", seed, &t, generate(&t, seed))
}

#[test]
fn every_strip_lies_on_clear_admissible_ground_and_holds_the_roll() {
    let p = GlideParams::default();
    let o = SiteOptions::default();
    for seed in [7u64, 5005, 8008] {
        let grid = map(seed);
        let cat = catalogue(&grid, &p, &o);
        assert!(
            cat.sites.len() > 20,
            "seed {seed}: {} sites",
            cat.sites.len()
        );
        assert_eq!(cat, catalogue(&grid, &p, &o), "deterministic");
        for s in &cat.sites {
            assert!(s.length_m >= p.roll_distance() + o.roll_margin_m, "{s:?}");
            assert!((0.0..=1.0).contains(&s.quality), "{s:?}");
            assert_eq!(s.kind, TerrainKind::Grass);
            let (a, u) = (s.threshold(), s.dir());
            let mut d = 0.0;
            while d <= s.length_m {
                // The centreline and both sides, `width_m` apart.
                for off in [-0.5, 0.0, 0.5] {
                    let q = a + u * d + u.perp() * (off * o.width_m);
                    let c = grid.cell(q.x, q.y).expect("strip on the map");
                    let at = format!("{s:?} at {d} m, {} m aside", off * o.width_m);
                    assert_eq!(grid.data.kinds[c], TerrainKind::Grass as u8, "{at}");
                    assert_eq!(grid.data.fields[c], s.field, "{at}");
                    assert!(grid.obstacle_in(c).is_none(), "{at}");
                }
                d += 2.0;
            }
            // Nothing above the still-air glide line under the approach.
            let mut x = 8.0;
            while x < o.approach_m {
                let q = a - u * x;
                let h = grid.obstacle_height_at(q);
                assert!(
                    h + o.clearance_m <= x / p.glide_ratio() || h == 0.0,
                    "{s:?} at -{x}"
                );
                x += 8.0;
            }
        }
    }
    // Beaches admitted: more sites, some of them sand. This map's beaches are a tile or two
    // wide, too narrow for a 16 m strip, so these strips are lines (`width_m: 0`).
    let grid = map(5005);
    let both = SiteOptions {
        surfaces: vec![TerrainKind::Grass, TerrainKind::Sand],
        width_m: 0.0,
        ..Default::default()
    };
    let cat = catalogue(&grid, &p, &both);
    assert!(cat.sites.iter().any(|s| s.kind == TerrainKind::Sand));
    // The wider the strip, the fewer and shorter the strips.
    let narrow = catalogue(
        &grid,
        &p,
        &SiteOptions {
            width_m: 0.0,
            ..Default::default()
        },
    );
    let wide = catalogue(&grid, &p, &o);
    assert!(wide.sites.len() <= narrow.sites.len());
    let total = |c: &SiteCatalogue| c.sites.iter().map(|s| s.length_m).sum::<f32>();
    assert!(
        total(&wide) < total(&narrow),
        "{} vs {}",
        total(&wide),
        total(&narrow)
    );
}

#[test]
fn trees_before_a_field_displace_its_threshold_instead_of_dropping_its_strips() {
    // forest_oob's forest_b: the goal field lies by the map's northern edge, so every approach
    // from the north starts off the map, and every one from the south crosses the trees at
    // the field's edge 30-110 m before the run, 16-25 m tall, above the glide line.
    let spec: deadstick::scenario::MapSpec = ron::from_str(common::FOREST_B).expect("forest_b");
    let t = TerrainParams {
        tile_entities: false,
        ..spec.terrain
    };
    let grid = MapGrid::new(&spec.name, spec.seed, &t, generate(&t, spec.seed));
    let goal =
        deadstick::scenario::resolve_goal(&grid, &deadstick::scenario::GoalSpec::Poi).unwrap();
    let p = GlideParams::default();
    let o = SiteOptions::default();
    let fixed = SiteOptions {
        displace_m: 0.0,
        ..Default::default()
    };
    let site = |o: &SiteOptions| deadstick::sites::goal_site(&grid, goal.pos, goal.field, &p, o);
    assert_eq!(
        site(&fixed),
        None,
        "no strip with the threshold at the run's end"
    );
    let st = site(&o).expect("a strip with a displaced threshold");
    let (a, u) = (st.threshold(), st.dir());
    assert!(st.length_m >= p.roll_distance() + o.roll_margin_m, "{st:?}");
    // The same course's strip with no approach check (`approach_m: 0`) starts at the run's
    // end margin: the displaced one starts d metres further on and is d metres shorter.
    let course = |o: &SiteOptions| {
        deadstick::sites::goal_strips(&grid, goal.pos, goal.field, &p, o)
            .into_iter()
            .find(|s| s.course == st.course)
    };
    let open = course(&SiteOptions {
        approach_m: 0.0,
        ..Default::default()
    })
    .expect("the run itself holds the roll");
    let d = (a - open.threshold()).dot(u);
    assert!(d > 20.0, "{st:?}: displaced by {d} m");
    assert!(
        (open.threshold() + u * d - a).length() < 0.01,
        "{st:?} {open:?}"
    );
    assert!(
        (open.length_m - d - st.length_m).abs() < 0.01,
        "{st:?} {open:?}"
    );
    // A cap a metre short of that displacement drops the strip of this course; the cap itself
    // keeps it.
    let capped = |m: f32| {
        course(&SiteOptions {
            displace_m: m,
            ..Default::default()
        })
    };
    assert_eq!(capped(d - 1.0), None);
    assert_eq!(capped(d + 0.01), Some(st));
    // The catalogue samples the approach every half tile, so between two samples the glide
    // line may pass up to half a tile's worth of sink closer than the clearance.
    let slack = 0.5 * grid.tile_m / p.glide_ratio();
    let mut x = 4.0;
    let mut tallest = 0.0f32;
    while x < o.approach_m {
        let h = grid.obstacle_height_at(a - u * x);
        tallest = tallest.max(h);
        assert!(
            h == 0.0 || h + o.clearance_m <= x / p.glide_ratio() + slack,
            "{st:?}: {h} m at -{x} m"
        );
        x += 4.0;
    }
    assert!(
        tallest > 10.0,
        "the approach passes over trees ({tallest} m)"
    );
    // Displacement only adds strips: every strip of the catalogue without it is in the one
    // with it, unchanged, and the map gains some.
    let (with, without) = (catalogue(&grid, &p, &o), catalogue(&grid, &p, &fixed));
    assert!(without.sites.iter().all(|s| with.sites.contains(s)));
    assert!(
        with.sites.len() > without.sites.len(),
        "{} against {}",
        with.sites.len(),
        without.sites.len()
    );
}

/// A strip at the origin along +x, long enough for any roll here.
fn strip() -> Site {
    Site {
        field: 0,
        kind: TerrainKind::Grass,
        touchdown: [2000.0, 2000.0],
        course: [1.0, 0.0],
        length_m: 600.0,
        half_width_m: 100.0,
        final_room_m: 1500.0,
        quality: 1.0,
    }
}

#[test]
fn a_straight_in_glide_needs_the_sink_over_the_ground_speed() {
    let o = ReachOptions::default();
    let site = strip();
    for wind in [0.0f32, -8.0, 6.0] {
        let p = GlideParams {
            wind: Vec2::new(wind, 0.0),
            ..Default::default()
        };
        // 3 km before the threshold on the centreline, heading along the course.
        let d = 3000.0;
        let need = p.sink_rate * d / (p.airspeed + wind);
        for (z, reachable) in [
            (need + o.margin_m + 5.0, true),
            (need + o.margin_m - 5.0, false),
        ] {
            let s = GliderState::new(Vec3::new(2000.0 - d, 2000.0, z), 0.0);
            let r = reach_site(&s, &site, &p, 1.0, &o, None).expect("the strip holds the roll");
            assert!(
                (r.margin_m - (z - need)).abs() < 1.0,
                "wind {wind}: margin {} against {}",
                r.margin_m,
                z - need
            );
            assert_eq!(r.reachable, reachable, "wind {wind}, z {z}: {r:?}");
        }
    }
    // A turn costs height: the same distance behind the strip, facing away, needs more.
    let p = GlideParams::default();
    let ahead = GliderState::new(Vec3::new(-1000.0, 2000.0, 600.0), 0.0);
    let away = GliderState::new(Vec3::new(-1000.0, 2000.0, 600.0), std::f32::consts::PI);
    let (a, b) = (
        reach_site(&ahead, &site, &p, 1.0, &o, None).expect("a"),
        reach_site(&away, &site, &p, 1.0, &o, None).expect("b"),
    );
    let half_turn = p.sink_rate * std::f32::consts::PI * p.min_turn_radius() / p.airspeed;
    assert!(a.margin_m - b.margin_m > 0.8 * half_turn, "{a:?} {b:?}");
    // Too high to lose: 300 m before the threshold at 200 m.
    let high = GliderState::new(Vec3::new(1700.0, 2000.0, 200.0), 0.0);
    let r = reach_site(&high, &site, &p, 1.0, &o, None).expect("r");
    assert!(r.too_high && !r.reachable, "{r:?}");
    // A tailwind's roll that the strip cannot hold.
    let short = Site {
        length_m: 260.0,
        ..strip()
    };
    let tail = GlideParams {
        wind: Vec2::new(8.0, 0.0),
        ..Default::default()
    };
    assert!(reach_site(&ahead, &short, &tail, 1.0, &o, None).is_none());
}

#[test]
fn paths_off_the_map_and_excess_height_no_weave_can_lose_are_out_of_reach() {
    let o = ReachOptions::default();
    let site = strip();
    let p = GlideParams::default();
    let extent = 4096.0;
    // Heading for the edge 200 m away: every way round (a turn of the full-bank radius)
    // crosses it, so the site is out of reach on this map and within reach without one.
    let out = GliderState::new(Vec3::new(extent - 200.0, 2000.0, 1000.0), 0.0);
    let open = reach_site(&out, &site, &p, 1.0, &o, None).expect("open");
    let edged = reach_site(&out, &site, &p, 1.0, &o, Some(extent)).expect("edged");
    assert!(open.reachable && !open.off_map, "{open:?}");
    assert!(edged.off_map && !edged.reachable, "{edged:?}");
    // Far from the edge the map changes nothing.
    let mid = GliderState::new(Vec3::new(600.0, 2600.0, 400.0), -0.5);
    assert_eq!(
        reach_site(&mid, &site, &p, 1.0, &o, None),
        reach_site(&mid, &site, &p, 1.0, &o, Some(extent))
    );
    // 500 m before the threshold and 490 m beside the centreline, crossing it at right
    // angles, about 100 m too high: too little room to weave it away, too little excess
    // for an orbit, and every longer final loops round at a cost of more than it has.
    let at = |z: f32| GliderState::new(Vec3::new(1500.0, 2490.0, z), -std::f32::consts::FRAC_PI_2);
    let probe = reach_site(&at(400.0), &site, &p, 1.0, &o, None).expect("probe");
    let z = 400.0 - (probe.margin_m - (o.margin_m + 100.0));
    let r = reach_site(&at(z), &site, &p, 1.0, &o, None).expect("r");
    assert!((r.margin_m - o.margin_m - 100.0).abs() < 1.0, "{r:?}");
    assert!(r.too_high && !r.reachable, "{r:?}");
    // S-turns that could lengthen the way by twice the straight line would take it.
    let weaving = ReachOptions {
        weave_gain: 2.0,
        ..o
    };
    let w = reach_site(&at(z), &site, &p, 1.0, &weaving, None).expect("w");
    assert!(w.reachable && !w.too_high, "{w:?}");
}

#[test]
fn best_reachable_prefers_a_site_it_can_reach_with_bank_to_spare() {
    let o = ReachOptions::default();
    let p = GlideParams::default();
    // Heading +x over a strip that lands along -x: reaching it takes a turn right round.
    let behind = Site {
        course: [-1.0, 0.0],
        ..strip()
    };
    let at = |z: f32| GliderState::new(Vec3::new(1200.0, 2000.0, z), 0.0);
    let probe = reach_site(&at(600.0), &behind, &p, 1.0, &o, Some(4096.0)).expect("probe");
    // 4 m above the margin at the full-bank radius.
    let z = 600.0 - (probe.margin_m - (o.margin_m + 4.0));
    let wide = ReachOptions {
        radius_factor: o.prefer_radius_factor,
        ..o
    };
    let tight = reach_site(&at(z), &behind, &p, 1.0, &o, Some(4096.0)).expect("tight");
    let at_wide = reach_site(&at(z), &behind, &p, 1.0, &wide, Some(4096.0)).expect("wide");
    assert!(
        tight.reachable && !at_wide.reachable,
        "{tight:?} {at_wide:?}"
    );
    // A worse strip straight ahead, 30 m to spare.
    let d = (z - o.margin_m - 30.0) * p.airspeed / p.sink_rate;
    let ahead = Site {
        touchdown: [1200.0 + d, 2000.0],
        quality: 0.8,
        ..strip()
    };
    for opts in [o, wide] {
        let r = reach_site(&at(z), &ahead, &p, 1.0, &opts, Some(4096.0)).expect("ahead");
        assert!(r.reachable, "{r:?}");
    }
    let cat = SiteCatalogue {
        sites: vec![behind, ahead],
        extent_m: 4096.0,
    };
    // The better strip only when no preference is set; feasibility is the same either way.
    let (site, _, f) = choose(&cat, &at(z), &p, &o, Rank::Quality).expect("choice");
    assert_eq!(site, ahead);
    assert!(f.goal_reachable && f.any_reachable, "{f:?}");
    assert!((f.regret.expect("regret") - 0.2).abs() < 1e-6, "{f:?}");
    let plain = ReachOptions {
        prefer_radius_factor: o.radius_factor,
        ..o
    };
    let (site, _, f) = choose(&cat, &at(z), &p, &plain, Rank::Quality).expect("choice");
    assert_eq!(site, behind);
    assert!(f.goal_reachable && f.regret == Some(0.0), "{f:?}");
    // With nothing reachable at the preferred radius, the rank alone chooses.
    let alone = SiteCatalogue {
        sites: vec![behind],
        extent_m: 4096.0,
    };
    let (site, _, f) = choose(&alone, &at(z), &p, &o, Rank::Quality).expect("choice");
    assert_eq!(site, behind);
    assert!(f.goal_reachable, "{f:?}");
}

fn write(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("s.ron");
    std::fs::write(&p, text).expect("write scenario");
    p
}

fn run(file: &Path, out: &Path) -> std::process::Output {
    engine()
        .args(["run", "--quiet", "--out"])
        .arg(out)
        .arg(file)
        .output()
        .expect("engine runs")
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).expect("read")).expect("json")
}

/// Runs the scenario `text` in a fresh folder named `name`: its `results.json` and run folder.
/// Runs `text`; its results, its run folder and the scratch folder that holds it (kept alive
/// by the caller while it reads the folder).
fn run_ok(name: &str, text: &str) -> (serde_json::Value, PathBuf, common::Scratch) {
    let dir = tmp(name);
    let file = write(&dir, text);
    let out_dir = dir.join("run");
    let out = run(&file, &out_dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    (json(&out_dir.join("results.json")), out_dir, dir)
}

const ANYWHERE: &str = r#"Scenario(
    name: "anywhere_test",
    seed: 3,
    goal: BestReachable(rank: Weighted(200.0)),
    evaluation: Some(Evaluation(
        conditions: [
            Condition(
                name: "anywhere",
                start: Some(StartSpec(
                    centre_tiles: (128.0, 128.0, 30.0),
                    half_xy_tiles: (118.0, 118.0),
                    depth_tiles: 26.0,
                    heading_deg: Uniform(0.0, 360.0),
                )),
            ),
        ],
        sweeps: [
            Sweep(
                name: "height",
                field: StartHeightM,
                values: [120.0, 250.0, 480.0],
                base: Some(Condition(
                    name: "",
                    start: Some(StartSpec(
                        centre_tiles: (128.0, 128.0, 30.0),
                        half_xy_tiles: (118.0, 118.0),
                        depth_tiles: 3.0,
                        heading_deg: Uniform(0.0, 360.0),
                    )),
                )),
            ),
        ],
        controllers: [
            EvalController(name: "mcts", controller: Mcts(MctsConfig())),
        ],
        seeds: 1,
        per_cell: 100,
    )),
)"#;

#[test]
fn best_reachable_goals_record_their_site_and_feasibility_and_agree_with_the_simulation() {
    let (r, out_dir, _dir) = run_ok("anywhere", ANYWHERE);
    let aircraft = r["aircraft"].as_array().expect("aircraft");
    let anywhere: Vec<_> = aircraft
        .iter()
        .filter(|a| {
            a["group"]
                .as_str()
                .is_some_and(|g| g.starts_with("anywhere/"))
        })
        .collect();
    assert_eq!(anywhere.len(), 100);
    let (mut feasible, mut fp, mut infeasible, mut fneg) = (0, 0, 0, 0);
    for a in &anywhere {
        let site = &a["site"];
        let f = &a["feasibility"];
        assert!(site["length_m"].as_f64().expect("site") > 0.0, "{a}");
        // The goal is the chosen strip's middle.
        let (t, c, l) = (
            &site["touchdown"],
            &site["course"],
            site["length_m"].as_f64().unwrap(),
        );
        let mid = [
            t[0].as_f64().unwrap() + c[0].as_f64().unwrap() * l / 2.0,
            t[1].as_f64().unwrap() + c[1].as_f64().unwrap() * l / 2.0,
        ];
        assert!((a["goal"][0].as_f64().unwrap() - mid[0]).abs() < 0.1, "{a}");
        assert!((a["goal"][1].as_f64().unwrap() - mid[1]).abs() < 0.1, "{a}");
        let ok = f["goal_reachable"].as_bool().expect("feasibility");
        let success = a["success"].as_bool().expect("success");
        if ok {
            feasible += 1;
            fp += !success as usize;
        } else {
            infeasible += 1;
            fneg += success as usize;
            assert!(
                !f["any_reachable"].as_bool().unwrap(),
                "chose an unreachable site: {a}"
            );
        }
    }
    // Starts up to 480 m over a 4 km map: most are feasible, some are not.
    assert!(
        feasible > 60 && infeasible > 3,
        "{feasible} feasible, {infeasible} not"
    );
    // Called reachable: the planner gets there; called unreachable: it mostly does not
    // (it may land elsewhere in the field than on a strip).
    assert!(
        (fp as f64) / (feasible as f64) < 0.2,
        "{fp} of {feasible} feasible starts failed"
    );
    assert!(
        (fneg as f64) / (infeasible as f64) < 0.5,
        "{fneg} of {infeasible} infeasible starts succeeded"
    );
    // The report: success among feasible trials, and a curve per sweep.
    let row = r["evaluation"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["condition"] == "anywhere")
        .expect("row");
    assert_eq!(row["feasible"].as_u64().unwrap() as usize, feasible);
    let rate_f = row["rate_feasible"].as_f64().expect("rate among feasible");
    assert!((rate_f - (feasible - fp) as f64 / feasible as f64).abs() < 1e-9);
    let curves = r["curves"].as_array().expect("curves");
    assert_eq!(curves.len(), 1);
    let pts = curves[0]["points"].as_array().unwrap();
    let xs: Vec<f64> = pts.iter().map(|p| p["value"].as_f64().unwrap()).collect();
    assert_eq!(xs.len(), 3);
    for (x, want) in xs.iter().zip([120.0, 250.0, 480.0]) {
        assert!((x - want).abs() < 1e-6, "{xs:?}");
    }
    assert!(out_dir.join("sweep_height.png").is_file());
    // Low starts are the least often feasible. Higher is not always more: heading out of
    // the map near its edge, height does not help, and some starts close to every site
    // are too high to lose.
    let feas: Vec<u64> = pts
        .iter()
        .map(|p| p["feasible"].as_u64().unwrap())
        .collect();
    assert!(feas[0] < feas[1].min(feas[2]), "{feas:?}");
}

/// Aircraft holding their heading (a constant zero bank) over the paper's map, 420 m up, with
/// `BestReachable` goals re-chosen every `recheck` seconds.
fn straight_on(recheck: f32) -> serde_json::Value {
    let text = format!(
        r#"Scenario(
    name: "rechoose",
    seed: 11,
    goal: BestReachable(recheck_s: {recheck:.1}),
    groups: [
        GroupSpec(
            name: "straight",
            count: 40,
            controller: Constant(0.0),
            start: StartSpec(
                centre_tiles: (128.0, 128.0, 26.25),
                half_xy_tiles: (90.0, 90.0),
                depth_tiles: 0.0,
                heading_deg: Uniform(0.0, 360.0),
            ),
        ),
        GroupSpec(
            name: "scripted",
            count: 40,
            controller: Scripted(ScriptedConfig()),
            start: StartSpec(
                centre_tiles: (128.0, 128.0, 26.25),
                half_xy_tiles: (90.0, 90.0),
                depth_tiles: 0.0,
                heading_deg: Uniform(0.0, 360.0),
            ),
        ),
    ],
)"#
    );
    run_ok(&format!("rechoose_{recheck}"), &text).0
}

#[test]
fn sites_are_chosen_again_in_flight_when_they_fall_out_of_reach() {
    let off = straight_on(0.0);
    let on = straight_on(10.0);
    let (off, on) = (
        off["aircraft"].as_array().expect("aircraft"),
        on["aircraft"].as_array().expect("aircraft"),
    );
    assert_eq!(off.len(), 80);
    assert_eq!(on.len(), 80);
    // Without re-choosing nothing changes site.
    assert!(
        off.iter().all(|a| a.get("site_changes").is_none()),
        "{off:?}"
    );
    let changes = |a: &serde_json::Value| a.get("site_changes").map_or(0, |c| c.as_u64().unwrap());
    let mut changed = 0;
    for (a, b) in off.iter().zip(on) {
        assert_eq!(a["start"], b["start"]);
        // The choice at spawn is the same; the record keeps it.
        assert_eq!(a["feasibility"], b["feasibility"]);
        if changes(b) == 0 {
            assert_eq!(a["site"], b["site"], "no change but another site: {b}");
            continue;
        }
        changed += 1;
        // One change goes to another site. After two or more the first may be back: a site
        // too high to lose at one check can be within reach at a later one.
        if changes(b) == 1 {
            assert_ne!(a["site"], b["site"], "a change back to the first site: {b}");
        }
        // The goal is the last site's middle, and success is judged in its field.
        let site = &b["site"];
        let l = site["length_m"].as_f64().unwrap();
        for k in 0..2 {
            let mid = site["touchdown"][k].as_f64().unwrap()
                + site["course"][k].as_f64().unwrap() * l / 2.0;
            assert!((b["goal"][k].as_f64().unwrap() - mid).abs() < 0.1, "{b}");
        }
    }
    // Flying straight on takes most aircraft out of reach of the site they chose at spawn.
    let straight_changed = on[..40].iter().filter(|a| changes(a) > 0).count();
    assert!(
        straight_changed >= 20,
        "{straight_changed} of 40 changed site"
    );
    assert!(changed >= straight_changed);
    // The scripted controller plans again to each new site and lands there (success is
    // judged in the new site's field), so re-choosing costs it nothing here.
    let scripted_changed: Vec<_> = on[40..].iter().filter(|a| changes(a) > 0).collect();
    let landed = |v: &[&serde_json::Value]| v.iter().filter(|a| a["success"] == true).count();
    assert!(
        !scripted_changed.is_empty() && 3 * landed(&scripted_changed) >= 2 * scripted_changed.len(),
        "{} of {} scripted aircraft that changed site landed there",
        landed(&scripted_changed),
        scripted_changed.len()
    );
    let (on_s, off_s): (Vec<_>, Vec<_>) = (on[40..].iter().collect(), off[40..].iter().collect());
    assert!(
        landed(&on_s) >= landed(&off_s),
        "scripted: {} landed re-choosing, {} keeping the site",
        landed(&on_s),
        landed(&off_s)
    );
}

#[test]
fn fixed_goals_record_their_feasibility() {
    let text = r#"Scenario(
    name: "fixed",
    groups: [
        GroupSpec(name: "high", count: 20, controller: Scripted(ScriptedConfig())),
        GroupSpec(
            name: "low", count: 20, controller: Scripted(ScriptedConfig()),
            start: StartSpec(centre_tiles: (20.0, 20.0, 3.0), half_xy_tiles: (5.0, 5.0), depth_tiles: 1.0),
        ),
    ],
)"#;
    let (r, ..) = run_ok("fixed", text);
    for a in r["aircraft"].as_array().unwrap() {
        let f = &a["feasibility"];
        let high = a["group"] == "high";
        assert_eq!(f["goal_reachable"].as_bool(), Some(high), "{a}");
        assert!(a.get("site").is_none(), "a fixed goal has no chosen site");
        if !high {
            assert!(f["margin_m"].as_f64().unwrap() < 0.0, "{a}");
            assert!(!a["success"].as_bool().unwrap());
        }
    }
    let low = r["summary"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["group"] == "low")
        .unwrap();
    assert_eq!(low["feasible"], 0);
}

/// The paper's map, goal and start cube in a 6 m/s crosswind (across the PoI field's
/// east-west strips), flown by the scripted pattern and by path guidance.
const CROSSWIND: &str = r#"Scenario(
    name: "crosswind_test",
    seed: 12,
    goal: Poi,
    evaluation: Some(Evaluation(
        conditions: [
            Condition(name: "crosswind", aircraft: Some(AircraftSpec(wind_mps: (0.0, 6.0)))),
        ],
        controllers: [
            EvalController(name: "pattern", controller: Scripted(ScriptedConfig(guidance: Pattern))),
            EvalController(name: "path", controller: Scripted(ScriptedConfig(guidance: Path))),
        ],
        seeds: 1,
        per_cell: 40,
    )),
)"#;

#[test]
fn path_guidance_lands_the_scripted_baseline_in_a_crosswind() {
    let (r, ..) = run_ok("crosswind", CROSSWIND);
    let rate = |name: &str| {
        let row = r["evaluation"]
            .as_array()
            .expect("evaluation rows")
            .iter()
            .find(|row| row["controller"] == name)
            .unwrap_or_else(|| panic!("no row for {name}: {r}"));
        row["rate"].as_f64().expect("rate")
    };
    let (pattern, path) = (rate("pattern"), rate("path"));
    // Planned in the air mass, path guidance lands nearly all of them; the still-air
    // pattern drifts off (measured 100% against 37.5%).
    assert!(path >= 0.9, "path guidance landed {path}");
    assert!(path > pattern + 0.2, "path {path}, pattern {pattern}");
}

/// `ScriptedConfig::memoryless`: every decision is a fresh aircraft's, and path guidance
/// still lands in a crosswind. The flights differ from the guide with memory (the knob is
/// wired), and the resolved scenario writes the key only where it is on.
#[test]
fn a_memoryless_scripted_aircraft_decides_afresh_each_step_and_still_lands() {
    use deadstick::plugins::scripted::{PathGuide, PathMode};
    let text = CROSSWIND.replace(
        r#"EvalController(name: "pattern", controller: Scripted(ScriptedConfig(guidance: Pattern))),"#,
        r#"EvalController(name: "fresh", controller: Scripted(ScriptedConfig(memoryless: true))),"#,
    );
    assert_ne!(text, CROSSWIND);
    let (r, ..) = run_ok("memoryless", &text);
    let flights = |name: &str| -> Vec<serde_json::Value> {
        r["aircraft"]
            .as_array()
            .expect("aircraft records")
            .iter()
            .filter(|a| a["group"] == format!("crosswind/{name}/0"))
            .cloned()
            .collect()
    };
    let (fresh, kept) = (flights("fresh"), flights("path"));
    assert_eq!((fresh.len(), kept.len()), (40, 40));
    let landed = fresh.iter().filter(|a| a["success"] == true).count();
    // Measured: 40 of 40, as with memory.
    assert!(
        landed >= 36,
        "{landed} of 40 memoryless flights landed in the field"
    );
    let moved = fresh
        .iter()
        .zip(&kept)
        .filter(|(a, b)| a["steps"] != b["steps"] || a["stop"] != b["stop"])
        .count();
    assert!(moved > 0, "no flight differs from the guide with memory");
    let resolved = r["scenario"].to_string();
    let keys = resolved.matches("\"memoryless\"").count();
    assert!(keys > 0, "{resolved}");
    assert_eq!(resolved.matches("\"memoryless\":true").count(), keys);
    // Every scripted configuration writes its radius; only the memoryless ones the key.
    assert!(resolved.matches("\"path_radius_factor\"").count() > keys);
    // What a fresh decision starts from: the guide a spawned aircraft gets, whatever the
    // flight state (mode, manoeuvre, last plan) of the guide it replaces.
    let site = strip();
    let new = PathGuide {
        aim_beyond: true,
        ..PathGuide::new(
            site.threshold(),
            site.dir(),
            site.length_m,
            900.0,
            1.0,
            -1.0,
            4096.0,
        )
    };
    let flown = PathGuide {
        mode: PathMode::Orbit,
        side: 1.0,
        final_m: 300.0,
        rho_m: 250.0,
        spare_m: 80.0,
        aim_m: 40.0,
        idle: 3,
        ..new
    };
    assert_ne!(flown, new);
    assert_eq!(flown.afresh(-1.0), new);
}

/// Flies path guidance in open air (no terrain) from 300 random starts around a strip of
/// `length_m` (or, with `short_m`, one that long beyond the roll in this wind), and returns
/// (reachable starts, of them touched down on the strip, aligned with it, early enough to
/// stop on it).
fn fly_open_air(wind: Vec2, length_m: f32, short_m: Option<f32>) -> (usize, usize) {
    use deadstick::aircraft::dynamics::{Phase, step};
    use deadstick::plugins::scripted::{PathGuide, ScriptedConfig, path::path_bank};
    use rand::{RngExt, SeedableRng};
    let p = GlideParams {
        wind,
        ..Default::default()
    };
    let cfg = ScriptedConfig::default();
    let v_td = p.airspeed + wind.dot(strip().dir());
    let roll = v_td * v_td / (2.0 * p.roll_decel);
    let site = Site {
        length_m: short_m.map_or(length_m, |slack| roll + slack),
        ..strip()
    };
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(17);
    let (mut reachable, mut landed) = (0, 0);
    for _ in 0..300 {
        let start = Vec3::new(
            rng.random_range(500.0..3500.0),
            rng.random_range(500.0..3500.0),
            rng.random_range(60.0..460.0),
        );
        let mut s = GliderState::new(start, rng.random_range(0.0..std::f32::consts::TAU));
        // No verdict (no path whose drift settles; the roll always fits here): not
        // reachable.
        let called_reachable = reach_site(&s, &site, &p, 1.0, &ReachOptions::default(), None)
            .is_some_and(|v| v.reachable);
        if !called_reachable {
            continue;
        }
        reachable += 1;
        let mut g = PathGuide {
            aim_beyond: true,
            ..PathGuide::new(
                site.threshold(),
                site.dir(),
                site.length_m,
                1500.0,
                1.0,
                1.0,
                1e6,
            )
        };
        for _ in 0..1000 {
            if s.phase != Phase::Flying {
                break;
            }
            let bank = path_bank(&s, &mut g, &p, &cfg, 1.0);
            s = step(&s, bank, &p, 1.0, 1.0);
        }
        let rel = s.pos.truncate() - site.threshold();
        let along = rel.dot(site.dir());
        let lateral = rel.perp_dot(site.dir());
        let aligned = s.dir.angle_to(site.dir()).abs() < 10f32.to_radians();
        if s.phase != Phase::Flying
            && (-5.0..=site.length_m - roll).contains(&along)
            && lateral.abs() < 50.0
            && aligned
        {
            landed += 1;
        }
    }
    (reachable, landed)
}

#[test]
fn path_guidance_lands_open_air_starts_called_reachable_on_the_strip() {
    // Measured: 83 of 91 (91%) in still air, 65 of 90 (72%) in an 8 m/s crosswind (the reach
    // model keeps the map's edge and calls fewer of the 300 starts reachable than it did
    // before: 143 and 143, of which 120 and 106 landed).
    for (wind, floor) in [(Vec2::ZERO, 0.75), (Vec2::new(0.0, 8.0), 0.6)] {
        assert_open_air_rate(wind, 500.0, None, floor);
    }
}

/// Asserts that more than `floor` of [`fly_open_air`]'s reachable starts (and more than 60
/// of them) stop on the strip.
fn assert_open_air_rate(wind: Vec2, length_m: f32, short_m: Option<f32>, floor: f64) {
    let (reachable, landed) = fly_open_air(wind, length_m, short_m);
    let strip = match short_m {
        Some(slack) => format!("a strip {slack} m longer than the roll"),
        None => format!("a {length_m} m strip"),
    };
    assert!(reachable > 60, "wind {wind}: {reachable} reachable starts");
    let rate = landed as f64 / reachable as f64;
    eprintln!("wind {wind}: {landed} of {reachable} stopped on {strip}");
    assert!(
        rate > floor,
        "wind {wind}: {landed} of {reachable} stopped on {strip}"
    );
}

#[test]
fn path_guidance_stops_on_a_strip_too_short_to_carry_its_spare_height() {
    // 120 m beyond the roll: the 15 m of spare height path guidance keeps on a long strip
    // would land about 140 m long in still air. It keeps what landing long on half that
    // slack takes instead (`path::want_m`). Measured: 64 of 75 reachable starts stop on the
    // strip in still air, 54 of 68 with a 6 m/s tailwind and a 5 m/s crosswind; with the
    // full margin kept, 24 of 75 in still air.
    for (wind, floor) in [(Vec2::ZERO, 0.75), (Vec2::new(6.0, 5.0), 0.65)] {
        assert_open_air_rate(wind, 0.0, Some(120.0), floor);
    }
}

fn refused(text: &str, name: &str) -> String {
    let dir = tmp(name);
    let file = write(&dir, text);
    let out = run(&file, &dir.join("run"));
    assert!(!out.status.success(), "{name} was accepted");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        err.contains("s.ron:"),
        "{name}: the error names the file: {err}"
    );
    err
}

#[test]
fn bad_landing_input_is_refused_naming_the_field() {
    let best = |extra: &str, controller: &str| {
        format!(
            r#"Scenario(
    name: "bad",
    {extra}
    groups: [GroupSpec(name: "g", count: 2, controller: {controller})],
)"#
        )
    };
    let scripted = "Scripted(ScriptedConfig())";
    let goal = "goal: BestReachable(),";
    let sweep = |s: &str| {
        format!(
            r#"Scenario(
    name: "bad",
    evaluation: Some(Evaluation(
        sweeps: [{s}],
        controllers: [EvalController(name: "scripted", controller: Scripted(ScriptedConfig()))],
    )),
)"#
        )
    };
    // (case, scenario text, what the error must say)
    let cases: Vec<(&str, String, [&str; 2])> = vec![
        (
            "v1",
            best(goal, r#"Bc(BcConfig(model: "models/default"))"#),
            ["groups[0].controller", "observation v1"],
        ),
        (
            "margin",
            best(
                &format!("{goal} landing: LandingSpec(reach: ReachOptions(margin_m: inf)),"),
                scripted,
            ),
            ["landing.reach.margin_m", "finite"],
        ),
        (
            "weave",
            best(
                &format!("{goal} landing: LandingSpec(reach: ReachOptions(weave_gain: -0.5)),"),
                scripted,
            ),
            ["landing.reach.weave_gain", "≥ 0"],
        ),
        (
            "prefer",
            best(
                &format!(
                    "{goal} landing: LandingSpec(reach: ReachOptions(radius_factor: 1.2, prefer_radius_factor: 1.1)),"
                ),
                scripted,
            ),
            ["landing.reach.prefer_radius_factor", "≥ radius_factor"],
        ),
        (
            "edge",
            best(
                &format!("{goal} landing: LandingSpec(reach: ReachOptions(edge_m: NaN)),"),
                scripted,
            ),
            ["landing.reach.edge_m", "finite"],
        ),
        (
            "width",
            best(
                &format!("{goal} landing: LandingSpec(sites: SiteOptions(width_m: -30.0)),"),
                scripted,
            ),
            ["landing.sites.width_m", "≥ 0"],
        ),
        (
            "displacement",
            best(
                &format!("{goal} landing: LandingSpec(sites: SiteOptions(displace_m: inf)),"),
                scripted,
            ),
            ["landing.sites.displace_m", "finite"],
        ),
        (
            "water",
            best(
                &format!("{goal} landing: LandingSpec(sites: SiteOptions(surfaces: [Water])),"),
                scripted,
            ),
            ["landing.sites.surfaces", "water"],
        ),
        (
            "nosite",
            best(
                &format!(
                    "{goal} maps: [MapSpec(name: \"sea\", terrain: TerrainParams(water_threshold: 0.9))],"
                ),
                scripted,
            ),
            ["`goal`", "no admissible landing site"],
        ),
        (
            "rank",
            best("goal: BestReachable(rank: Weighted(-1.0)),", scripted),
            ["goal.rank", "weight"],
        ),
        (
            "recheck",
            best("goal: BestReachable(recheck_s: -5.0),", scripted),
            ["goal.recheck_s", "seconds"],
        ),
        (
            "commit",
            best(
                "goal: BestReachable(recheck_s: 10.0, commit_m: inf),",
                scripted,
            ),
            ["goal.commit_m", "finite"],
        ),
        (
            "path_radius",
            best(
                goal,
                "Scripted(ScriptedConfig(guidance: Path, path_radius_factor: 0.5))",
            ),
            ["groups[0].controller", "path_radius_factor"],
        ),
        (
            "empty",
            sweep(r#"Sweep(name: "w", field: WindMps(0.0), values: [])"#),
            ["evaluation.sweeps[0].values", "no steps"],
        ),
        (
            "field",
            sweep(r#"Sweep(name: "w", field: Altitude, values: [1.0])"#),
            ["Altitude", "s.ron:"],
        ),
        (
            "twice",
            sweep(r#"Sweep(name: "w", field: SinkRateMps, values: [3.0, 3.0])"#),
            ["evaluation.sweeps[0].values", "listed twice"],
        ),
    ];
    for (name, text, want) in cases {
        let e = refused(&text, name);
        for w in want {
            assert!(e.contains(w), "{name}: the error does not say {w:?}: {e}");
        }
    }
}

/// Flies path guidance in open air from low starts around the middle of a field whose four
/// strips cross there (courses 0°, 90°, 180° and 270°, 600 m each), bound for the first, and
/// keeps the starts from which the path to it is already lost. Returns (such starts, of them
/// stopped on one of the four strips, aligned with it), switching to another strip of the
/// field when the path is lost (`switch`) or not.
fn fly_lost(wind: Vec2, switch: bool) -> (usize, usize) {
    use deadstick::aircraft::dynamics::{Phase, step};
    use deadstick::plugins::scripted::path::{LOST_M, other_strip, path_bank};
    use deadstick::plugins::scripted::{PathGuide, ScriptedConfig};
    use rand::{RngExt, SeedableRng};
    let p = GlideParams {
        wind,
        ..Default::default()
    };
    let cfg = ScriptedConfig::default();
    let centre = Vec2::new(2000.0, 2000.0);
    let strips: Vec<Site> = (0..4)
        .map(|k| {
            let u = Vec2::from_angle(k as f32 * std::f32::consts::FRAC_PI_2);
            let t = centre - u * 300.0;
            Site {
                touchdown: [t.x, t.y],
                course: [u.x, u.y],
                ..strip()
            }
        })
        .collect();
    let guide = |st: &Site| PathGuide {
        aim_beyond: true,
        ..PathGuide::new(st.threshold(), st.dir(), st.length_m, 1500.0, 1.0, 1.0, 1e6)
    };
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(29);
    let (mut lost, mut landed) = (0, 0);
    for _ in 0..3000 {
        let off = Vec2::new(
            rng.random_range(-700.0..700.0),
            rng.random_range(-700.0..700.0),
        );
        let mut s = GliderState::new(
            (centre + off).extend(rng.random_range(60.0..220.0)),
            rng.random_range(0.0..std::f32::consts::TAU),
        );
        let mut g = guide(&strips[0]);
        path_bank(&s, &mut g, &p, &cfg, 1.0);
        if g.spare_m >= LOST_M || g.mode != deadstick::plugins::scripted::PathMode::Approach {
            continue;
        }
        lost += 1;
        let mut g = guide(&strips[0]);
        for _ in 0..600 {
            if s.phase != Phase::Flying {
                break;
            }
            let mut bank = path_bank(&s, &mut g, &p, &cfg, 1.0);
            if switch && let Some(mut other) = other_strip(&s, &g, strips.iter(), &p, &cfg) {
                bank = path_bank(&s, &mut other, &p, &cfg, 1.0);
                g = other;
            }
            s = step(&s, bank, &p, 1.0, 1.0);
        }
        let on_a_strip = strips.iter().any(|st| {
            let rel = s.pos.truncate() - st.threshold();
            let along = rel.dot(st.dir());
            (0.0..=st.length_m).contains(&along)
                && rel.perp_dot(st.dir()).abs() < 30.0
                && s.dir.angle_to(st.dir()).abs() < 10f32.to_radians()
        });
        if s.phase != Phase::Flying && on_a_strip {
            landed += 1;
        }
    }
    (lost, landed)
}

#[test]
fn an_aircraft_that_loses_its_strip_lands_on_another_of_the_field() {
    for wind in [Vec2::ZERO, Vec2::new(-6.0, 4.0)] {
        let (lost, with) = fly_lost(wind, true);
        let (lost_b, without) = fly_lost(wind, false);
        assert_eq!(lost, lost_b, "the same starts");
        eprintln!(
            "wind {wind}: of {lost} lost starts, {with} stopped on a strip switching, {without} not"
        );
        // Most lost starts are too low for any strip; of those that are not, switching
        // lands several times as many (measured: 150 against 12 of 2 060 lost starts in
        // still air, with twice as many starts).
        assert!(lost > 100, "wind {wind}: {lost} lost starts");
        assert!(
            with >= 3 * without.max(5) && with >= without + lost / 40,
            "wind {wind}: {with} of {lost} switching, {without} not"
        );
    }
}

/// Landing ahead (`plugins/scripted/ahead.rs`) on a hand-made all-grass field with a row of
/// 15 m forest trees across the straight glide of an aircraft 35 m up: flown straight on, the
/// glide crosses them below their tops; the bank landing ahead chooses (anew at every kernel
/// step) takes it round them, every step and the roll pass above every obstacle tile they
/// cross (walked here tile by tile, the collision rule), and it stops on the field's grass beyond them.
#[test]
fn landing_ahead_goes_round_trees_on_the_straight_glide() {
    use deadstick::aircraft::dynamics::{Phase, step};
    use deadstick::collision::traverse_cells;
    use deadstick::plugins::scripted::ahead::land_ahead;
    use deadstick::terrain::ObstacleKind;
    let trees: Vec<_> = (30..34)
        .map(|y| (20, y, ObstacleKind::ForestTree, 15.0))
        .collect();
    let grid = common::flat_map(64, TerrainKind::Grass, &trees);
    let p = GlideParams::default();
    let goal = Vec2::new(700.0, 512.0);
    let start = GliderState::new(Vec3::new(100.0, 512.0, 35.0), 0.0);
    // The lowest height above its obstacle at which a step from `a` to `b` crosses a tile
    // (negative: into a tree).
    let clearance = |a: Vec3, b: Vec3| {
        let mut low = f32::INFINITY;
        traverse_cells(&grid, a.truncate(), b.truncate(), |cell, t| {
            let h = grid.cell_obstacle_height(cell);
            if h > 0.0 {
                low = low.min(a.z + (b.z - a.z) * t - h);
            }
        });
        low
    };
    let mut s = start;
    let mut straight_low = f32::INFINITY;
    while s.phase == Phase::Flying {
        let n = step(&s, 0.0, &p, 1.0, 1.0);
        straight_low = straight_low.min(clearance(s.pos, n.pos));
        s = n;
    }
    assert!(
        straight_low < 0.0,
        "straight on clears the trees by {straight_low} m"
    );
    let mut s = start;
    let mut banks = Vec::new();
    while s.phase != Phase::Stopped {
        let bank = if s.phase == Phase::Flying {
            land_ahead(&s, &p, &grid, goal, 0, 1.0).expect("a clear landing ahead")
        } else {
            0.0
        };
        banks.push(bank);
        let n = step(&s, bank, &p, 1.0, 1.0);
        let low = clearance(s.pos, n.pos);
        assert!(low >= 0.0, "step {}: {low} m above a tree", banks.len());
        s = n;
        assert!(banks.len() < 200, "no stop");
    }
    assert!(banks[0] != 0.0, "the first bank is level");
    let stop = s.pos.truncate();
    assert!(grid.contains(stop.x, stop.y), "{stop}");
    assert_eq!(
        grid.data.kinds[grid.cell_clamped(stop.x, stop.y)],
        TerrainKind::Grass as u8
    );
    // Round the row (x 320–336 m), towards the goal.
    assert!(stop.x > 336.0, "{stop}");
}

/// The scripted controller with and without landing ahead, as an evaluation's controllers.
const AHEAD_CONTROLLERS: &str = r#"
            EvalController(name: "ahead", controller: Scripted(ScriptedConfig())),
            EvalController(
                name: "no_ahead",
                controller: Scripted(ScriptedConfig(land_ahead: false)),
            ),"#;

/// Low starts anywhere over the paper's map (64–208 m up, any heading, `BestReachable`), in
/// still air and in a 8 m/s wind, flown by the scripted controller with and without landing
/// ahead when its path is lost (`ScriptedConfig::land_ahead`), on the same starts.
#[test]
fn a_scripted_aircraft_whose_path_is_lost_lands_ahead_in_the_field() {
    let cond = |name: &str, wind: &str| {
        format!(
            r#"Condition(
                name: "{name}",
                start: Some(StartSpec(
                    centre_tiles: (128.0, 128.0, 13.0),
                    half_xy_tiles: (118.0, 118.0),
                    depth_tiles: 9.0,
                    heading_deg: Uniform(0.0, 360.0),
                )),
                {wind}
            ),"#
        )
    };
    let text = format!(
        r#"Scenario(
    name: "land_ahead",
    seed: 5,
    goal: BestReachable(),
    evaluation: Some(Evaluation(
        conditions: [{}{}],
        controllers: [{AHEAD_CONTROLLERS}],
        seeds: 1,
        per_cell: 300,
    )),
)"#,
        cond("low", ""),
        cond(
            "low_wind",
            "aircraft: Some(AircraftSpec(wind_mps: (0.0, 8.0))),"
        ),
    );
    let (r, _, _) = run_ok("land_ahead", &text);
    let aircraft = r["aircraft"].as_array().expect("aircraft");
    assert_eq!(aircraft.len(), 1200);
    let cell = |cond: &str, ctl: &str| -> Vec<&serde_json::Value> {
        let g = format!("{cond}/{ctl}/0");
        let mut v: Vec<_> = aircraft.iter().filter(|a| a["group"] == g).collect();
        v.sort_by_key(|a| a["index"].as_u64());
        v
    };
    let (mut gained, mut lost) = (0, 0);
    for cond in ["low", "low_wind"] {
        let (on, off) = (cell(cond, "ahead"), cell(cond, "no_ahead"));
        assert_eq!(on.len(), 300);
        assert_eq!(off.len(), 300);
        let mut wins = [0usize; 2];
        for (a, b) in on.iter().zip(&off) {
            assert_eq!(a["start"], b["start"]);
            assert_eq!(a["feasibility"], b["feasibility"]);
            let (sa, sb) = (a["success"] == true, b["success"] == true);
            wins[0] += sa as usize;
            wins[1] += sb as usize;
            gained += (sa && !sb) as usize;
            lost += (!sa && sb) as usize;
        }
        assert!(
            wins[0] > wins[1],
            "{cond}: {} landed ahead, {} not",
            wins[0],
            wins[1]
        );
    }
    // Measured: 62 starts gained, none lost (of 600), and on anywhere.ron's 2 000-start
    // copy 118 gained (79 of them feasible), none lost.
    assert!(
        gained >= 25 && lost <= 1,
        "{gained} starts gained by landing ahead, {lost} lost"
    );
}

/// The final's trigger of landing ahead: forest_oob's other_field (the paper's map and cube,
/// the goal in another grass field whose clear run through it, 388 m, barely holds the roll).
/// Without landing ahead the scripted controller's finals that carry too much height roll
/// off the strip's end; with it, a final whose straight glide would not stop clear in the
/// field turns into the field instead.
#[test]
fn a_final_that_would_roll_off_a_short_strip_lands_ahead_in_the_field() {
    let text = format!(
        r#"Scenario(
    name: "final_ahead",
    seed: 42,
    goal: Tile(150, 200),
    evaluation: Some(Evaluation(
        conditions: [Condition(name: "other_field")],
        controllers: [{AHEAD_CONTROLLERS}],
        seeds: 3,
        per_cell: 20,
    )),
)"#
    );
    let (r, _, _) = run_ok("final_ahead", &text);
    let aircraft = r["aircraft"].as_array().expect("aircraft");
    assert_eq!(aircraft.len(), 120);
    let of = |ctl: &str| -> Vec<&serde_json::Value> {
        // Groups are "condition/controller/seed".
        let seed = |a: &serde_json::Value| {
            let g = a["group"].as_str().expect("group");
            g.rsplit('/').next().map(String::from)
        };
        let mut v: Vec<_> = aircraft
            .iter()
            .filter(|a| a["group"].as_str().and_then(|g| g.split('/').nth(1)) == Some(ctl))
            .collect();
        v.sort_by_key(|a| (seed(a), a["index"].as_u64()));
        v
    };
    let (on, off) = (of("ahead"), of("no_ahead"));
    assert_eq!((on.len(), off.len()), (60, 60));
    let mut overshoots = 0;
    let (mut won, mut lost) = (0, 0);
    for (a, b) in on.iter().zip(&off) {
        assert_eq!(a["start"], b["start"]);
        let (sa, sb) = (a["success"] == true, b["success"] == true);
        won += (sa && !sb) as usize;
        lost += (!sa && sb) as usize;
        // Without it: landed, but stopped outside the field.
        overshoots += (!sb && b["outcome"] == "landed") as usize;
    }
    eprintln!("{won} won, {lost} lost; {overshoots} landings outside the field without it");
    assert!(
        overshoots >= 3,
        "{overshoots} landings outside the field without it"
    );
    // Measured: 6 landings outside the field without it, all 6 won, none lost.
    assert!(won >= 3 && lost == 0, "{won} won, {lost} lost");
    let landed = on.iter().filter(|a| a["success"] == true).count();
    assert!(landed >= 58, "{landed} of 60 land with it");
    // The resolved scenario writes the key only when it is off.
    let resolved = r["scenario"].to_string();
    let keys = resolved.matches("\"land_ahead\"").count();
    assert!(keys > 0, "{resolved}");
    assert_eq!(resolved.matches("\"land_ahead\":false").count(), keys);
}
