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
    Pcg64Mcg::seed_from_u64(crate::seed::mix(seed, salt))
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

/// Nearest field point per tile (exact). The map is cut into square buckets; for each bucket
/// the candidate points are those that could be nearest to some tile in it: every point whose
/// closest possible distance to the bucket is no more than the smallest farthest-distance of
/// any point (the nearest point of a tile is never farther than that bound). Tiles then scan
/// only their bucket's few candidates, in parallel by rows. Ties go to the lower index.
fn voronoi_fields(params: &TerrainParams, seed: u64) -> Vec<u32> {
    let n = params.size as usize;
    let pts = field_points(params, seed);
    let nb = ((pts.len() as f64).sqrt().ceil() as usize).clamp(1, n);
    let bsize = n.div_ceil(nb);
    let nb = n.div_ceil(bsize);
    // Candidate lists per bucket, flattened.
    let mut cand_start = Vec::with_capacity(nb * nb + 1);
    let mut cand: Vec<u32> = Vec::new();
    for by in 0..nb {
        for bx in 0..nb {
            let (x0, y0) = ((bx * bsize) as f32 + 0.5, (by * bsize) as f32 + 0.5);
            let (x1, y1) = (
                (((bx + 1) * bsize).min(n)) as f32 - 0.5,
                (((by + 1) * bsize).min(n)) as f32 - 0.5,
            );
            let near = |p: &[f32; 2]| {
                let dx = (x0 - p[0]).max(0.0).max(p[0] - x1);
                let dy = (y0 - p[1]).max(0.0).max(p[1] - y1);
                dx * dx + dy * dy
            };
            let far = |p: &[f32; 2]| {
                let dx = (p[0] - x0).abs().max((p[0] - x1).abs());
                let dy = (p[1] - y0).abs().max((p[1] - y1).abs());
                dx * dx + dy * dy
            };
            let bound = pts.iter().map(far).fold(f32::INFINITY, f32::min);
            cand_start.push(cand.len());
            cand.extend((0..pts.len() as u32).filter(|&i| near(&pts[i as usize]) <= bound));
        }
    }
    cand_start.push(cand.len());
    let mut out = vec![0u32; n * n];
    out.par_chunks_mut(n).enumerate().for_each(|(iy, row)| {
        let y = iy as f32 + 0.5;
        let by = iy / bsize;
        for (ix, o) in row.iter_mut().enumerate() {
            let x = ix as f32 + 0.5;
            let b = by * nb + ix / bsize;
            let mut best = (f32::INFINITY, 0u32);
            for &pi in &cand[cand_start[b]..cand_start[b + 1]] {
                let p = pts[pi as usize];
                let d = (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y);
                if d < best.0 || (d == best.0 && pi < best.1) {
                    best = (d, pi);
                }
            }
            *o = best.1;
        }
    });
    out
}

fn height(r: &mut Pcg64Mcg, h: super::HeightRange) -> f32 {
    h.0 + (h.1 - h.0).max(0.0) * r.random::<f32>()
}

/// Two independent standard normals (Box–Muller; u1 in (0, 1]).
fn gaussian_pair(r: &mut Pcg64Mcg) -> (f64, f64) {
    let u1 = 1.0 - r.random::<f64>();
    let u2 = r.random::<f64>();
    let rad = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
    (rad * c, rad * s)
}

