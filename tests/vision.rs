//! The base image, the downward camera and `engine render`.
mod common;
use common::*;
use deadstick::prelude::*;
use deadstick::scenario::Scenario;
use deadstick::terrain::TerrainParams;
use deadstick::vision::{CameraImage, render_base, render_frame, view_side_m};

fn split_map(west: TerrainKind, east: TerrainKind, north: Option<TerrainKind>) -> MapGrid {
    let size = 32u32;
    let mut g = flat_map(size, west, &[]).into_data();
    for y in 0..size {
        for x in 0..size {
            let c = (y * size + x) as usize;
            if x >= size / 2 {
                g.kinds[c] = east as u8;
            }
            match north {
                Some(k) if y >= size / 2 => g.kinds[c] = k as u8,
                _ => {}
            }
        }
    }
    MapGrid::new(
        "split",
        3,
        &TerrainParams {
            size,
            ..Default::default()
        },
        g,
    )
}

fn mean_rgb(px: &[u8], w: usize, x0: usize, x1: usize, y0: usize, y1: usize) -> [f32; 3] {
    let mut s = [0f32; 3];
    let mut n = 0.0;
    for y in y0..y1 {
        for x in x0..x1 {
            for c in 0..3 {
                s[c] += px[(y * w + x) * 3 + c] as f32;
            }
            n += 1.0;
        }
    }
    s.map(|v| v / n)
}

#[test]
fn base_image_is_16_px_per_tile_and_deterministic() {
    let g = split_map(TerrainKind::Water, TerrainKind::Grass, None);
    let a = render_base(&g, 16);
    assert_eq!(a.size_px, 512);
    assert_eq!(a.full.len(), 512 * 512 * 3);
    assert_eq!(a.m_per_px, 1.0);
    let b = render_base(&g, 16);
    assert_eq!(a.full, b.full);
    // West half blue, east half green, in the image itself.
    let w = mean_rgb(&a.full, 512, 0, 256, 0, 512);
    let e = mean_rgb(&a.full, 512, 256, 512, 0, 512);
    assert!(w[2] > w[1] && w[2] > w[0], "west is water: {w:?}");
    assert!(e[1] > e[0] && e[1] > e[2], "east is grass: {e:?}");
}

#[test]
fn the_camera_sees_a_square_of_side_z_tan_fov_north_up() {
    // West water, east grass, north half forest.
    let g = split_map(
        TerrainKind::Water,
        TerrainKind::Grass,
        Some(TerrainKind::Forest),
    );
    let base = render_base(&g, 16);
    // At the map centre (256, 256) m, from 110.85 m the 30° camera sees 64 m: half of each.
    let z = 64.0 / 30f32.to_radians().tan();
    assert!((view_side_m(z, 30.0) - 64.0).abs() < 1e-3);
    let mut f = Vec::new();
    render_frame(
        &base,
        &g,
        Vec2::new(256.0, 256.0),
        z,
        30.0,
        64,
        64,
        &[],
        &mut f,
    );
    assert_eq!(f.len(), 64 * 64 * 3);
    let top = mean_rgb(&f, 64, 0, 64, 0, 32);
    let sw = mean_rgb(&f, 64, 0, 32, 32, 64);
    let se = mean_rgb(&f, 64, 32, 64, 32, 64);
    let forest = TerrainKind::Forest.colour();
    assert!(
        (top[1] - forest[1] as f32).abs() < 40.0 && top[1] < 130.0,
        "north (top rows) is forest: {top:?}"
    );
    assert!(sw[2] > sw[1], "south-west is water: {sw:?}");
    assert!(
        se[1] > se[2] && se[1] > 130.0,
        "south-east is grass: {se:?}"
    );
    // One metre per pixel here: the frame is the base image's 64 × 64 window exactly.
    for j in 0..64 {
        for i in 0..64 {
            let src = ((224 + j) * 512 + (224 + i)) * 3;
            assert_eq!(
                &f[(j * 64 + i) * 3..(j * 64 + i) * 3 + 3],
                &base.full[src..src + 3]
            );
        }
    }
}

