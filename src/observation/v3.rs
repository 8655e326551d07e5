//! Observation v3: observation v2 ([`super::v2`]) followed by the landing strip the aircraft
//! is to land on, so that a policy is told where and which way to touch down instead of
//! having to guess it from the field's geometry.
//!
//! The strip is the context's ([`v2::Context::strip`]): for a fixed goal the goal's own strip
//! with the most length to spare in the wind ([`crate::sites::goal_site`]), for a chosen
//! landing site that site. The scripted teacher of a v3 dataset flies the same strip.
//!
//! | entries | what |
//! |---|---|
//! | 0–79 | observation v2 |
//! | 80, 81 | the strip's threshold forward and to the left of the aircraft, m |
//! | 82, 83 | sin and cos of the landing course relative to the heading |
//! | 84 | the aircraft's position along the course from the threshold, m (negative before it) |
//! | 85 | its offset to the left of the extended centreline, m |
//! | 86 | the strip's usable length, m |
//! | 87 | the reach margin: height to spare on arrival by the reach model's air-mass Dubins path ([`crate::sites::reach_site`]), clamped to ±[`MARGIN_CAP_M`] (−[`MARGIN_CAP_M`] when the strip cannot hold the roll) |
//!
//! With no strip in the context the strip entries are 0 and the margin −[`MARGIN_CAP_M`].
//! Everything is a function of the aircraft's state and its context, so MBOP rebuilds it for
//! imagined states as it rebuilds v2.

use super::v2;
use crate::aircraft::dynamics::GliderState;
use crate::sites::{ReachOptions, reach_site};
use glam::{Vec2, Vec3};

/// Strip entries after the v2 observation.
pub const STRIP: usize = 8;
/// Observation size.
pub const DIM: usize = v2::DIM + STRIP;
/// Cap of the reach margin entry, m.
pub const MARGIN_CAP_M: f32 = 2000.0;

/// Names of the strip entries.
pub const STRIP_LAYOUT: [&str; STRIP] = [
    "strip_forward_m",
    "strip_left_m",
    "sin_course",
    "cos_course",
    "strip_along_m",
    "strip_cross_m",
    "strip_length_m",
    "reach_margin_m",
];

/// All entry names, in order.
pub fn layout() -> Vec<String> {
    let mut v = v2::layout();
    v.extend(STRIP_LAYOUT.iter().map(|s| s.to_string()));
    v
}

/// The observation at position (x, y, z) with heading θ (rad) and the previous applied bank.
pub fn observation(
    ctx: &v2::Context,
    x: f32,
    y: f32,
    z: f32,
    theta: f32,
    prev_bank: f32,
) -> [f32; DIM] {
    let mut o = [0f32; DIM];
    o[..v2::DIM].copy_from_slice(&v2::observation(ctx, x, y, z, theta, prev_bank));
    let t = &mut o[v2::DIM..];
    blank_strip(t);
    let Some(st) = ctx.strip else {
        return o;
    };
    let (s, c) = theta.sin_cos();
    let fwd = Vec2::new(c, s);
    let left = Vec2::new(-s, c);
    let p = Vec2::new(x, y);
    let thr = st.threshold();
    let u = st.dir();
    let n = Vec2::new(-u.y, u.x);
    let to = thr - p;
    t[0] = to.dot(fwd);
    t[1] = to.dot(left);
    // The course in the aircraft's frame.
    t[2] = u.dot(left);
    t[3] = u.dot(fwd);
    t[4] = (p - thr).dot(u);
    t[5] = (p - thr).dot(n);
    t[6] = st.length_m;
    let mut g = GliderState::new(Vec3::new(x, y, z), theta);
    g.bank = prev_bank;
    t[7] = reach_site(
        &g,
        &st,
        &ctx.params,
        st.kind.roll_friction(),
        &ReachOptions::default(),
        None,
    )
    .map_or(-MARGIN_CAP_M, |r| {
        r.margin_m.clamp(-MARGIN_CAP_M, MARGIN_CAP_M)
    });
    o
}