/// Objects, field by field in parallel: each Voronoi field has its own random stream (seeded
/// by the map seed and the field id), so the result does not depend on the thread count.
/// Uniform sparse objects (orchard, beach) are drawn tile by tile; clustered ones (forest
/// trees, crops) are Gaussian blobs around random centres inside the field, kept only where
/// they land on an empty tile of the same kind and field.
fn place_objects(params: &TerrainParams, seed: u64, data: &mut MapData) {
    let n = params.size as usize;
    let nf = data
        .fields
        .iter()
        .copied()
        .max()
        .map_or(0, |m| m as usize + 1);
    // Counting sort of the cells by field.
    let mut start = vec![0usize; nf + 1];
    for &f in &data.fields {
        start[f as usize + 1] += 1;
    }
    for i in 0..nf {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut order = vec![0u32; n * n];
    let mut local = vec![0u32; n * n];
    for (cell, &f) in data.fields.iter().enumerate() {
        let k = &mut fill[f as usize];
        order[*k] = cell as u32;
        local[cell] = (*k - start[f as usize]) as u32;
        *k += 1;
    }
    let kinds = &data.kinds;
    let fields = &data.fields;
    let per_field: Vec<Vec<ObstacleData>> = (0..nf)
        .into_par_iter()
        .map(|f| {
            let cells = &order[start[f]..start[f + 1]];
            let mut r = rng(seed ^ SALT_OBJECTS, f as u64 + 1);
            let mut out = Vec::new();
            let mut taken = vec![false; cells.len()];
            for (li, &cell) in cells.iter().enumerate() {
                let k = kinds[cell as usize];
                if k == TerrainKind::Orchard as u8 {
                    if r.random::<f64>() < params.orchard_density {
                        let (kind, h) = if r.random::<f64>() < params.apple_fraction {
                            (ObstacleKind::AppleTree, params.apple_tree_height_m)
                        } else if r.random::<bool>() {
                            (ObstacleKind::Stump, params.stump_height_m)
                        } else {
                            (ObstacleKind::Rock, params.rock_height_m)
                        };
                        out.push(ObstacleData {
                            cell,
                            kind,
                            height: height(&mut r, h),
                        });
                        taken[li] = true;
                    }
                } else if k == TerrainKind::Sand as u8 && r.random::<f64>() < params.banana_density
                {
                    let h = height(&mut r, params.banana_tree_height_m);
                    out.push(ObstacleData {
                        cell,
                        kind: ObstacleKind::BananaTree,
                        height: h,
                    });
                    taken[li] = true;
                }
            }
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
                let own: Vec<u32> = cells
                    .iter()
                    .copied()
                    .filter(|&c| kinds[c as usize] == tk as u8)
                    .collect();
                if own.is_empty() || density <= 0.0 {
                    continue;
                }
                let sigma = sigma.max(0.5);
                let blob_area = std::f64::consts::TAU * sigma * sigma;
                let n_blobs = ((own.len() as f64 / blob_area).ceil() as usize).max(1);
                let centres: Vec<u32> = (0..n_blobs)
                    .map(|_| own[r.random_range(0..own.len())])
                    .collect();
                let target = (density.min(1.0) * own.len() as f64).round() as usize;
                let mut placed = 0usize;
                let mut attempts = 0usize;
                while placed < target && attempts < target * 4 + 16 {
                    attempts += 1;
                    let c = centres[r.random_range(0..centres.len())] as usize;
                    let (gx, gy) = gaussian_pair(&mut r);
                    let cx = (c % n) as f64 + 0.5 + sigma * gx;
                    let cy = (c / n) as f64 + 0.5 + sigma * gy;
                    if cx < 0.0 || cy < 0.0 || cx >= n as f64 || cy >= n as f64 {
                        continue;
                    }
                    let cell = cy as usize * n + cx as usize;
                    if kinds[cell] != tk as u8 || fields[cell] as usize != f {
                        continue;
                    }
                    let li = local[cell] as usize;
                    if taken[li] {
                        continue;
                    }
                    taken[li] = true;
                    out.push(ObstacleData {
                        cell: cell as u32,
                        kind: ok,
                        height: height(&mut r, hr),
                    });
                    placed += 1;
                }
            }
            out
        })
        .collect();
    for list in per_field {
        for o in list {
            data.cell_obstacle[o.cell as usize] = data.obstacles.len() as u32;
            data.obstacles.push(o);
        }
    }
}
