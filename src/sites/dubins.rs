//! Shortest Dubins words, fast: the reach model's inner loop.
//!
//! `dubins_paths` (which the rest of the engine uses for the path itself: its type, its
//! sampling) works each query from angles: three `%` (an `fmodf` call each) and five sines or
//! cosines to set up, and per word one or two `atan2` and two or three more `%`. Here the
//! same words (the same formulas, the same order, the same tie-breaking) are worked from
//! vectors: the set-up is dot and cross products of the heading, the gate's bearing and the
//! landing course, angles are wrapped by adding or taking 2π (every sum here lies within a
//! few turns), and `atan2` is an inline polynomial (Cephes' `atanf`, accurate to a few
//! 1e-7 rad: well under a millimetre at a 200 m radius). The result is a plain
//! [`DubinsPath`], so callers sample it with the crate as before.
//!
//! `tests` compares it with `DubinsPath::shortest_in` / `DubinsPath::new` on random queries.

use dubins_paths::PathType;
use dubins_paths::f32::{DubinsPath, PosRot};
use glam::Vec2;
use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};

/// `atan2(y, x)` in (−π, π], to a few 1e-7 rad (Cephes' `atanf` after the octant
/// reduction). `atan2(0, 0)` is 0.
#[inline]
pub fn atan2(y: f32, x: f32) -> f32 {
    // Written as selects, not branches: the angles here are random, and a mispredicted
    // branch costs more than the arithmetic.
    let ax = x.abs();
    let ay = y.abs();
    let swap = ay > ax;
    let num = if swap { ax } else { ay };
    let den = if swap { ay } else { ax };
    // atan2(0, 0) = 0: with num = 0 any den gives 0.
    let den = if den == 0.0 { 1.0 } else { den };
    // Above tan(π/8), atan z = π/4 + atan((z − 1)/(z + 1)), with one division either way.
    let far = num > 0.414_213_57 * den;
    let w = if far { num - den } else { num } / if far { num + den } else { den };
    let base = if far { FRAC_PI_4 } else { 0.0 };
    let s = w * w;
    let r = base
        + ((((8.053_744_5e-2 * s - 1.387_768_5e-1) * s + 1.997_771_1e-1) * s - 3.333_295e-1)
            * s
            * w
            + w);
    let r = if swap { FRAC_PI_2 - r } else { r };
    let r = if x < 0.0 { PI - r } else { r };
    if y < 0.0 { -r } else { r }
}

/// `x` wrapped into [0, 2π), for `x` in [−4π, 6π): two rounds of selects (no `fmodf`, no
/// branch). Every angle the words combine lies in that range: sums and differences of at
/// most three angles in (−π, π] or [0, 2π).
#[inline]
fn wrap(x: f32) -> f32 {
    let step = |x: f32| {
        let x = if x < 0.0 { x + TAU } else { x };
        if x >= TAU { x - TAU } else { x }
    };
    step(step(x))
}

/// The query in the crate's normalised frame (distance in radii, angles from the gate's
/// bearing).
#[derive(Clone, Copy)]
struct Query {
    alpha: f32,
    beta: f32,
    d: f32,
    sa: f32,
    sb: f32,
    ca: f32,
    cb: f32,
    c_ab: f32,
    d_sq: f32,
}

impl Query {
    /// From a start at the origin heading along the unit vector `h`, to the gate `g` on the
    /// unit course `u`, at radius `rho`: everything but the two angles `alpha` and `beta`
    /// (left 0), from their sines and cosines.
    fn frame(h: Vec2, g: Vec2, u: Vec2, rho: f32) -> Self {
        let len = g.length();
        let d = len / rho;
        let e = if d > 0.0 { g / len } else { Vec2::X };
        // alpha = θ0 − θ_line, beta = θ1 − θ_line.
        Query {
            alpha: 0.0,
            beta: 0.0,
            d,
            sa: e.perp_dot(h),
            sb: e.perp_dot(u),
            ca: h.dot(e),
            cb: u.dot(e),
            c_ab: h.dot(u),
            d_sq: d * d,
        }
    }

    /// [`Query::frame`] with its two angles.
    fn new(h: Vec2, g: Vec2, u: Vec2, rho: f32) -> Self {
        let q = Query::frame(h, g, u, rho);
        Query {
            alpha: wrap(atan2(q.sa, q.ca)),
            beta: wrap(atan2(q.sb, q.cb)),
            ..q
        }
    }