#[test]
fn off_the_map_is_black_and_frames_have_the_requested_size() {
    let g = split_map(TerrainKind::Grass, TerrainKind::Grass, None);
    let base = render_base(&g, 16);
    let mut f = Vec::new();
    render_frame(
        &base,
        &g,
        Vec2::new(0.0, 0.0),
        1000.0,
        30.0,
        800,
        600,
        &[],
        &mut f,
    );
    assert_eq!(f.len(), 800 * 600 * 3);
    // Centred on the map's south-west corner: only the frame's north-east quarter is on it.
    assert_eq!(
        &f[0..3],
        &[0, 0, 0],
        "north-west of the corner is off the map"
    );
    let sw = (599 * 800) * 3;
    assert_eq!(&f[sw..sw + 3], &[0, 0, 0], "south-west is off the map");
    let ne = 799 * 3;
    assert!(f[ne + 1] > 0, "north-east is on the map");
}

#[test]
fn a_destroyed_crop_is_gone_from_that_aircraft_view_only() {
    let g = flat_map(32, TerrainKind::Crops, &[(10, 10, ObstacleKind::Crop, 1.2)]);
    let g = MapGrid::new(
        "crop",
        1,
        &TerrainParams {
            size: 32,
            ..Default::default()
        },
        g.into_data(),
    );
    let base = render_base(&g, 16);
    let centre = g.tile_centre(10, 10);
    let z = 32.0 / 30f32.to_radians().tan();
    let (mut seen, mut gone) = (Vec::new(), Vec::new());
    render_frame(&base, &g, centre, z, 30.0, 32, 32, &[], &mut seen);
    render_frame(&base, &g, centre, z, 30.0, 32, 32, &[0], &mut gone);
    let mid = (16 * 32 + 16) * 3;
    assert_ne!(
        &seen[mid..mid + 3],
        &gone[mid..mid + 3],
        "the crop sprite is drawn"
    );
    // Frame pixel (16, 16) looks at (168.5, 167.5) m: base pixel column 168, row 512 - 167.5.
    let py = (32 * 16 - (10 * 16 + 8)) * 512 + 10 * 16 + 8;
    assert_eq!(
        &gone[mid..mid + 3],
        &base.ground[py * 3..py * 3 + 3],
        "bare ground where the crop was"
    );
    // Outside the crop's tile nothing changes.
    assert_eq!(&seen[0..3], &gone[0..3]);
}

#[test]
fn camera_aircraft_get_a_frame_every_step() {
    // default.ron with 3 scripted aircraft carrying a 96 × 64 camera.
    let text = include_str!("fixtures/vision_camera3.ron");
    let s = Scenario::from_str_named(text, std::path::Path::new("cam.ron")).expect("valid");
    let mut app =
        deadstick::app::build_app(&s, &deadstick::app::RunOptions::single(1)).expect("app");
    app.update();
    let w = app.world_mut();
    let mut q = w.query::<&CameraImage>();
    let frames: Vec<&CameraImage> = q.iter(w).collect();
    assert_eq!(frames.len(), 3, "only the camera group has frames");
    for f in frames {
        assert_eq!((f.width, f.height, f.pixels.len()), (96, 64, 96 * 64 * 3));
        assert!(f.pixels.iter().any(|&b| b > 0));
    }
}

#[test]
fn engine_render_writes_pngs_of_the_right_sizes() {
    let out = common::scratch("render", "pngs", false);
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_engine"))
        .args([
            "render",
            "scenarios/default.ron",
            "--aircraft",
            "3",
            "--step",
            "20",
            "--out",
        ])
        .arg(&out)
        .status()
        .expect("engine runs");
    assert!(st.success());
    for (name, size) in [
        ("base.png", 4096),
        ("map.png", 1024),
        ("camera_a3_s20.png", 800),
    ] {
        let img = image::open(out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!((img.width(), img.height()), (size, size), "{name}");
    }
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_engine"))
        .args([
            "render",
            "scenarios/default.ron",
            "--aircraft",
            "100000",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("engine runs");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("out of range"));
}
