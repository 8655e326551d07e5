//! What an aircraft sees: the base image of a map and the downward camera (PAPER §3).
//!
//! [`render_base`] tiles the procedural 16 × 16 terrain textures onto a map (16 pixels per
//! tile by default, so a 256 × 256 map of 16 m tiles is a 4096 × 4096 RGB image at 1 m per
//! pixel) and draws the object sprites over it; it also keeps the image without objects, from
//! which a crop an aircraft destroyed is repainted in that aircraft's view only.
//!
//! [`render_frame`] cuts a camera frame out of a base image: a level, downward camera with a
//! field of view θ sees a square of side z · tan θ centred on the aircraft (the paper's crop),
//! north up, resampled (nearest neighbour) to the requested size. It never re-renders the base
//! image: one frame is a table-driven copy.
//!
//! [`VisionPlugin`] builds the base images of the maps that camera-carrying aircraft fly on
//! ([`BaseImages`]) and renders their [`CameraImage`] in `SimSystems::Observe`, where
//! controllers read it.

pub mod textures;

use crate::aircraft::{Active, PosX, PosY, PosZ};
use crate::health::DestroyedCrops;
use crate::sim::{SimClock, SimSchedule, SimSystems};
use crate::terrain::{MapGrid, MapId, TerrainKind};
use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;
use glam::Vec2;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use textures::{TEX, VARIANTS, object_sprite, terrain_texture};

/// Largest base image side, pixels (a bigger map gets fewer pixels per tile).
pub const MAX_BASE_PX: u32 = 8192;

/// A rendered map: RGB, row 0 is the north edge.
#[derive(Clone, Debug)]
pub struct BaseImage {
    /// Side, pixels.
    pub size_px: u32,
    /// Pixels per tile.
    pub tile_px: u32,
    /// Metres per pixel.
    pub m_per_px: f32,
    /// Map side, m.
    pub extent: f32,
    /// With objects.
    pub full: Vec<u8>,
    /// Terrain only (to repaint destroyed crops).
    pub ground: Vec<u8>,
}

/// Pixels per tile for a map of `size` tiles: 16, fewer if the image would exceed
/// [`MAX_BASE_PX`].
pub fn tile_px_for(size: u32) -> u32 {
    (MAX_BASE_PX / size.max(1)).clamp(1, TEX as u32)
}

/// Renders the base image of a map (deterministic in the map's seed; rows in parallel).
pub fn render_base(grid: &MapGrid, tile_px: u32) -> BaseImage {
    let tile_px = tile_px.clamp(1, TEX as u32);
    let n = grid.size;
    let size_px = n * tile_px;
    let seed = grid.seed;
    let tex: Vec<Vec<textures::Texture>> = TerrainKind::ALL
        .iter()
        .map(|&k| (0..VARIANTS).map(|v| terrain_texture(k, v, seed)).collect())
        .collect();
    let row_bytes = size_px as usize * 3;
    let mut ground = vec![0u8; row_bytes * size_px as usize];
    ground
        .par_chunks_mut(row_bytes)
        .enumerate()
        .for_each(|(py, row)| {
            let ty = n - 1 - py as u32 / tile_px;
            let sy = (py as u32 % tile_px) * TEX as u32 / tile_px;
            for tx in 0..n {
                let cell = (ty * n + tx) as usize;
                let kind = grid.data.kinds[cell] as usize;
                let v = (textures::hash(seed ^ cell as u64) % VARIANTS as u64) as usize;
                let t = &tex[kind.min(5)][v];
                for sx in 0..tile_px {
                    let px = (tx * tile_px + sx) as usize;
                    let c = t[sy as usize * TEX + (sx * TEX as u32 / tile_px) as usize];
                    row[px * 3..px * 3 + 3].copy_from_slice(&c);
                }
            }
        });
    let mut full = ground.clone();
    let sprites: Vec<textures::Sprite> = (0..6u8)
        .map(|k| object_sprite(obstacle_kind(k), seed))
        .collect();
    for o in &grid.data.obstacles {
        let (tx, ty) = (o.cell % n, o.cell / n);
        let sprite = &sprites[o.kind as usize];
        paint_sprite(
            &mut full,
            size_px,
            tx * tile_px,
            (n - 1 - ty) * tile_px,
            tile_px,
            sprite,
        );
    }
    BaseImage {
        size_px,
        tile_px,
        m_per_px: grid.tile_m / tile_px as f32,
        extent: grid.extent,
        full,
        ground,
    }
}

