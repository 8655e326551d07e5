//! Procedural terrain: generation, the map entity, its tiles and obstacles, and look-ups.
//!
//! Terrain owns nothing that runs per step: maps are generated once (pure function
//! [`generate`], deterministic per seed) and spawned by [`spawn_map`] as a `Map` entity that
//! carries a [`MapGrid`] (dense grids: terrain kind, field id and obstacle index per tile, so
//! every look-up on the hot path is O(1)). Each tile and each obstacle is also an entity
//! linked to its map through the [`OnMap`] relationship (with `linked_spawn`, so despawning a
//! map despawns its members), except in the dataset job's batch worlds, which spawn the map
//! entity alone ([`spawn_map_grid`]): no system reads those entities, the grid holds it all.
//! Several maps can live in one world; aircraft refer to theirs by [`MapId`].
//!
//! Generation follows PAPER §1: 3D OpenSimplex noise at z = 0, averaged over several scales,
//! decides land and water; a band of land just above the water threshold is beach; Voronoi
//! fields (exact nearest point by grid buckets, never O(tiles × points)) get a terrain kind from
//! a categorical prior; objects are placed per kind (uniform sparse or Gaussian clusters).

mod generate;
pub mod png;
pub mod poi;

pub use generate::{MapData, ObstacleData, generate};

use bevy_ecs::prelude::*;
use glam::Vec2;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Terrain kind of one tile. The discriminants are the values stored in [`MapData::kinds`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum TerrainKind {
    /// Safe everywhere; the only kind a target field is made of.
    Grass = 0,
    /// Apple trees (crash), stumps and rocks (1 damage).
    Orchard = 1,
    /// Crops (1 damage, destroyed when hit).
    Crops = 2,
    /// Dense clustered trees (crash).
    Forest = 3,
    /// Beach band along the water, with sparse banana trees.
    Sand = 4,
    /// Touching down in water is a crash; flying over it is fine.
    Water = 5,
}

impl TerrainKind {
    /// All kinds, in discriminant order.
    pub const ALL: [TerrainKind; 6] = [
        TerrainKind::Grass,
        TerrainKind::Orchard,
        TerrainKind::Crops,
        TerrainKind::Forest,
        TerrainKind::Sand,
        TerrainKind::Water,
    ];

    /// The kind stored as `v` in a grid.
    #[inline]
    pub fn from_u8(v: u8) -> TerrainKind {
        match v {
            0 => TerrainKind::Grass,
            1 => TerrainKind::Orchard,
            2 => TerrainKind::Crops,
            3 => TerrainKind::Forest,
            4 => TerrainKind::Sand,
            _ => TerrainKind::Water,
        }
    }

    /// Multiplier on the aircraft's rolling deceleration on this surface (grass = 1).
    #[inline]
    pub fn roll_friction(self) -> f32 {
        ROLL_FRICTION[self as usize]
    }

    /// Display colour (sRGB) used by the map PNG.
    pub fn colour(self) -> [u8; 3] {
        match self {
            TerrainKind::Grass => [118, 178, 84],
            TerrainKind::Orchard => [160, 190, 90],
            TerrainKind::Crops => [214, 196, 110],
            TerrainKind::Forest => [38, 100, 44],
            TerrainKind::Sand => [230, 216, 160],
            TerrainKind::Water => [52, 104, 180],
        }
    }
}

/// Rolling-deceleration multiplier per terrain kind (index = discriminant). Water has no
/// roll: touching it is a crash.
pub const ROLL_FRICTION: [f32; 6] = [1.0, 1.1, 1.3, 1.2, 1.6, 1.0];

/// Kind of an obstacle, which decides its damage rule.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum ObstacleKind {
    /// Orchard tree: crash.
    AppleTree = 0,
    /// Orchard stump: 1 damage when passed over.
    Stump = 1,
    /// Orchard rock: 1 damage when passed over.
    Rock = 2,
    /// Crop: 1 damage, then destroyed (for the aircraft that hit it, unless shared).
    Crop = 3,
    /// Forest tree: crash.
    ForestTree = 4,
    /// Beach banana tree: crash.
    BananaTree = 5,
}

