//! Map generation: a pure, deterministic function of ([`TerrainParams`], seed).
//!
//! Stages (each with its own RNG stream, so tuning object densities never moves the coast):
//! noise → land/water/beach, Voronoi fields → kinds, objects per kind. The per-tile stages are
//! row-parallel with rayon; their output does not depend on the thread count because each tile
//! is a pure function of its coordinates.

use super::{ObstacleKind, TerrainKind, TerrainParams};
use noise::{NoiseFn, OpenSimplex};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;

/// One obstacle in the dense table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObstacleData {
    /// Row-major tile index.
    pub cell: u32,
    /// Kind (damage rule).
    pub kind: ObstacleKind,
    /// Height above ground, m.
    pub height: f32,
}

/// Generated map content as dense row-major grids.
#[derive(Clone, Debug, PartialEq)]
pub struct MapData {
    /// Tiles per side.
    pub size: u32,
    /// Terrain kind per tile (as `TerrainKind as u8`).
    pub kinds: Vec<u8>,
    /// Voronoi field id per tile (water and beach tiles keep the id of their cell too).
    pub fields: Vec<u32>,
    /// Obstacle index per tile, `u32::MAX` for none.
    pub cell_obstacle: Vec<u32>,
    /// All obstacles.
    pub obstacles: Vec<ObstacleData>,
    /// Tallest obstacle, m (collision checks are skipped above it).
    pub max_obstacle_height: f32,
}

const SALT_NOISE: u64 = 0x6e6f_6973_6500_0001;
const SALT_FIELDS: u64 = 0x6669_656c_6400_0002;
const SALT_OBJECTS: u64 = 0x6f62_6a65_6374_0003;

fn rng(seed: u64, salt: u64) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(seed ^ salt)
}

/// Generates a map. Deterministic: the same params and seed give the same map.
pub fn generate(params: &TerrainParams, seed: u64) -> MapData {
    let n = params.size as usize;
    let mut kinds = vec![0u8; n * n];
    let fields = voronoi_fields(params, seed);
    let field_kinds = field_kinds(params, seed);
    land_water(params, seed, &mut kinds);
    kinds
        .par_iter_mut()
        .zip(fields.par_iter())
        .for_each(|(k, &f)| {
            if *k == LAND {
                *k = field_kinds[f as usize] as u8;
            }
        });
    let mut data = MapData {
        size: params.size,
        kinds,
        fields,
        cell_obstacle: vec![u32::MAX; n * n],
        obstacles: Vec::new(),
        max_obstacle_height: 0.0,
    };
    place_objects(params, seed, &mut data);
    data.max_obstacle_height = data
        .obstacles
        .iter()
        .map(|o| o.height)
        .fold(0.0f32, f32::max);
    data
}

const LAND: u8 = 255;

/// Water, beach or (still untyped) land per tile from averaged 3D OpenSimplex at z = 0.
fn land_water(params: &TerrainParams, seed: u64, kinds: &mut [u8]) {
    let n = params.size as usize;
    let mut r = rng(seed, SALT_NOISE);
    let gens: Vec<(OpenSimplex, f64)> = params
        .noise_scales_tiles
        .iter()
        .map(|&s| (OpenSimplex::new(r.random::<u32>()), 1.0 / s.max(1e-6)))
        .collect();
    let inv = 1.0 / gens.len().max(1) as f64;
    let water = params.water_threshold;
    let beach = params.water_threshold + params.beach_width;
    kinds.par_chunks_mut(n).enumerate().for_each(|(iy, row)| {
        let y = iy as f64 + 0.5;
        for (ix, k) in row.iter_mut().enumerate() {
            let x = ix as f64 + 0.5;
            let v: f64 = gens
                .iter()
                .map(|(g, f)| g.get([x * f, y * f, 0.0]))
                .sum::<f64>()
                * inv;
            *k = if v < water {
                TerrainKind::Water as u8
            } else if v < beach {
                TerrainKind::Sand as u8
            } else {
                LAND
            };
        }
    });
}

/// Field points, uniform over the map (tile units).
fn field_points(params: &TerrainParams, seed: u64) -> Vec<[f32; 2]> {
    let mut r = rng(seed, SALT_FIELDS);
    let s = params.size as f32;
    (0..params.partition_points())
        .map(|_| [r.random::<f32>() * s, r.random::<f32>() * s])
        .collect()
}

/// Kind of each field, drawn from the categorical prior (after the points, same stream).
fn field_kinds(params: &TerrainParams, seed: u64) -> Vec<TerrainKind> {
    let mut r = rng(seed, SALT_FIELDS ^ 0x55);
    let p = &params.prior;
    let w = [p.grass, p.orchard, p.crops, p.forest];
    let total: f64 = w.iter().map(|v| v.max(0.0)).sum::<f64>().max(1e-12);
    let kinds = [
        TerrainKind::Grass,
        TerrainKind::Orchard,
        TerrainKind::Crops,
        TerrainKind::Forest,
    ];
    (0..params.partition_points())
        .map(|_| {
            let mut u = r.random::<f64>() * total;
            for (k, &wi) in kinds.iter().zip(w.iter()) {
                let wi = wi.max(0.0);
                if u < wi {
                    return *k;
                }
                u -= wi;
            }
            TerrainKind::Grass
        })
        .collect()
}

