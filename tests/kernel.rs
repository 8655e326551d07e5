//! Facts of the glide kernel (PAPER §2).
use deadstick::aircraft::dynamics::{
    GlideParams, GliderState, Phase, SinkModel, clamp_bank, sin_cos_small, step,
};
use glam::{Vec2, Vec3};
use proptest::prelude::*;

fn air(theta: f32) -> GliderState {
    GliderState::new(Vec3::new(2000.0, 2000.0, 900.0), theta)
}

#[test]
fn standard_rate_turn_at_15_degrees_bank() {
    let p = GlideParams::default();
    let mut s = air(0.0);
    let bank = 15f32.to_radians();
    for _ in 0..10 {
        s = step(&s, bank, &p, 1.0, 1.0);
    }
    let turned = s.heading().to_degrees();
    assert!(
        (turned - 30.0).abs() < 1e-3,
        "10 s at 15° bank turned {turned}°, expected 30°"
    );
}

#[test]
fn sink_and_advance_per_step() {
    let p = GlideParams::default();
    let s0 = air(0.3);
    let s1 = step(&s0, 0.0, &p, 1.0, 1.0);
    assert!((s0.pos.z - s1.pos.z - 3.85).abs() < 1e-4);
    let d = (s1.pos.truncate() - s0.pos.truncate()).length();
    assert!((d - 35.0).abs() < 1e-3, "moved {d} m in 1 s");
    let dir = (s1.pos.truncate() - s0.pos.truncate()) / d;
    assert!(
        (dir - Vec2::new(0.3f32.cos(), 0.3f32.sin())).length() < 1e-5,
        "position uses the start heading"
    );
    assert_eq!(s1.prev, s0.pos);
}

#[test]
fn bank_is_clamped_to_the_limit() {
    let p = GlideParams::default();
    let a = step(&air(0.0), 1.2, &p, 1.0, 1.0);
    let b = step(&air(0.0), 30f32.to_radians(), &p, 1.0, 1.0);
    assert_eq!(a.pos, b.pos);
    assert!((a.bank - 30f32.to_radians()).abs() < 1e-7);
    assert_eq!(clamp_bank(f32::NAN, 0.5), 0.0);
    assert_eq!(clamp_bank(-3.0, 0.5), -0.5);
}

#[test]
fn touchdown_is_interpolated_and_roll_stops_after_v2_over_2a() {
    let p = GlideParams::default();
    let mut s = GliderState::new(Vec3::new(1000.0, 1000.0, 1.925), 0.0);
    s = step(&s, 0.0, &p, 1.0, 1.0);
    assert_eq!(s.phase, Phase::Rolling);
    assert_eq!(s.pos.z, 0.0);
    assert!(
        (s.pos.x - 1017.5).abs() < 1e-3,
        "touched down half-way: {}",
        s.pos.x
    );
    let x0 = s.pos.x;
    let mut n = 0;
    while s.phase == Phase::Rolling {
        s = step(&s, 0.3, &p, 1.0, 1.0);
        n += 1;
        assert!(n < 100);
    }
    let roll = s.pos.x - x0;
    assert!((roll - 35.0 * 35.0 / 5.0).abs() < 1e-2, "roll {roll} m");
    assert_eq!(s.phase, Phase::Stopped);
    // Rougher surface, shorter roll.
    let mut r = GliderState::new(Vec3::new(0.0, 0.0, 1.0), 0.0);
    r = step(&r, 0.0, &p, 1.0, 1.0);
    let start = r.pos.x;
    while r.phase == Phase::Rolling {
        r = step(&r, 0.0, &p, 1.6, 1.0);
    }
    assert!(r.pos.x - start < roll * 0.7);
}

#[test]
fn wind_moves_the_track_not_the_heading() {
    let p = GlideParams {
        wind: Vec2::new(0.0, 10.0),
        ..Default::default()
    };
    let s1 = step(&air(0.0), 0.0, &p, 1.0, 1.0);
    assert!((s1.pos.y - 2010.0).abs() < 1e-3);
    assert!(s1.heading().abs() < 1e-6);
}

#[test]
fn load_factor_sink_grows_with_bank() {
    let p = GlideParams {
        sink_model: SinkModel::LoadFactor,
        ..Default::default()
    };
    let lvl = step(&air(0.0), 0.0, &p, 1.0, 1.0);
    let turn = step(&air(0.0), 30f32.to_radians(), &p, 1.0, 1.0);
    let expect = 3.85 / 30f32.to_radians().cos().powf(1.5);
    assert!((900.0 - lvl.pos.z - 3.85).abs() < 1e-4);
    assert!((900.0 - turn.pos.z - expect).abs() < 1e-3);
}