impl ObstacleKind {
    /// Trees crash the aircraft outright and persist.
    #[inline]
    pub fn is_tree(self) -> bool {
        matches!(
            self,
            ObstacleKind::AppleTree | ObstacleKind::ForestTree | ObstacleKind::BananaTree
        )
    }

    /// Display colour (sRGB) used by the map PNG.
    pub fn colour(self) -> [u8; 3] {
        match self {
            ObstacleKind::AppleTree => [60, 130, 40],
            ObstacleKind::Stump => [110, 80, 50],
            ObstacleKind::Rock => [128, 128, 128],
            ObstacleKind::Crop => [190, 150, 40],
            ObstacleKind::ForestTree => [14, 60, 20],
            ObstacleKind::BananaTree => [120, 170, 30],
        }
    }
}

/// Categorical ("multinoulli") prior over the kind of a land field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FieldPrior {
    /// Weight of grass.
    pub grass: f64,
    /// Weight of orchard.
    pub orchard: f64,
    /// Weight of crops.
    pub crops: f64,
    /// Weight of forest.
    pub forest: f64,
}

impl Default for FieldPrior {
    fn default() -> Self {
        FieldPrior {
            grass: 0.4,
            orchard: 0.15,
            crops: 0.2,
            forest: 0.25,
        }
    }
}

/// Height range of one object type, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeightRange(pub f32, pub f32);

/// Everything that shapes a generated map. Every field has a default (PAPER §1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerrainParams {
    /// Tiles per side (the map is square).
    pub size: u32,
    /// Metres per tile.
    pub tile_m: f32,
    /// Noise scales in tiles; the noise values at these scales are averaged.
    pub noise_scales_tiles: Vec<f64>,
    /// Noise value below which a tile is water.
    pub water_threshold: f64,
    /// Band of noise values above the water threshold that is beach.
    pub beach_width: f64,
    /// Number of Voronoi field points; `None` means 0.001 × tiles (at least 8).
    pub n_partition: Option<u32>,
    /// Prior over field kinds.
    pub prior: FieldPrior,
    /// Fraction of forest tiles holding a tree.
    pub forest_density: f64,
    /// Standard deviation of a forest cluster, tiles.
    pub forest_cluster_sigma_tiles: f64,
    /// Fraction of crop tiles holding a crop.
    pub crop_density: f64,
    /// Standard deviation of a crop cluster, tiles.
    pub crop_cluster_sigma_tiles: f64,
    /// Fraction of orchard tiles holding an object.
    pub orchard_density: f64,
    /// Fraction of orchard objects that are apple trees (the rest: stumps and rocks).
    pub apple_fraction: f64,
    /// Fraction of beach tiles holding a banana tree.
    pub banana_density: f64,
    /// Forest tree heights, m.
    pub forest_tree_height_m: HeightRange,
    /// Apple tree heights, m.
    pub apple_tree_height_m: HeightRange,
    /// Banana tree heights, m.
    pub banana_tree_height_m: HeightRange,
    /// Crop heights, m.
    pub crop_height_m: HeightRange,
    /// Stump heights, m.
    pub stump_height_m: HeightRange,
    /// Rock heights, m.
    pub rock_height_m: HeightRange,
    /// Spawn one entity per tile (costly for very large maps; the grids are always built).
    pub tile_entities: bool,
}

impl Default for TerrainParams {
    fn default() -> Self {
        TerrainParams {
            size: 256,
            tile_m: 16.0,
            noise_scales_tiles: vec![15.0, 25.0],
            water_threshold: -0.1,
            beach_width: 0.04,
            n_partition: None,
            prior: FieldPrior::default(),
            forest_density: 0.6,
            forest_cluster_sigma_tiles: 3.0,
            crop_density: 0.5,
            crop_cluster_sigma_tiles: 2.0,
            orchard_density: 0.1,
            apple_fraction: 0.75,
            banana_density: 0.05,
            forest_tree_height_m: HeightRange(12.0, 25.0),
            apple_tree_height_m: HeightRange(4.0, 7.0),
            banana_tree_height_m: HeightRange(5.0, 9.0),
            crop_height_m: HeightRange(1.0, 1.5),
            stump_height_m: HeightRange(0.4, 0.8),
            rock_height_m: HeightRange(0.6, 1.2),
            tile_entities: true,
        }
    }
}