fn obstacle_kind(k: u8) -> crate::terrain::ObstacleKind {
    use crate::terrain::ObstacleKind::*;
    [AppleTree, Stump, Rock, Crop, ForestTree, BananaTree][k as usize % 6]
}

fn paint_sprite(
    img: &mut [u8],
    size_px: u32,
    x0: u32,
    y0: u32,
    tile_px: u32,
    sprite: &textures::Sprite,
) {
    for sy in 0..tile_px {
        for sx in 0..tile_px {
            let s = sprite
                [(sy * TEX as u32 / tile_px) as usize * TEX + (sx * TEX as u32 / tile_px) as usize];
            if s[3] == 0 {
                continue;
            }
            let i = (((y0 + sy) * size_px + x0 + sx) * 3) as usize;
            img[i..i + 3].copy_from_slice(&s[..3]);
        }
    }
}

impl BaseImage {
    /// The image with objects as an `image` buffer (for PNG output).
    pub fn to_rgb_image(&self) -> image::RgbImage {
        image::RgbImage::from_raw(self.size_px, self.size_px, self.full.clone())
            .expect("size matches")
    }
}

/// A camera as a scenario asks for it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSpec {
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Field of view θ, degrees: the ground square seen has side z · tan θ.
    pub fov_deg: f32,
    /// Render every this many steps.
    pub every_steps: u32,
}

impl Default for CameraSpec {
    fn default() -> Self {
        CameraSpec {
            width: 800,
            height: 800,
            fov_deg: 30.0,
            every_steps: 1,
        }
    }
}

/// An aircraft's camera (its settings).
#[derive(Component, Clone, Debug, PartialEq)]
pub struct Camera(pub CameraSpec);

/// The aircraft's latest camera frame (RGB, row 0 north).
#[derive(Component, Clone, Debug, Default, PartialEq)]
pub struct CameraImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Step it was rendered at.
    pub step: u64,
    /// RGB bytes.
    pub pixels: Vec<u8>,
}

/// Ground width seen by a camera at height `z` (m), metres (at least one metre). The height of
/// the view is this times the frame's height / width (square pixels).
pub fn view_side_m(z: f32, fov_deg: f32) -> f32 {
    (z * fov_deg.to_radians().tan()).max(1.0)
}

/// Renders one frame of a camera at `centre` (m), height `z`, into `out` (RGB, `w × h`).
/// Crops in `destroyed` (obstacle indices of `grid`) are painted as bare ground.
#[allow(clippy::too_many_arguments)]
pub fn render_frame(
    base: &BaseImage,
    grid: &MapGrid,
    centre: Vec2,
    z: f32,
    fov_deg: f32,
    w: u32,
    h: u32,
    destroyed: &[u32],
    out: &mut Vec<u8>,
) {
    let (w, h) = (w.max(1) as usize, h.max(1) as usize);
    out.clear();
    out.resize(w * h * 3, 0);
    let side = view_side_m(z, fov_deg);
    let side_y = side * h as f32 / w as f32;
    let inv = 1.0 / base.m_per_px;
    let size = base.size_px as i64;
    // Source column per output column (-1: off the map).
    let cols: Vec<i64> = (0..w)
        .map(|i| {
            let x = centre.x + ((i as f32 + 0.5) / w as f32 - 0.5) * side;
            let px = (x * inv).floor() as i64;
            if px >= 0 && px < size { px } else { -1 }
        })
        .collect();
    let row_of = |j: usize| -> i64 {
        let y = centre.y - ((j as f32 + 0.5) / h as f32 - 0.5) * side_y;
        let py = ((base.extent - y) * inv).floor() as i64;
        if py >= 0 && py < size { py } else { -1 }
    };
    let copy_row = |src: &[u8], py: i64, dst: &mut [u8]| {
        let row = &src[(py * size * 3) as usize..((py + 1) * size * 3) as usize];
        for (i, &px) in cols.iter().enumerate() {
            if px >= 0 {
                let s = px as usize * 3;
                dst[i * 3..i * 3 + 3].copy_from_slice(&row[s..s + 3]);
            }
        }
    };
    let mut prev: Option<(i64, usize)> = None;
    for j in 0..h {
        let py = row_of(j);
        if py < 0 {
            continue;
        }
        if let Some((ppy, pj)) = prev
            && ppy == py
        {
            out.copy_within(pj * w * 3..(pj + 1) * w * 3, j * w * 3);
        } else {
            copy_row(&base.full, py, &mut out[j * w * 3..(j + 1) * w * 3]);
        }
        prev = Some((py, j));
    }
    // Destroyed crops: this aircraft sees bare ground where they were.
    let (half, half_y) = (side * 0.5, side_y * 0.5);
    for &oi in destroyed {
        let Some(o) = grid.data.obstacles.get(oi as usize) else {
            continue;
        };
        let n = grid.size;
        let t = grid.tile_centre(o.cell % n, o.cell / n);
        let r = grid.tile_m * 0.5;
        if (t.x - centre.x).abs() > half + r || (t.y - centre.y).abs() > half_y + r {
            continue;
        }
        for j in 0..h {
            let y = centre.y - ((j as f32 + 0.5) / h as f32 - 0.5) * side_y;
            if (y - t.y).abs() > r {
                continue;
            }
            let py = row_of(j);
            if py < 0 {
                continue;
            }
            let row = &base.ground[(py * size * 3) as usize..((py + 1) * size * 3) as usize];
            for (i, &px) in cols.iter().enumerate() {
                let x = centre.x + ((i as f32 + 0.5) / w as f32 - 0.5) * side;
                if px >= 0 && (x - t.x).abs() <= r {
                    let s = px as usize * 3;
                    let d = (j * w + i) * 3;
                    out[d..d + 3].copy_from_slice(&row[s..s + 3]);
                }
            }
        }
    }
}