proptest! {
    #[test]
    fn small_angle_sin_cos_matches_std(a in -0.5f32..0.5) {
        let (s, c) = sin_cos_small(a);
        prop_assert!((s - a.sin()).abs() < 2e-7);
        prop_assert!((c - a.cos()).abs() < 2e-7);
    }

    #[test]
    fn heading_stays_unit_and_turn_is_exact(theta in -3.1f32..3.1, bank in -0.6f32..0.6, steps in 1usize..230) {
        let p = GlideParams::default();
        let mut s = air(theta);
        for _ in 0..steps {
            s = step(&s, bank, &p, 1.0, 1.0);
        }
        prop_assert!((s.dir.length() - 1.0).abs() < 1e-4);
        let b = bank.clamp(-p.bank_limit, p.bank_limit);
        let expect = theta + 0.2 * b * steps as f32;
        let err = (s.heading() - expect).rem_euclid(std::f32::consts::TAU);
        let err = err.min(std::f32::consts::TAU - err);
        prop_assert!(err < 2e-3, "heading error {}", err);
    }
}

/// The batch kernel (vectorised lanes plus scalar fix-ups) gives exactly what the scalar
/// kernel gives, aircraft by aircraft, through touchdown and roll-out.
#[test]
fn batch_lanes_match_the_scalar_kernel() {
    use deadstick::aircraft::lanes::{LaneCtx, Lanes, advance};
    use deadstick::aircraft::{ControlInput, GlideAux, StepFlags, Surface};
    let p = GlideParams::default();
    let n = 64;
    let size = 64u32;
    let kinds: Vec<u32> = (0..size * size).map(|i| i % 5).collect();
    let ctx = LaneCtx {
        params: &p,
        dt: 1.0,
        ceiling: 12.0,
        extent: size as f32 * 16.0,
        z_max: 1024.0,
        kinds: &kinds,
        size,
        inv_tile: 1.0 / 16.0,
    };
    let mut scalar: Vec<GliderState> = (0..n)
        .map(|i| {
            GliderState::new(
                Vec3::new(100.0 + 13.0 * i as f32, 500.0, 2.0 + 9.0 * i as f32),
                0.1 * i as f32,
            )
        })
        .collect();
    let cmd: Vec<ControlInput> = (0..n)
        .map(|i| ControlInput {
            bank: (i as f32 - 30.0) * 0.03,
        })
        .collect();
    let mut x: Vec<f32> = scalar.iter().map(|s| s.pos.x).collect();
    let mut y: Vec<f32> = scalar.iter().map(|s| s.pos.y).collect();
    let mut z: Vec<f32> = scalar.iter().map(|s| s.pos.z).collect();
    let mut dx: Vec<f32> = scalar.iter().map(|s| s.dir.x).collect();
    let mut dy: Vec<f32> = scalar.iter().map(|s| s.dir.y).collect();
    let mut phase = vec![Phase::Flying; n];
    let mut aux = vec![GlideAux::default(); n];
    let mut surface = vec![Surface(0); n];
    let mut flags = vec![StepFlags::empty(); n];
    let mut seen_low = false;
    for _ in 0..200 {
        let frictions: Vec<f32> = surface
            .iter()
            .map(|s| deadstick::terrain::ROLL_FRICTION[s.0 as usize])
            .collect();
        advance(
            &ctx,
            Lanes {
                x: &mut x,
                y: &mut y,
                z: &mut z,
                dx: &mut dx,
                dy: &mut dy,
                phase: &mut phase,
                aux: &mut aux,
                cmd: &cmd,
                surface: &mut surface,
                flags: &mut flags,
            },
        );
        for i in 0..n {
            scalar[i] = step(&scalar[i], cmd[i].bank, &p, frictions[i], 1.0);
            let s = scalar[i];
            assert_eq!(
                (x[i], y[i], z[i], dx[i], dy[i], phase[i]),
                (s.pos.x, s.pos.y, s.pos.z, s.dir.x, s.dir.y, s.phase),
                "aircraft {i}"
            );
            let f = flags[i];
            assert_eq!(f.contains(StepFlags::STOPPED), s.phase == Phase::Stopped);
            let out =
                !(s.pos.x >= 0.0 && s.pos.x < ctx.extent && s.pos.y >= 0.0 && s.pos.y < ctx.extent);
            assert_eq!(f.contains(StepFlags::OUT), out, "aircraft {i}");
            if s.phase != Phase::Flying {
                assert!(f.contains(StepFlags::LOW));
                seen_low = true;
            }
        }
    }
    assert!(seen_low);
}