impl TerrainParams {
    /// Voronoi point count after applying the default rule.
    pub fn partition_points(&self) -> u32 {
        self.n_partition
            .unwrap_or_else(|| ((self.size as f64 * self.size as f64) * 0.001).round() as u32)
            .max(1)
    }

    /// Side of the map in metres.
    pub fn extent_m(&self) -> f32 {
        self.size as f32 * self.tile_m
    }
}

/// Index of a map within the world (dense, 0-based, in scenario order).
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MapId(pub u16);

/// A tile or obstacle entity belongs to this map entity.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
#[relationship(relationship_target = MapMembers)]
pub struct OnMap(pub Entity);

/// All tile and obstacle entities of a map; despawned with it.
#[derive(Component, Debug, Default)]
#[relationship_target(relationship = OnMap, linked_spawn)]
pub struct MapMembers(Vec<Entity>);

impl MapMembers {
    /// The member entities.
    pub fn entities(&self) -> &[Entity] {
        &self.0
    }
}

/// One terrain tile as an entity (the dense copy lives in [`MapGrid`]).
#[derive(Component, Clone, Copy, Debug, PartialEq)]
pub struct Tile {
    /// Column (x) index.
    pub x: u16,
    /// Row (y) index.
    pub y: u16,
    /// Terrain kind.
    pub kind: TerrainKind,
    /// Voronoi field id.
    pub field: u32,
}

/// One obstacle as an entity (the dense copy lives in [`MapGrid`]).
#[derive(Component, Clone, Copy, Debug, PartialEq)]
pub struct Obstacle {
    /// Index into [`MapData::obstacles`].
    pub index: u32,
    /// Kind (damage rule).
    pub kind: ObstacleKind,
    /// Height above ground, m.
    pub height: f32,
    /// Centre of its tile, m.
    pub pos: Vec2,
}

/// The dense grids of one map plus its geometry: the O(1) look-up structure.
///
/// A clone is a handle: the grids (and the distance fields, once made) are shared, so a map
/// goes into another world without copying its megabytes. Data is changed only before
/// [`MapGrid::new`], which derives the look-up tables from it.
#[derive(Component, Clone, Debug)]
pub struct MapGrid {
    /// Generated data.
    pub data: Arc<MapData>,
    /// Tiles per side.
    pub size: u32,
    /// Metres per tile.
    pub tile_m: f32,
    /// 1 / tile_m.
    pub inv_tile: f32,
    /// Side in metres.
    pub extent: f32,
    /// Terrain seed it was generated from.
    pub seed: u64,
    /// Scenario name of the map.
    pub name: String,
    /// `data.kinds` widened to u32: the batch kernel's look-up table (a gather needs 32-bit
    /// elements to vectorise).
    pub kinds_wide: Arc<[u32]>,
    /// Per tile, the height of its obstacle (0 where there is none): the tile walks' look-up
    /// in one load instead of two.
    obstacle_h: Arc<[f32]>,
    /// Distance fields, made on first use (the planner's; see [`MapGrid::clearance`]).
    clearance: Arc<std::sync::OnceLock<Clearance>>,
}

/// Tiles per side of a block of [`Clearance::top_m`].
pub const TOP_BLOCK: u32 = 4;

/// Per tile, lower bounds of the distance (m) from any point of the tile to the nearest
/// tile that is not obstacle-free grass (`ground_m`) and to the nearest obstacle
/// (`obstacle_m`): a disc of that radius around a point holds none. Chamfer distances
/// between tile centres (1 and √2 tiles a step), divided by their largest overestimate
/// (1 / cos 22.5°) and less a tile's diagonal, so they never exceed the true distance.
/// And per block of tiles, the tallest obstacle near it (`top_m`).
#[derive(Clone, Debug)]
pub struct Clearance {
    /// To the nearest tile that is not grass or holds an obstacle.
    pub ground_m: Vec<f32>,
    /// To the nearest tile with an obstacle.
    pub obstacle_m: Vec<f32>,
    /// Per block of [`TOP_BLOCK`]² tiles (row-major, `size.div_ceil(TOP_BLOCK)` blocks a
    /// side), the tallest obstacle in the block and its eight neighbours, m (0 where there is
    /// none). A segment from a point of the block at most [`TOP_BLOCK`] tiles long crosses
    /// only tiles of those nine blocks, so no obstacle under it is taller
    /// ([`MapGrid::obstacle_top_near`]).
    pub top_m: Vec<f32>,
}