/// Writes the strip entries (`t`: the [`STRIP`] entries after v2) of a context with no
/// strip: 0, and the margin −[`MARGIN_CAP_M`].
pub fn blank_strip(t: &mut [f32]) {
    t[..STRIP].fill(0.0);
    t[STRIP - 1] = -MARGIN_CAP_M;
}

/// Finite bounds of every entry (see [`v2::bounds`]).
pub fn bounds(extent: f32, z_max: f32, bank_limit: f32, wind_max: f32) -> (Vec<f32>, Vec<f32>) {
    let (mut low, mut high) = v2::bounds(extent, z_max, bank_limit, wind_max);
    let far = 3.0 * extent;
    low.extend([-far, -far, -1.0, -1.0, -far, -far, 0.0, -MARGIN_CAP_M]);
    high.extend([far, far, 1.0, 1.0, far, far, far, MARGIN_CAP_M]);
    (low, high)
}

/// Appends the v3 observation (`v3`) or the v2 one of `state` (x, y, z, θ, previous bank)
/// to `out`.
pub fn observe_into(v3: bool, ctx: &v2::Context, state: [f32; 5], out: &mut Vec<f32>) {
    let [x, y, z, th, prev] = state;
    if v3 {
        out.extend_from_slice(&observation(ctx, x, y, z, th, prev));
    } else {
        out.extend_from_slice(&v2::observation(ctx, x, y, z, th, prev));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::terrain::{TerrainParams, generate};

    #[test]
    fn the_strip_entries_place_the_threshold_and_course_in_the_aircraft_frame() {
        let p = TerrainParams::default();
        let g = crate::terrain::MapGrid::new("t", 7, &p, generate(&p, 7));
        let params = crate::aircraft::dynamics::GlideParams::default();
        let poi = crate::scenario::resolve_goal(&g, &crate::scenario::GoalSpec::Poi).unwrap();
        let st = crate::sites::goal_site(&g, poi.pos, poi.field, &params, &Default::default())
            .expect("the PoI has a strip");
        let ctx = v2::Context::new(&g, poi.pos, poi.field, &params).with_strip(Some(st));
        let u = st.dir();
        // 1 000 m before the threshold on the centreline, flying the course, 400 m up.
        let q = st.threshold() - u * 1000.0;
        let th = u.y.atan2(u.x);
        let o = observation(&ctx, q.x, q.y, 400.0, th, 0.0);
        let t = &o[v2::DIM..];
        assert!((t[0] - 1000.0).abs() < 0.5 && t[1].abs() < 0.5, "{t:?}");
        assert!(t[2].abs() < 1e-5 && (t[3] - 1.0).abs() < 1e-5);
        assert!((t[4] + 1000.0).abs() < 0.5 && t[5].abs() < 0.5);
        assert_eq!(t[6], st.length_m);
        // 400 m up, 1 000 m out on a 1:9 glide: height to spare, and less of it lower down.
        let low = observation(&ctx, q.x, q.y, 150.0, th, 0.0)[DIM - 1];
        assert!(t[7] > 200.0 && low < t[7] - 200.0, "{} {low}", t[7]);
        // Turned round: the course is behind.
        let o = observation(&ctx, q.x, q.y, 400.0, th + std::f32::consts::PI, 0.0);
        assert!((o[v2::DIM + 3] + 1.0).abs() < 1e-5);
        // No strip: zeros and the lowest margin.
        let bare = v2::Context::new(&g, poi.pos, poi.field, &params);
        let o = observation(&bare, q.x, q.y, 400.0, th, 0.0);
        assert!(o[v2::DIM..DIM - 1].iter().all(|&v| v == 0.0));
        assert_eq!(o[DIM - 1], -MARGIN_CAP_M);
        let (lo, hi) = bounds(g.extent, 1024.0, 0.52, 10.0);
        assert_eq!(lo.len(), DIM);
        let o = observation(&ctx, q.x, q.y, 400.0, th, 0.0);
        // (v2's bearing sine and cosine are a quotient that can pass ±1 by a rounding step.)
        for i in 0..DIM {
            assert!(
                o[i] >= lo[i] - 1e-6 && o[i] <= hi[i] + 1e-6,
                "entry {i} = {}",
                o[i]
            );
        }
    }
}
