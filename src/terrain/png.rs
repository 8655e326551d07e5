//! The map as a PNG: terrain colours, obstacles as dots, the target field shaded and the goal
//! as a red cross. Used by `engine map FILE --png PATH`.

use super::MapGrid;
use glam::Vec2;
use image::{Rgb, RgbImage};

/// Renders `grid` at `scale` pixels per tile. `goal` (m) is drawn as a cross and its field is
/// outlined. Image row 0 is the map's top (largest y), so north is up.
pub fn render_map(grid: &MapGrid, scale: u32, goal: Option<Vec2>) -> RgbImage {
    let n = grid.size;
    let s = scale.max(1);
    let mut img = RgbImage::new(n * s, n * s);
    let goal_field = goal.map(|g| grid.field_at(g.x, g.y));
    for ty in 0..n {
        for tx in 0..n {
            let cell = (ty * n + tx) as usize;
            let kind = super::TerrainKind::from_u8(grid.data.kinds[cell]);
            let mut c = kind.colour();
            let in_goal_field =
                goal_field == Some(grid.data.fields[cell]) && kind == super::TerrainKind::Grass;
            if in_goal_field {
                c = [c[0].saturating_add(40), c[1].saturating_add(40), c[2]];
            }
            let py0 = (n - 1 - ty) * s;
            for py in py0..py0 + s {
                for px in tx * s..tx * s + s {
                    img.put_pixel(px, py, Rgb(c));
                }
            }
            if let Some(o) = grid.obstacle_in(cell) {
                let oc = o.kind.colour();
                let r = (s / 3).max(1);
                let (cx, cy) = (tx * s + s / 2, py0 + s / 2);
                for py in cy.saturating_sub(r)..(cy + r).min(n * s) {
                    for px in cx.saturating_sub(r)..(cx + r).min(n * s) {
                        img.put_pixel(px, py, Rgb(oc));
                    }
                }
            }
        }
    }
    if let Some(g) = goal {
        let px = (g.x * grid.inv_tile * s as f32) as i64;
        let py = ((n * s) as f32 - g.y * grid.inv_tile * s as f32) as i64;
        let arm = (3 * s) as i64;
        for d in -arm..=arm {
            for w in -1..=1 {
                for (x, y) in [(px + d, py + w), (px + w, py + d)] {
                    if x >= 0 && y >= 0 && (x as u32) < n * s && (y as u32) < n * s {
                        img.put_pixel(x as u32, y as u32, Rgb([220, 20, 20]));
                    }
                }
            }
        }
    }
    img
}

/// Encodes an image as PNG bytes.
pub fn encode_png(img: &RgbImage) -> Result<Vec<u8>, image::ImageError> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)?;
    Ok(out.into_inner())
}

/// Draws each path (points in m, consecutive points joined by straight lines) over a map
/// image made by [`render_map`] at `scale`, path `k` in its own colour; pixels off the image
/// are skipped.
pub fn draw_paths(
    img: &mut RgbImage,
    grid: &MapGrid,
    scale: u32,
    paths: impl IntoIterator<Item = Vec<Vec2>>,
) {
    let size = img.height() as f32;
    let px_per_m = grid.inv_tile * scale.max(1) as f32;
    let to_px = |p: Vec2| (p.x * px_per_m, size - p.y * px_per_m);
    for (k, path) in paths.into_iter().enumerate() {
        let c = [
            255,
            (40 + (k * 37) % 180) as u8,
            (200 - (k * 53) % 160) as u8,
        ];
        for w in path.windows(2) {
            let (a, b) = (to_px(w[0]), to_px(w[1]));
            let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as i32).max(1);
            for i in 0..=n {
                let t = i as f32 / n as f32;
                let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
                if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
                    img.put_pixel(x as u32, y as u32, Rgb(c));
                }
            }
        }
    }
}