    /// The query and its shortest CSC word, the four words worked side by side in lanes (in
    /// the crate's order LSL, LSR, RSL, RSR, the first of equals kept), with the two angles
    /// of the set-up and the four words' in one pass of [`atan2`] over eight lanes.
    fn csc(h: Vec2, g: Vec2, u: Vec2, rho: f32) -> (Self, Option<([f32; 3], PathType)>) {
        let q = Query::frame(h, g, u, rho);
        let Query {
            d,
            sa,
            sb,
            ca,
            cb,
            c_ab,
            d_sq,
            ..
        } = q;
        let base = 2.0 + d_sq - 2.0 * c_ab;
        let cross = -2.0 + d_sq + 2.0 * c_ab;
        let p_sq = [
            base + 2.0 * d * (sa - sb),
            cross + 2.0 * d * (sa + sb),
            cross - 2.0 * d * (sa + sb),
            base + 2.0 * d * (sb - sa),
        ];
        let p = p_sq.map(|x| x.max(0.0).sqrt());
        // LSR's and RSL's angle is a difference of two angles: one atan2 of the product of
        // the first vector with the conjugate of the second.
        let (ax, ay) = (d + sa + sb, -ca - cb);
        let (bx, by) = (d - sa - sb, ca + cb);
        let ys = [
            sa,
            sb,
            cb - ca,
            ay * p[1] + 2.0 * ax,
            by * p[2] - 2.0 * bx,
            ca - cb,
            0.0,
            0.0,
        ];
        let xs = [
            ca,
            cb,
            d + sa - sb,
            ax * p[1] - 2.0 * ay,
            bx * p[2] + 2.0 * by,
            d - sa + sb,
            1.0,
            1.0,
        ];
        let mut angle = [0.0f32; 8];
        for i in 0..8 {
            angle[i] = atan2(ys[i], xs[i]);
        }
        let (alpha, beta) = (wrap(angle[0]), wrap(angle[1]));
        let tau = [angle[2], angle[3], angle[4], angle[5]];
        // First arc: (τ − α) turning left first, (α − τ) right; last: (β − τ) ending left on
        // LSL and RSL ... as the crate has them.
        const FIRST: [f32; 4] = [1.0, 1.0, -1.0, -1.0];
        const LAST: [f32; 4] = [1.0, -1.0, 1.0, -1.0];
        let mut params = [[0.0f32; 3]; 4];
        let mut total = [0.0f32; 4];
        for i in 0..4 {
            let t = wrap(FIRST[i] * (tau[i] - alpha));
            let q = wrap(LAST[i] * (beta - tau[i]));
            params[i] = [t, p[i], q];
            total[i] = if p_sq[i] >= 0.0 {
                t + p[i] + q
            } else {
                f32::INFINITY
            };
        }
        let mut best = None;
        let mut best_sum = f32::INFINITY;
        for i in 0..4 {
            if total[i] < best_sum {
                best_sum = total[i];
                best = Some((params[i], PathType::CSC[i]));
            }
        }
        let q = Query { alpha, beta, ..q };
        (q, best)
    }

    /// The cosine whose arc cosine gives a CCC word's middle arc (no path when |c| > 1).
    #[inline]
    fn ccc_cos(&self, w: PathType) -> f32 {
        let side = if w == PathType::RLR {
            self.sa - self.sb
        } else {
            self.sb - self.sa
        };
        (2.0 * self.d * side + 2.0 * self.c_ab + 6.0 - self.d_sq) / 8.0
    }

