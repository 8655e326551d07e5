//! Terrain generation: determinism per seed and the placement rules per kind.
use deadstick::terrain::{ObstacleKind, TerrainKind, TerrainParams, generate};

#[test]
fn same_seed_same_map_other_seed_other_map() {
    let p = TerrainParams::default();
    let a = generate(&p, 11);
    let b = generate(&p, 11);
    let c = generate(&p, 12);
    assert_eq!(a, b);
    assert_ne!(a.kinds, c.kinds);
}

#[test]
fn generation_does_not_depend_on_the_thread_count() {
    let p = TerrainParams::default();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("pool");
    assert_eq!(
        one.install(|| generate(&p, 5)),
        two.install(|| generate(&p, 5))
    );
}

#[test]
fn every_kind_appears_and_objects_obey_their_terrain() {
    let p = TerrainParams::default();
    let m = generate(&p, 7);
    let n = m.kinds.len() as f64;
    for k in TerrainKind::ALL {
        let frac = m.kinds.iter().filter(|&&v| v == k as u8).count() as f64 / n;
        assert!(frac > 0.01, "{k:?} covers only {frac}");
    }
    let mut counts = std::collections::HashMap::new();
    for (i, o) in m.obstacles.iter().enumerate() {
        assert_eq!(m.cell_obstacle[o.cell as usize], i as u32);
        let kind = TerrainKind::from_u8(m.kinds[o.cell as usize]);
        let ok = match o.kind {
            ObstacleKind::AppleTree | ObstacleKind::Stump | ObstacleKind::Rock => {
                kind == TerrainKind::Orchard
            }
            ObstacleKind::Crop => kind == TerrainKind::Crops,
            ObstacleKind::ForestTree => kind == TerrainKind::Forest,
            ObstacleKind::BananaTree => kind == TerrainKind::Sand,
        };
        assert!(ok, "{:?} on {kind:?}", o.kind);
        *counts.entry(o.kind).or_insert(0usize) += 1;
    }
    let grass_objects = m
        .obstacles
        .iter()
        .filter(|o| m.kinds[o.cell as usize] == TerrainKind::Grass as u8)
        .count();
    assert_eq!(grass_objects, 0, "grass is safe everywhere");
    let forest = m
        .kinds
        .iter()
        .filter(|&&v| v == TerrainKind::Forest as u8)
        .count() as f64;
    let trees = counts[&ObstacleKind::ForestTree] as f64;
    assert!(
        (trees / forest - p.forest_density).abs() < 0.1,
        "forest density {}",
        trees / forest
    );
    let orchard = m
        .kinds
        .iter()
        .filter(|&&v| v == TerrainKind::Orchard as u8)
        .count() as f64;
    let orch_obj = (counts[&ObstacleKind::AppleTree]
        + counts[&ObstacleKind::Stump]
        + counts[&ObstacleKind::Rock]) as f64;
    assert!((orch_obj / orchard - p.orchard_density).abs() < 0.04);
    assert!(
        counts[&ObstacleKind::AppleTree]
            > counts[&ObstacleKind::Rock] + counts[&ObstacleKind::Stump]
    );
    assert!(m.max_obstacle_height <= p.forest_tree_height_m.1);
}

#[test]
fn forest_trees_are_clustered_orchards_are_not() {
    // Clustered placement leaves more empty forest tiles next to each other than uniform
    // placement at the same density would: compare neighbour co-occurrence.
    let p = TerrainParams::default();
    let m = generate(&p, 3);
    let n = p.size as usize;
    let mut same = 0usize;
    let mut pairs = 0usize;
    for y in 0..n {
        for x in 0..n - 1 {
            let (a, b) = (y * n + x, y * n + x + 1);
            let f = TerrainKind::Forest as u8;
            if m.kinds[a] == f && m.kinds[b] == f {
                pairs += 1;
                let ta = m.cell_obstacle[a] != u32::MAX;
                let tb = m.cell_obstacle[b] != u32::MAX;
                if ta == tb {
                    same += 1;
                }
            }
        }
    }
    let d = p.forest_density;
    let uniform = d * d + (1.0 - d) * (1.0 - d);
    assert!(
        same as f64 / pairs as f64 > uniform + 0.02,
        "{} vs {uniform}",
        same as f64 / pairs as f64
    );
}

#[test]
fn large_maps_generate() {
    let p = TerrainParams {
        size: 1024,
        ..Default::default()
    };
    let m = generate(&p, 1);
    assert_eq!(m.kinds.len(), 1024 * 1024);
    assert!(!m.obstacles.is_empty());
}

/// A grid is a handle: a clone (a map spawned into another world, as every dataset batch
/// does) shares the generated data and the distance fields instead of copying megabytes,
/// and data taken out to be changed is a copy, leaving the other handles as they were.
#[test]
fn a_cloned_grid_shares_its_data_and_distance_fields() {
    let p = TerrainParams {
        size: 64,
        tile_entities: false,
        ..Default::default()
    };
    let grid = deadstick::terrain::MapGrid::new("shared", 4, &p, generate(&p, 4));
    let copy = grid.clone();
    assert!(std::sync::Arc::ptr_eq(&grid.data, &copy.data));
    // Made once, through either handle.
    let fields = copy.clearance() as *const _;
    assert!(std::ptr::eq(grid.clearance(), fields));
    let before = grid.data.kinds.clone();
    let mut data = copy.into_data();
    data.kinds
        .iter_mut()
        .for_each(|k| *k = TerrainKind::Water as u8);
    assert_eq!(grid.data.kinds, before);
    assert_ne!(data.kinds, before);
}