/// The index in [`Clearance::top_m`] (`blocks` a side) of the block holding tile (ix, iy).
#[inline(always)]
pub fn top_block(blocks: usize, ix: usize, iy: usize) -> usize {
    let b = TOP_BLOCK as usize;
    (iy / b) * blocks + ix / b
}

/// [`Clearance::top_m`] of a map's per-tile obstacle heights.
fn top_field(size: usize, height: &[f32]) -> Vec<f32> {
    let n = size.div_ceil(TOP_BLOCK as usize);
    let mut block = vec![0f32; n * n];
    for (c, &h) in height.iter().enumerate() {
        let k = top_block(n, c % size, c / size);
        block[k] = block[k].max(h);
    }
    let mut top = vec![0f32; n * n];
    for by in 0..n {
        for bx in 0..n {
            let mut m = 0f32;
            for y in by.saturating_sub(1)..(by + 2).min(n) {
                for x in bx.saturating_sub(1)..(bx + 2).min(n) {
                    m = m.max(block[y * n + x]);
                }
            }
            top[by * n + bx] = m;
        }
    }
    top
}

/// Chamfer distance transform (tile units times `tile`) of the `blocked` tiles, as
/// [`Clearance`] bounds.
fn clearance_field(size: usize, tile: f32, blocked: impl Fn(usize) -> bool) -> Vec<f32> {
    let n = size * size;
    let mut d: Vec<f32> = (0..n)
        .map(|c| if blocked(c) { 0.0 } else { f32::INFINITY })
        .collect();
    let (a, b) = (tile, tile * std::f32::consts::SQRT_2);
    for y in 0..size {
        for x in 0..size {
            let i = y * size + x;
            let mut v = d[i];
            if x > 0 {
                v = v.min(d[i - 1] + a);
            }
            if y > 0 {
                v = v.min(d[i - size] + a);
                if x > 0 {
                    v = v.min(d[i - size - 1] + b);
                }
                if x + 1 < size {
                    v = v.min(d[i - size + 1] + b);
                }
            }
            d[i] = v;
        }
    }
    for y in (0..size).rev() {
        for x in (0..size).rev() {
            let i = y * size + x;
            let mut v = d[i];
            if x + 1 < size {
                v = v.min(d[i + 1] + a);
            }
            if y + 1 < size {
                v = v.min(d[i + size] + a);
                if x + 1 < size {
                    v = v.min(d[i + size + 1] + b);
                }
                if x > 0 {
                    v = v.min(d[i + size - 1] + b);
                }
            }
            d[i] = v;
        }
    }
    let over = 1.0 / (std::f32::consts::PI / 8.0).cos();
    let diag = tile * std::f32::consts::SQRT_2;
    for v in &mut d {
        *v = (*v / over - diag).max(0.0);
    }
    d
}

impl MapGrid {
    /// Builds the grid of generated data.
    pub fn new(name: &str, seed: u64, params: &TerrainParams, data: MapData) -> Self {
        MapGrid {
            kinds_wide: data.kinds.iter().map(|&k| k as u32).collect(),
            obstacle_h: data
                .cell_obstacle
                .iter()
                .map(|&i| data.obstacles.get(i as usize).map_or(0.0, |o| o.height))
                .collect(),
            clearance: Arc::new(std::sync::OnceLock::new()),
            data: Arc::new(data),
            size: params.size,
            tile_m: params.tile_m,
            inv_tile: 1.0 / params.tile_m,
            extent: params.extent_m(),
            seed,
            name: name.to_string(),
        }
    }