    /// The normalised segment lengths of one word, `None` when it has no path.
    #[inline]
    fn word(&self, w: PathType) -> Option<[f32; 3]> {
        let Query {
            alpha: a,
            beta: b,
            d,
            sa,
            sb,
            ca,
            cb,
            c_ab,
            d_sq,
        } = *self;
        match w {
            PathType::LSL => {
                let p_sq = 2.0 * d * (sa - sb) + 2.0 + d_sq - 2.0 * c_ab;
                (p_sq >= 0.0).then(|| {
                    let t = atan2(cb - ca, d + sa - sb);
                    [wrap(t - a), p_sq.sqrt(), wrap(b - t)]
                })
            }
            PathType::RSR => {
                let p_sq = 2.0 * d * (sb - sa) + 2.0 + d_sq - 2.0 * c_ab;
                (p_sq >= 0.0).then(|| {
                    let t = atan2(ca - cb, d - sa + sb);
                    [wrap(a - t), p_sq.sqrt(), wrap(t - b)]
                })
            }
            PathType::LSR => {
                let p_sq = 2.0 * d * (sa + sb) + 2.0 * c_ab - 2.0 + d_sq;
                (p_sq >= 0.0).then(|| {
                    let p = p_sq.sqrt();
                    let t = atan2(-ca - cb, d + sa + sb) - atan2(-2.0, p);
                    [wrap(t - a), p, wrap(t - b)]
                })
            }
            PathType::RSL => {
                let p_sq = 2.0 * c_ab - 2.0 + d_sq - 2.0 * d * (sa + sb);
                (p_sq >= 0.0).then(|| {
                    let p = p_sq.sqrt();
                    let t = atan2(ca + cb, d - sa - sb) - atan2(2.0, p);
                    [wrap(a - t), p, wrap(b - t)]
                })
            }
            PathType::RLR => {
                let c = self.ccc_cos(w);
                (c.abs() <= 1.0).then(|| {
                    let p = wrap(TAU - c.acos());
                    let phi = atan2(ca - cb, d - sa + sb);
                    let t = wrap(a - phi + wrap(p / 2.0));
                    [t, p, wrap(a - b - t + p)]
                })
            }
            PathType::LRL => {
                let c = self.ccc_cos(w);
                (c.abs() <= 1.0).then(|| {
                    let p = wrap(TAU - c.acos());
                    let phi = atan2(ca - cb, d + sa - sb);
                    let t = wrap(-a - phi + p / 2.0);
                    [t, p, wrap(b - a - t + p)]
                })
            }
        }
    }
}

/// The shortest path among `words` (or the one word's path when `words` holds one) from the
/// origin on heading `theta` (its unit vector `h`) to the gate `g` on the unit landing course
/// `u`, at radius `rho` > 0; `None` when no word has a path. The same path as
/// `DubinsPath::shortest_in(q0, q1, rho, words)` to within the angle error above.
pub fn shortest(
    theta: f32,
    h: Vec2,
    g: Vec2,
    u: Vec2,
    rho: f32,
    words: &[PathType],
) -> Option<DubinsPath> {
    debug_assert!(rho > 0.0, "rho must be greater than 0");
    let best = if words == PathType::CSC || words == PathType::ALL {
        let (q, csc) = Query::csc(h, g, u, rho);
        let mut best = csc;
        // A CCC word's middle arc is at least half a turn (2π − acos), so it cannot beat a
        // CSC word of at most π.
        if words.len() == 6 && best.is_none_or(|(b, _)| sum(&b) > PI) {
            for w in PathType::CCC {
                // The middle arc 2π − acos(c) without the acos: acos(c) ≤ π/2 − c for c ≥ 0
                // and ≤ π/2 − (π/2)·c below, so a word whose bound is no shorter is skipped.
                let c = q.ccc_cos(w);
                if c.abs() > 1.0 {
                    continue;
                }
                let bound = 1.5 * PI + if c >= 0.0 { c } else { FRAC_PI_2 * c };
                if best.is_none_or(|(b, _)| bound < sum(&b)) {
                    keep_shorter(&mut best, q.word(w), w);
                }
            }
        }
        best
    } else {
        let q = Query::new(h, g, u, rho);
        let mut best = None;
        for &w in words {
            keep_shorter(&mut best, q.word(w), w);
        }
        best
    };
    best.map(|(param, path_type)| DubinsPath {
        qi: PosRot::from_floats(0.0, 0.0, theta),
        rho,
        param,
        path_type,
    })
}

#[inline]
fn sum(p: &[f32; 3]) -> f32 {
    p[0] + p[1] + p[2]
}