/// Nearest field point per tile (exact), by a uniform bucket grid searched ring by ring.
fn voronoi_fields(params: &TerrainParams, seed: u64) -> Vec<u32> {
    let n = params.size as usize;
    let pts = field_points(params, seed);
    let nb = ((pts.len() as f64).sqrt().ceil() as usize).clamp(1, n);
    let bsize = n as f32 / nb as f32;
    let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); nb * nb];
    for (i, p) in pts.iter().enumerate() {
        let bx = ((p[0] / bsize) as usize).min(nb - 1);
        let by = ((p[1] / bsize) as usize).min(nb - 1);
        buckets[by * nb + bx].push(i as u32);
    }
    let mut out = vec![0u32; n * n];
    out.par_chunks_mut(n).enumerate().for_each(|(iy, row)| {
        let y = iy as f32 + 0.5;
        let by = ((y / bsize) as usize).min(nb - 1) as i64;
        for (ix, o) in row.iter_mut().enumerate() {
            let x = ix as f32 + 0.5;
            let bx = ((x / bsize) as usize).min(nb - 1) as i64;
            let mut best = (f32::INFINITY, 0u32);
            let mut ring = 0i64;
            loop {
                for cy in (by - ring)..=(by + ring) {
                    if cy < 0 || cy >= nb as i64 {
                        continue;
                    }
                    for cx in (bx - ring)..=(bx + ring) {
                        if cx < 0 || cx >= nb as i64 {
                            continue;
                        }
                        if (cy - by).abs() != ring && (cx - bx).abs() != ring {
                            continue;
                        }
                        for &pi in &buckets[cy as usize * nb + cx as usize] {
                            let p = pts[pi as usize];
                            let d = (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y);
                            if d < best.0 || (d == best.0 && pi < best.1) {
                                best = (d, pi);
                            }
                        }
                    }
                }
                // Every bucket outside this ring is at least `ring * bsize` away.
                let reach = ring as f32 * bsize;
                if best.0 <= reach * reach || ring > nb as i64 {
                    break;
                }
                ring += 1;
            }
            *o = best.1;
        }
    });
    out
}

fn height(r: &mut Pcg64Mcg, h: super::HeightRange) -> f32 {
    h.0 + (h.1 - h.0).max(0.0) * r.random::<f32>()
}

fn gaussian(r: &mut Pcg64Mcg) -> f64 {
    // Box–Muller; u1 in (0, 1].
    let u1 = 1.0 - r.random::<f64>();
    let u2 = r.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn place_objects(params: &TerrainParams, seed: u64, data: &mut MapData) {
    let mut r = rng(seed, SALT_OBJECTS);
    let n = params.size as usize;
    let put = |data: &mut MapData, cell: usize, kind: ObstacleKind, h: f32| {
        data.cell_obstacle[cell] = data.obstacles.len() as u32;
        data.obstacles.push(ObstacleData {
            cell: cell as u32,
            kind,
            height: h,
        });
    };
    // Uniform sparse: orchard objects and beach banana trees.
    for cell in 0..n * n {
        let k = data.kinds[cell];
        if k == TerrainKind::Orchard as u8 {
            if r.random::<f64>() < params.orchard_density {
                let (kind, h) = if r.random::<f64>() < params.apple_fraction {
                    (ObstacleKind::AppleTree, params.apple_tree_height_m)
                } else if r.random::<bool>() {
                    (ObstacleKind::Stump, params.stump_height_m)
                } else {
                    (ObstacleKind::Rock, params.rock_height_m)
                };
                let h = height(&mut r, h);
                put(data, cell, kind, h);
            }
        } else if k == TerrainKind::Sand as u8 && r.random::<f64>() < params.banana_density {
            let h = height(&mut r, params.banana_tree_height_m);
            put(data, cell, ObstacleKind::BananaTree, h);
        }
    }
    // Clustered: forest trees and crops as 2D Gaussian blobs.
    for (tk, ok, density, sigma, hr) in [
        (
            TerrainKind::Forest,
            ObstacleKind::ForestTree,
            params.forest_density,
            params.forest_cluster_sigma_tiles,
            params.forest_tree_height_m,
        ),
        (
            TerrainKind::Crops,
            ObstacleKind::Crop,
            params.crop_density,
            params.crop_cluster_sigma_tiles,
            params.crop_height_m,
        ),
    ] {
        let cells: Vec<u32> = (0..(n * n) as u32)
            .filter(|&c| data.kinds[c as usize] == tk as u8)
            .collect();
        if cells.is_empty() || density <= 0.0 {
            continue;
        }
        let sigma = sigma.max(0.5);
        let blob_area = std::f64::consts::TAU * sigma * sigma;
        let n_blobs = ((cells.len() as f64 / blob_area).ceil() as usize).max(1);
        let centres: Vec<u32> = (0..n_blobs)
            .map(|_| cells[r.random_range(0..cells.len())])
            .collect();
        let target = (density.min(1.0) * cells.len() as f64).round() as usize;
        let mut placed = 0usize;
        let mut attempts = 0usize;
        while placed < target && attempts < target * 4 + 16 {
            attempts += 1;
            let c = centres[r.random_range(0..centres.len())] as usize;
            let cx = (c % n) as f64 + 0.5 + sigma * gaussian(&mut r);
            let cy = (c / n) as f64 + 0.5 + sigma * gaussian(&mut r);
            if cx < 0.0 || cy < 0.0 || cx >= n as f64 || cy >= n as f64 {
                continue;
            }
            let cell = cy as usize * n + cx as usize;
            if data.kinds[cell] != tk as u8 || data.cell_obstacle[cell] != u32::MAX {
                continue;
            }
            let h = height(&mut r, hr);
            put(data, cell, ok, h);
            placed += 1;
        }
    }
}