    /// The generated data, to change and build a new grid from (a copy if other handles
    /// share it).
    pub fn into_data(self) -> MapData {
        Arc::unwrap_or_clone(self.data)
    }

    /// Tile index (row-major) under a point in metres, clamped to the map.
    #[inline(always)]
    pub fn cell_clamped(&self, x: f32, y: f32) -> usize {
        let last = self.size as i32 - 1;
        let ix = ((x * self.inv_tile) as i32).clamp(0, last);
        let iy = ((y * self.inv_tile) as i32).clamp(0, last);
        (iy * self.size as i32 + ix) as usize
    }

    /// The map's [`Clearance`] fields, computed on first use (O(tiles), 8 bytes a tile).
    pub fn clearance(&self) -> &Clearance {
        self.clearance.get_or_init(|| {
            let size = self.size as usize;
            let d = &self.data;
            let obstacle = |c: usize| d.cell_obstacle[c] != u32::MAX;
            Clearance {
                ground_m: clearance_field(size, self.tile_m, |c| {
                    obstacle(c) || d.kinds[c] != TerrainKind::Grass as u8
                }),
                obstacle_m: clearance_field(size, self.tile_m, obstacle),
                top_m: top_field(size, &self.obstacle_h),
            }
        })
    }

    /// Blocks per side of [`Clearance::top_m`].
    pub fn top_blocks(&self) -> u32 {
        self.size.div_ceil(TOP_BLOCK)
    }

    /// The longest segment [`MapGrid::obstacle_top_near`] bounds, m: [`TOP_BLOCK`] tiles.
    pub fn top_reach_m(&self) -> f32 {
        TOP_BLOCK as f32 * self.tile_m
    }

    /// The tallest obstacle under any segment from (x, y) at most
    /// [`MapGrid::top_reach_m`] long, m ([`Clearance::top_m`]); infinite off the map.
    #[inline(always)]
    pub fn obstacle_top_near(&self, x: f32, y: f32) -> f32 {
        if !self.contains(x, y) {
            return f32::INFINITY;
        }
        let c = self.cell_clamped(x, y);
        let size = self.size as usize;
        self.clearance().top_m[top_block(self.top_blocks() as usize, c % size, c / size)]
    }

    /// The [`Clearance`] bounds (ground, obstacle) at a point; 0 off the map.
    #[inline(always)]
    pub fn clearance_at(&self, q: glam::Vec2) -> (f32, f32) {
        if !self.contains(q.x, q.y) {
            return (0.0, 0.0);
        }
        let c = self.cell_clamped(q.x, q.y);
        let cl = self.clearance();
        (cl.ground_m[c], cl.obstacle_m[c])
    }

    /// Height of the obstacle in the tile under a point, m; 0 where there is none or off the
    /// map.
    #[inline(always)]
    pub fn obstacle_height_at(&self, q: glam::Vec2) -> f32 {
        if !self.contains(q.x, q.y) {
            return 0.0;
        }
        self.cell_obstacle_height(self.cell_clamped(q.x, q.y))
    }

    /// Height of the obstacle in tile `cell`, m; 0 where there is none.
    #[inline(always)]
    pub fn cell_obstacle_height(&self, cell: usize) -> f32 {
        self.obstacle_h[cell]
    }

    /// Tile index under a point, or `None` outside the map.
    #[inline]
    pub fn cell(&self, x: f32, y: f32) -> Option<usize> {
        if self.contains(x, y) {
            Some(self.cell_clamped(x, y))
        } else {
            None
        }
    }

    /// Whether a point (m) lies on the map.
    #[inline(always)]
    pub fn contains(&self, x: f32, y: f32) -> bool {
        x >= 0.0 && x < self.extent && y >= 0.0 && y < self.extent
    }

    /// Terrain kind under a point (clamped to the map).
    #[inline(always)]
    pub fn kind_at(&self, x: f32, y: f32) -> TerrainKind {
        TerrainKind::from_u8(self.data.kinds[self.cell_clamped(x, y)])
    }

    /// Field id under a point (clamped).
    #[inline]
    pub fn field_at(&self, x: f32, y: f32) -> u32 {
        self.data.fields[self.cell_clamped(x, y)]
    }