/// Makes `best` word `w`'s path when it has one and it is strictly shorter (so the first of
/// equals stays, as in the crate).
#[inline]
fn keep_shorter(best: &mut Option<([f32; 3], PathType)>, param: Option<[f32; 3]>, w: PathType) {
    if let Some(param) = param
        && best.is_none_or(|(b, _)| sum(&param) < sum(&b))
    {
        *best = Some((param, w));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn atan2_matches_the_standard_library() {
        let mut worst = 0.0f32;
        for i in 0..2000 {
            for r in [1e-3f32, 1.0, 250.0] {
                let a = i as f32 / 2000.0 * TAU - PI;
                let (y, x) = (r * a.sin(), r * a.cos());
                let err = (atan2(y, x) - y.atan2(x)).abs();
                // ±π are the same angle.
                let err = err.min((err - TAU).abs());
                worst = worst.max(err);
            }
        }
        assert!(worst < 1e-6, "worst error {worst} rad");
        assert_eq!(atan2(0.0, 0.0), 0.0);
        assert_eq!(atan2(0.0, 1.0), 0.0);
        assert!((atan2(1.0, 0.0) - FRAC_PI_2).abs() < 1e-7);
        assert!((atan2(0.0, -1.0) - PI).abs() < 1e-7);
    }

    fn reference(theta: f32, g: Vec2, course: f32, rho: f32, words: &[PathType]) -> Option<f32> {
        let q0 = PosRot::from_floats(0.0, 0.0, theta);
        let q1 = PosRot::from_floats(g.x, g.y, course);
        DubinsPath::shortest_in(q0, q1, rho, words)
            .ok()
            .map(|p| p.length())
    }

    fn ours(theta: f32, g: Vec2, course: f32, rho: f32, words: &[PathType]) -> Option<f32> {
        let h = Vec2::from_angle(theta);
        let u = Vec2::from_angle(course);
        shortest(theta, h, g, u, rho, words).map(|p| p.length())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]
        /// Every word set, near and far gates: the same length as the crate's shortest path,
        /// to 2 mm per 100 m of path (an arc that is 0 in one and a whole turn in the other
        /// would differ by 2πρ). f32 angles of a few 1e-7 rad on a gate within a radius of
        /// the start gave 1.3 mm on 92 m (theta 2.6186647, course −3.9564996, gate
        /// (−806.7533, 633.9856) × 0.448744 × 0.002 × ρ / 3, ρ 298.2033, all words).
        #[test]
        fn the_shortest_path_is_the_crates(
            theta in -7.0f32..7.0,
            course in -7.0f32..7.0,
            gx in -3000.0f32..3000.0,
            gy in -3000.0f32..3000.0,
            near in 0.0f32..1.0,
            rho in 20.0f32..400.0,
            set in 0usize..4,
        ) {
            // Half the cases within a few radii, where the CCC words count.
            let g = if near < 0.5 { Vec2::new(gx, gy) * (near * 0.002 * rho / 3.0) } else { Vec2::new(gx, gy) };
            let words: &[PathType] = match set {
                0 => &PathType::ALL,
                1 => &PathType::CSC,
                2 => &[PathType::LRL],
                _ => &[PathType::RSL],
            };
            let want = reference(theta, g, course, rho, words);
            let got = ours(theta, g, course, rho, words);
            match (want, got) {
                (Some(w), Some(o)) => {
                    prop_assert!((w - o).abs() <= 2e-5 * w.max(100.0), "{w} vs {o}");
                }
                (None, None) => {}
                (w, o) => {
                    // Only a word at the edge of existing may differ.
                    prop_assert!(words.len() == 1, "{w:?} vs {o:?}");
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]
        /// Beyond four radii no CCC word is the shortest, so the reach model tries only the
        /// CSC words there (`reach::air_path`): the crate's shortest of all six words is as
        /// long as its shortest CSC word, at 4.001 to 10 radii, in every direction.
        #[test]
        fn beyond_four_radii_a_ccc_word_is_never_the_shortest(
            theta in -3.2f32..3.2,
            course in -3.2f32..3.2,
            bearing in -3.2f32..3.2,
            far in 4.001f32..10.0,
            rho in 20.0f32..400.0,
        ) {
            let g = Vec2::from_angle(bearing) * far * rho;
            let all = reference(theta, g, course, rho, &PathType::ALL).expect("a path");
            let csc = reference(theta, g, course, rho, &PathType::CSC).expect("a path");
            prop_assert!(csc <= all * (1.0 + 1e-6), "CSC {csc} against {all} of all words");
        }
    }

    #[test]
    fn the_chosen_word_and_segments_are_the_crates() {
        let cases = [
            (0.3f32, Vec2::new(800.0, -420.0), 2.1f32, 216.0f32),
            (-2.0, Vec2::new(-150.0, 90.0), 0.4, 216.0),
            (1.0, Vec2::new(10.0, 300.0), -1.0, 120.0),
            (3.0, Vec2::new(2500.0, 2500.0), 3.0, 250.0),
        ];
        for (theta, g, course, rho) in cases {
            let q0 = PosRot::from_floats(0.0, 0.0, theta);
            let q1 = PosRot::from_floats(g.x, g.y, course);
            let want = DubinsPath::shortest_in(q0, q1, rho, &PathType::ALL).expect("a path");
            let got = shortest(
                theta,
                Vec2::from_angle(theta),
                g,
                Vec2::from_angle(course),
                rho,
                &PathType::ALL,
            )
            .expect("a path");
            assert_eq!(got.path_type, want.path_type);
            for k in 0..3 {
                assert!(
                    (got.param[k] - want.param[k]).abs() < 1e-5,
                    "{got:?} {want:?}"
                );
            }
            assert_eq!(got.qi.rot(), theta);
        }
    }
}