/// Base images of the maps camera aircraft fly on, by map id.
#[derive(Resource, Clone, Debug, Default)]
pub struct BaseImages(pub Vec<Option<Arc<BaseImage>>>);

/// Renders the camera frames in `SimSystems::Observe`.
#[derive(Default)]
pub struct VisionPlugin;

impl Plugin for VisionPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<BaseImages>();
        app.add_systems(SimSchedule, render_cameras.in_set(SimSystems::Observe));
    }
}

/// Builds the base images of the given maps (those with camera aircraft) into the world.
pub fn prepare_base_images(world: &mut World, maps: &[u16]) {
    let mut q = world.query::<(&MapId, &MapGrid)>();
    let grids: Vec<(u16, MapGrid)> = q
        .iter(world)
        .filter(|(id, _)| maps.contains(&id.0))
        .map(|(id, g)| (id.0, g.clone()))
        .collect();
    let built: Vec<(u16, BaseImage)> = grids
        .par_iter()
        .map(|(id, g)| (*id, render_base(g, tile_px_for(g.size))))
        .collect();
    let mut res = world.get_resource_or_init::<BaseImages>();
    for (id, img) in built {
        let i = id as usize;
        if res.0.len() <= i {
            res.0.resize(i + 1, None);
        }
        res.0[i] = Some(Arc::new(img));
    }
}

/// Renders the frame of every active camera aircraft whose turn it is.
#[allow(clippy::type_complexity)]
pub fn render_cameras(
    clock: Res<SimClock>,
    bases: Res<BaseImages>,
    maps: Query<(&MapId, &MapGrid)>,
    mut q: Query<
        (
            &PosX,
            &PosY,
            &PosZ,
            &MapId,
            &Camera,
            &DestroyedCrops,
            &mut CameraImage,
        ),
        With<Active>,
    >,
) {
    if bases.0.is_empty() {
        return;
    }
    let grids: Vec<(MapId, &MapGrid)> = maps.iter().map(|(i, g)| (*i, g)).collect();
    q.par_iter_mut()
        .for_each(|(x, y, z, map, cam, crops, mut img)| {
            let every = cam.0.every_steps.max(1) as u64;
            if !clock.step.is_multiple_of(every) && !img.pixels.is_empty() {
                return;
            }
            let Some(Some(base)) = bases.0.get(map.0 as usize) else {
                return;
            };
            let Some((_, grid)) = grids.iter().find(|(i, _)| i == map) else {
                return;
            };
            let img = &mut *img;
            render_frame(
                base,
                grid,
                Vec2::new(x.0, y.0),
                z.0,
                cam.0.fov_deg,
                cam.0.width,
                cam.0.height,
                &crops.0,
                &mut img.pixels,
            );
            img.width = cam.0.width;
            img.height = cam.0.height;
            img.step = clock.step;
        });
}