    /// Centre of tile (ix, iy) in metres.
    pub fn tile_centre(&self, ix: u32, iy: u32) -> Vec2 {
        Vec2::new(
            (ix as f32 + 0.5) * self.tile_m,
            (iy as f32 + 0.5) * self.tile_m,
        )
    }

    /// The obstacle in a tile, if any.
    #[inline(always)]
    pub fn obstacle_in(&self, cell: usize) -> Option<&ObstacleData> {
        let i = self.data.cell_obstacle[cell];
        if i == u32::MAX {
            None
        } else {
            Some(&self.data.obstacles[i as usize])
        }
    }

    /// The memory the map holds, bytes, its distance fields counted whether made or not (a
    /// memory budget's measure, not an exact one: vector headers and spare capacity aside).
    pub fn approx_bytes(&self) -> usize {
        use std::mem::size_of_val as bytes;
        let d = &self.data;
        // The two distance fields of `Clearance`, one f32 a tile each, and its block tops.
        let clearance = 2 * bytes(&self.obstacle_h[..])
            + (self.top_blocks() as usize).pow(2) * size_of::<f32>();
        bytes(&d.kinds[..])
            + bytes(&d.fields[..])
            + bytes(&d.cell_obstacle[..])
            + bytes(&d.obstacles[..])
            + bytes(&self.kinds_wide[..])
            + bytes(&self.obstacle_h[..])
            + clearance
            + self.name.len()
    }

    /// Grass tiles as a mask (for the Pole of Inaccessibility).
    pub fn grass_mask(&self) -> Vec<bool> {
        self.data
            .kinds
            .iter()
            .map(|&k| k == TerrainKind::Grass as u8)
            .collect()
    }
}

/// The maps of a world indexed by their [`MapId`] (what every per-aircraft system looks its
/// aircraft's map up in).
pub fn grids_by_id<'a>(maps: &'a Query<(&MapId, &MapGrid)>) -> Vec<Option<&'a MapGrid>> {
    let mut grids: Vec<Option<&MapGrid>> = Vec::new();
    for (id, g) in maps {
        let i = id.0 as usize;
        if grids.len() <= i {
            grids.resize(i + 1, None);
        }
        grids[i] = Some(g);
    }
    grids
}

/// Spawns a generated map into the world: the map entity with its [`MapGrid`] and [`MapId`],
/// then one entity per obstacle and (if enabled) per tile, all linked by [`OnMap`].
pub fn spawn_map(world: &mut World, id: MapId, grid: MapGrid, tile_entities: bool) -> Entity {
    let size = grid.size;
    let tiles: Vec<Tile> = if tile_entities {
        (0..size * size)
            .map(|i| Tile {
                x: (i % size) as u16,
                y: (i / size) as u16,
                kind: TerrainKind::from_u8(grid.data.kinds[i as usize]),
                field: grid.data.fields[i as usize],
            })
            .collect()
    } else {
        Vec::new()
    };
    let obstacles: Vec<Obstacle> = grid
        .data
        .obstacles
        .iter()
        .enumerate()
        .map(|(i, o)| Obstacle {
            index: i as u32,
            kind: o.kind,
            height: o.height,
            pos: grid.tile_centre(o.cell % size, o.cell / size),
        })
        .collect();
    let map = spawn_map_grid(world, id, grid);
    world.spawn_batch(tiles.into_iter().map(move |t| (t, OnMap(map))));
    world.spawn_batch(obstacles.into_iter().map(move |o| (o, OnMap(map))));
    map
}

/// Spawns the map entity alone, with its [`MapGrid`] and [`MapId`]: all the simulation
/// reads (dynamics, collision, damage and ground roll look tiles and obstacles up in the
/// grid). Batch worlds that nobody views use it: a map's ~15 000 obstacle entities were most
/// of the cost of setting up a dataset batch's replay.
pub fn spawn_map_grid(world: &mut World, id: MapId, grid: MapGrid) -> Entity {
    let name = bevy_ecs::name::Name::new(format!("map:{}", grid.name));
    world.spawn((id, grid, name)).id()
}
