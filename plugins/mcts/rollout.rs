//! Lockstep roll-outs: one iteration's samples rolled out side by side, a chunk of lanes at a
//! time.
//!
//! A roll-out is a chain of dependent steps (bank → turn → heading → position), so one
//! roll-out at a time leaves the core waiting on latencies. Rolled out in lanes, the same
//! arithmetic on 16 (AVX-512) or 8 (AVX2 and the portable build) independent roll-outs fills
//! the vector units instead; [`Batch::roll`] picks the width at run time. Lanes are sorted by
//! roll-out length, so the lanes of a chunk end together. The results are bit for bit those of
//! the one-at-a-time roll-out ([`super::plan`] keeps it for the cases the lanes do not cover),
//! because everything that could differ is fixed beforehand:
//!
//! * **Random numbers.** A roll-out takes one normal per step, including the step that leaves
//!   f_constr, so the stream is split by each roll-out's length. With a constant sink the
//!   height after t steps does not depend on the banks, so [`Kernel::z_steps`] knows each length
//!   before any bank is drawn — provided the roll-out cannot leave the map sideways, which
//!   [`Kernel::clear_of_edges`] guarantees for starts farther than a horizon's flight from every
//!   edge. For the others (a fifth of general.ron's), [`Kernel::edge_steps`] flies the
//!   positions alone as the normals are drawn, to the step that leaves. The normals are drawn
//!   in the one-at-a-time order and laid out by step and lane.
//! * **Arithmetic.** Each lane calls the same [`fly_small`] and [`crate::collision::glide::glide_stop`] as the
//!   scalar roll-out (the dispatch in `fly` always takes `fly_small` when the bank limit keeps
//!   the turn per step within 0.5 rad, which [`Kernel::new`] checks). Rust never fuses or
//!   reorders floating-point operations, so vectorised lanes round exactly like scalars. (The
//!   one choice it leaves open, which zero `min`/`max` return for +0 against −0, cannot arise
//!   in the bank clamp: scenarios require a bank limit above zero.)
//! * **Order.** The tree's vertices, their prefix sums and the best vertex are appended in
//!   sample order afterwards, as the one-at-a-time loop would have appended them.
//!
//! The cost's field look-ups read a per-plan bit mask of the target field's tiles (8 KB for a
//! 256² map, so it stays in the first-level cache), a gather in
//! the lanes where the scalar cost branches. The obstacle check of a step
//! ([`crate::collision::glide::step_clear`]) tests its three bounds in the lanes after each
//! step (a gather of the clearance field); only the lanes they leave walk their tiles, one at
//! a time.

use super::planner::{PlanProblem, explore_cost, fast_exp, in_f_constr, off_field_penalty};
use super::tree::Vertex;
use crate::aircraft::dynamics::{clamp_bank, fly_small};
use crate::collision::glide::{above_top, glide_stop, step_walk_clear};
use crate::prelude::*;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Lanes of a batch are allocated in multiples of this (the widest chunk [`Batch::roll`] takes).
pub(crate) const LANES: usize = 16;

/// The constants of one plan's roll-outs.
#[derive(Clone, Copy)]
pub(crate) struct Kernel<'a> {
    /// Bit `c % 32` of word `c / 32` is set where tile `c` is grass of the target field.
    pub target: &'a [u32],
    /// The map, for the obstacles under a glide's end.
    pub grid: &'a MapGrid,
    /// What a glide that does not end clear in the field adds to the cost.
    pub penalty: f32,
    /// Tiles per side, and the last tile index as a float.
    pub size: u32,
    pub last: f32,
    pub inv_tile: f32,
    pub extent: f32,
    pub prm: GlideParams,
    pub dt: f32,
    pub sigma: f32,
    pub limit: f32,
    pub goal: Vec2,
    pub radius: f32,
    pub c0: f32,
    pub inv_tau: f32,
    pub horizon: usize,
    pub z_max: f32,
    /// Height lost per step.
    pub dz: f32,
    /// Lower and upper bound of x and y for a start that cannot leave the map in a horizon.
    pub inner: (f32, f32),
    /// Tallest obstacle of the map, m.
    pub top: f32,
    /// Per tile, the distance to the nearest obstacle tile (the map's clearance field).
    pub obstacle_m: &'a [f32],
    /// Per block of tiles, the tallest obstacle near it ([`crate::terrain::Clearance::top_m`]),
    /// with its blocks per side; empty when a step can be longer than the bound's reach.
    pub top_m: &'a [f32],
    pub blocks: u32,
}

impl<'a> Kernel<'a> {
    /// The kernel for `p`, or `None` when its roll-outs cannot run in lanes (a sink that
    /// depends on the bank, or a bank limit that allows turns of more than 0.5 rad a step).
    /// `target` is filled with the target-field mask of the map.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        p: &PlanProblem<'a>,
        target: &'a mut Vec<u32>,
        sigma: f32,
        horizon: usize,
        radius: f32,
        c0: f32,
        inv_tau: f32,
    ) -> Option<Self> {
        let prm = *p.params;
        let limit = prm.bank_limit;
        let small_turns = (prm.c_phi * limit * p.dt).abs() <= 0.5;
        if prm.sink_model != SinkModel::Constant || !small_turns {
            return None;
        }
        // The farthest a roll-out can fly sideways, with 1% and 1 m to spare for a heading
        // vector a little over unit length and for rounding.
        let speed = prm.airspeed.abs() * 1.01 + prm.wind.length();
        let step = speed * p.dt.abs() + 1.0;
        let reach = horizon as f32 * speed * p.dt.abs() + 1.0;
        if !reach.is_finite() {
            return None;
        }
        let g = p.grid;
        target.clear();
        target.resize(g.data.fields.len().div_ceil(32), 0);
        for (c, (&f, &k)) in g.data.fields.iter().zip(&g.data.kinds).enumerate() {
            target[c / 32] |= ((f == p.field && k == TerrainKind::Grass as u8) as u32) << (c % 32);
        }
        // The lanes index the mask with i32 arithmetic.
        let cells = (g.size as usize).pow(2);
        if g.size == 0
            || g.data.fields.len() != cells
            || g.data.kinds.len() != cells
            || g.clearance().obstacle_m.len() != cells
            || g.clearance().top_m.len() != (g.top_blocks() as usize).pow(2)
            || cells > i32::MAX as usize
        {
            return None;
        }
        Some(Kernel {
            target,
            grid: g,
            penalty: off_field_penalty(g),
            size: g.size,
            last: (g.size - 1) as f32,
            inv_tile: g.inv_tile,
            extent: g.extent,
            prm,
            dt: p.dt,
            sigma,
            limit,
            goal: p.goal,
            radius,
            c0,
            inv_tau,
            horizon,
            z_max: p.z_max,
            dz: prm.sink_rate * p.dt,
            inner: (reach, p.grid.extent - reach),
            top: g.data.max_obstacle_height,
            obstacle_m: &g.clearance().obstacle_m,
            top_m: if step <= g.top_reach_m() {
                &g.clearance().top_m
            } else {
                &[]
            },
            blocks: g.top_blocks(),
        })
    }

    /// Whether (x, y) lies on the map, and its tile, without branches: on the map, the tile
    /// `MapGrid::cell_clamped` finds; off it, a clamped one (any tile would do: callers
    /// reject the point). Always below size².
    #[inline(always)]
    fn tile(&self, x: f32, y: f32) -> (bool, usize) {
        let (inside, ix, iy) = self.tile_xy(x, y);
        (inside, iy * self.size as usize + ix)
    }

    /// [`Kernel::tile`] as its column and row.
    #[inline(always)]
    fn tile_xy(&self, x: f32, y: f32) -> (bool, usize, usize) {
        let inside = (x >= 0.0) & (x < self.extent) & (y >= 0.0) & (y < self.extent);
        // `max` first: it turns NaN into 0, so the conversions below are always in range.
        let ix = (x * self.inv_tile).max(0.0).min(self.last);
        let iy = (y * self.inv_tile).max(0.0).min(self.last);
        // SAFETY: ix and iy are whole numbers in [0, size − 1].
        let (ix, iy) = unsafe { (ix.to_int_unchecked::<i32>(), iy.to_int_unchecked::<i32>()) };
        (inside, ix as usize, iy as usize)
    }

    /// Whether `q` lies on grass of the target field: `in_field` of the scalar cost, without
    /// branches.
    #[inline(always)]
    fn in_target(&self, q: Vec2) -> bool {
        let (inside, c) = self.tile(q.x, q.y);
        // SAFETY: c < size², and the mask has a bit for each of the size² tiles.
        let word = unsafe { *self.target.get_unchecked(c >> 5) };
        inside & ((word >> (c & 31)) & 1 != 0)
    }

    /// The distance from (x, y) to the nearest obstacle tile, 0 off the map:
    /// [`MapGrid::clearance_at`]'s obstacle bound, without branches.
    #[inline(always)]
    fn obstacle_reach(&self, x: f32, y: f32) -> f32 {
        let (inside, c) = self.tile(x, y);
        // SAFETY: c < size², the length of the clearance field ([`Kernel::new`] checks it).
        let r = unsafe { *self.obstacle_m.get_unchecked(c) };
        if inside { r } else { 0.0 }
    }

    /// [`MapGrid::obstacle_top_near`] without branches; infinite where the map has no bound
    /// for the kernel's steps.
    #[inline(always)]
    fn obstacle_top(&self, x: f32, y: f32) -> f32 {
        if self.top_m.is_empty() {
            return f32::INFINITY;
        }
        let (inside, ix, iy) = self.tile_xy(x, y);
        let k = crate::terrain::top_block(self.blocks as usize, ix, iy);
        // SAFETY: ix, iy < size, so the block is inside the blocks² field (checked in
        // [`Kernel::new`]).
        let t = unsafe { *self.top_m.get_unchecked(k) };
        if inside { t } else { f32::INFINITY }
    }

    /// Whether a roll-out from `v` stays on the map for the whole horizon: `v` lies farther
    /// than a horizon's flight from every edge, and its heading vector is within 1% of unit
    /// length (the glide kernel keeps it there, so it never flies faster than the bound).
    #[inline(always)]
    pub fn clear_of_edges(&self, v: &Vertex) -> bool {
        let (lo, hi) = self.inner;
        let unit = (v.cx * v.cx + v.sy * v.sy - 1.0).abs() < 0.01;
        v.x > lo && v.x < hi && v.y > lo && v.y < hi && unit
    }

    /// For a roll-out from a vertex near the map's edges, which may leave the map sideways:
    /// draws its normals onto `drawn` a step at a time and flies its positions with the
    /// one-at-a-time roll-out's arithmetic (bank walk, [`fly_small`]) to its first state
    /// outside f_constr, and returns its steps and the states it keeps, as
    /// [`Kernel::z_steps`] does. The lanes then roll it out in full from the same normals.
    #[inline(always)]
    pub fn edge_steps(
        &self,
        v: &Vertex,
        rng: &mut impl Rng,
        drawn: &mut Vec<f32>,
    ) -> (usize, usize) {
        let (mut x, mut y, mut z, mut cx, mut sy, mut ph) = (v.x, v.y, v.z, v.cx, v.sy, v.bank);
        for t in 0..self.horizon {
            let n: f32 = StandardNormal.sample(rng);
            drawn.push(n);
            ph = clamp_bank(ph + self.sigma * n, self.limit);
            (x, y, z, cx, sy) = fly_small(x, y, z, cx, sy, ph, &self.prm, self.dt);
            if !in_f_constr(x, y, z, self.extent, self.z_max) {
                return (t + 1, t);
            }
        }
        (self.horizon, self.horizon)
    }

    /// For roll-outs from the drawn vertices: the steps each takes (at most the horizon,
    /// counting the step that leaves 0 < z < z_max) and the states it keeps (the steps inside),
    /// appended to `out`. The same height sequence the glide kernel computes, eight starts at a
    /// time and without branches (the length varies from start to start, which a branch per
    /// start would mispredict).
    #[inline(always)]
    pub fn z_steps(&self, draws: &[(usize, Vertex)], out: &mut Vec<(usize, usize)>) {
        const W: usize = 8;
        for chunk in draws.chunks(W) {
            let mut z = [1.0f32; W];
            for (z, d) in z.iter_mut().zip(chunk) {
                *z = d.1.z;
            }
            let mut alive = [true; W];
            let mut inside = [0u32; W];
            for _ in 0..self.horizon {
                for l in 0..W {
                    z[l] -= self.dz;
                    alive[l] &= (z[l] > 0.0) & (z[l] < self.z_max);
                    inside[l] += alive[l] as u32;
                }
            }
            out.extend(inside[..chunk.len()].iter().map(|&kept| {
                let kept = kept as usize;
                ((kept + 1).min(self.horizon), kept)
            }));
        }
    }
}

/// Scratch of one batch of lockstep roll-outs, reused from iteration to iteration. Per-step
/// arrays are laid out step by step, `lanes` entries a step.
#[derive(Clone, Default)]
pub(crate) struct Batch {
    /// Lanes in use, rounded up to a multiple of [`LANES`].
    pub lanes: usize,
    /// Start state per lane: x, y, z, cos θ, sin θ, bank.
    pub start: [Vec<f32>; 6],
    /// Steps each lane rolls out (0 for padding lanes).
    pub steps: Vec<usize>,
    /// The lane of each roll-out: longest first, so a chunk's lanes end together and few
    /// steps past a lane's end are computed.
    pub lane_of: Vec<usize>,
    /// Counting-sort scratch, one per step count.
    counts: Vec<usize>,
    /// The normals, `noise[t * lanes + k]` for step t of lane k.
    pub noise: Vec<f32>,
    /// The batch's normals in the order they are drawn (then a horizon of padding).
    pub drawn: Vec<f32>,
    /// Per step and lane: x, y, z, cos θ, sin θ, bank, cost and weight.
    pub out: [Vec<f32>; 8],
}

impl Batch {
    /// Makes room for `n` roll-outs of `horizon` steps.
    pub fn resize(&mut self, n: usize, horizon: usize) {
        self.lanes = n.div_ceil(LANES) * LANES;
        for v in &mut self.start {
            v.resize(self.lanes, 0.0);
        }
        self.steps.clear();
        self.steps.resize(self.lanes, 0);
        let per_step = self.lanes * horizon;
        self.noise.resize(per_step, 0.0);
        for v in &mut self.out {
            v.resize(per_step, 0.0);
        }
    }

    /// Gives the roll-outs, with `steps` steps each, their lanes (longest first) and sets
    /// [`Batch::steps`].
    pub fn assign(&mut self, steps: impl Iterator<Item = usize> + Clone, horizon: usize) {
        self.counts.clear();
        self.counts.resize(horizon + 2, 0);
        for s in steps.clone() {
            self.counts[horizon - s.min(horizon)] += 1;
        }
        let mut next = 0;
        for c in self.counts.iter_mut() {
            (*c, next) = (next, next + *c);
        }
        self.lane_of.clear();
        for s in steps {
            let slot = &mut self.counts[horizon - s.min(horizon)];
            self.lane_of.push(*slot);
            self.steps[*slot] = s;
            *slot += 1;
        }
    }

    /// Rolls every lane out for its steps with the widest vector units the CPU has.
    pub fn roll(&mut self, k: &Kernel) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx512vl")
                && std::is_x86_feature_detected!("avx512dq")
                && std::is_x86_feature_detected!("avx2")
            {
                // SAFETY: the CPU has the features the function was compiled for.
                return unsafe { roll_avx512(self, k) };
            }
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: as above.
                return unsafe { roll_avx2(self, k) };
            }
        }
        self.roll_lanes::<8>(k)
    }

    /// Rolls every lane out for its steps, `L` lanes at a time (steps past a lane's own
    /// count, up to the longest of its chunk, are computed and ignored).
    #[inline(always)]
    fn roll_lanes<const L: usize>(&mut self, k: &Kernel) {
        let lanes = self.lanes;
        for c in (0..lanes).step_by(L) {
            let steps = self.steps[c..c + L].iter().copied().max().unwrap_or(0);
            let load = |v: &Vec<f32>| -> [f32; L] { v[c..c + L].try_into().expect("a full chunk") };
            let (mut x, mut y, mut z) = (
                load(&self.start[0]),
                load(&self.start[1]),
                load(&self.start[2]),
            );
            let (mut cx, mut sy, mut ph) = (
                load(&self.start[3]),
                load(&self.start[4]),
                load(&self.start[5]),
            );
            let mut alive = [true; L];
            for t in 0..steps {
                let row = t * lanes + c;
                let n: &[f32; L] = self.noise[row..row + L].try_into().expect("a full chunk");
                let mut cost = [0f32; L];
                let mut weight = [0f32; L];
                let mut ok = [false; L];
                let (x0, y0, z0) = (x, y, z);
                for l in 0..L {
                    ph[l] = clamp_bank(ph[l] + k.sigma * n[l], k.limit);
                    (x[l], y[l], z[l], cx[l], sy[l]) =
                        fly_small(x[l], y[l], z[l], cx[l], sy[l], ph[l], &k.prm, k.dt);
                    let (d, d_touchdown, touchdown, stop) =
                        glide_stop(&k.prm, k.goal, x[l], y[l], z[l], cx[l], sy[l]);
                    ok[l] = (d <= k.radius)
                        & (d_touchdown <= k.radius)
                        & k.in_target(stop)
                        & k.in_target(touchdown);
                    cost[l] = d;
                }
                // The obstacles under the step itself (`step_clear`): its three bounds in the
                // lanes (gathers of the start tile's clearance), the tile walk only for the
                // lanes they leave.
                let mut low = [false; L];
                for l in 0..L {
                    low[l] = alive[l] & !((z[l] > k.top) & (z0[l] > k.top));
                }
                if low.iter().any(|&w| w) {
                    let mut walk = [false; L];
                    for l in 0..L {
                        let reach = k.obstacle_reach(x0[l], y0[l]);
                        let (dx, dy) = (x[l] - x0[l], y[l] - y0[l]);
                        // The kernel's steps are within the block bound's reach (`Kernel::new`).
                        let above = above_top(z0[l], z[l], k.obstacle_top(x0[l], y0[l]));
                        let short = reach * reach > dx * dx + dy * dy;
                        walk[l] = low[l] & !short & !above;
                    }
                    for l in 0..L {
                        if walk[l] {
                            alive[l] =
                                step_walk_clear(k.grid, x0[l], y0[l], z0[l], x[l], y[l], z[l]);
                        }
                    }
                }
                for l in 0..L {
                    cost[l] += if ok[l] { 0.0 } else { k.penalty };
                    weight[l] =
                        fast_exp((k.c0 - explore_cost(cost[l], ok[l], k.penalty)) * k.inv_tau);
                    if !alive[l] {
                        cost[l] = f32::INFINITY;
                        weight[l] = 0.0;
                    }
                }
                for (o, v) in self.out.iter_mut().zip([x, y, z, cx, sy, ph, cost, weight]) {
                    o[row..row + L].copy_from_slice(&v);
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2")]
#[inline(never)]
unsafe fn roll_avx512(b: &mut Batch, k: &Kernel) {
    b.roll_lanes::<16>(k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline(never)]
unsafe fn roll_avx2(b: &mut Batch, k: &Kernel) {
    b.roll_lanes::<8>(k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plugins::mcts::{ScenarioProblem, field_radius};
    use crate::scenario::Scenario;
    use rand::{RngExt, SeedableRng};

    /// The dispatched roll (AVX-512 or AVX2 where the CPU has them) and the portable one give
    /// the same bits, so a machine without the wide units plans exactly the same trees.
    #[test]
    fn every_vector_width_rolls_out_the_same_bits() {
        let s = Scenario::load("scenarios/default.ron").expect("default.ron");
        let sp = ScenarioProblem::new(&s, 0).expect("problem");
        let start = crate::scenario::spawn_start(&s, 0, 0, sp.tile_m);
        let p = sp.from(start);
        let mut target = Vec::new();
        let k = Kernel::new(&p, &mut target, 0.2, 10, field_radius(&p), 900.0, 1e-3)
            .expect("lanes apply");
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(5);
        let mut a = Batch::default();
        a.resize(37, 10);
        let e = sp.grid.extent;
        for lane in 0..37 {
            let theta = rng.random::<f32>() * 6.3;
            let state = [
                400.0 + rng.random::<f32>() * (e - 800.0),
                400.0 + rng.random::<f32>() * (e - 800.0),
                rng.random::<f32>() * 900.0,
                theta.cos(),
                theta.sin(),
                rng.random::<f32>() - 0.5,
            ];
            for (col, v) in a.start.iter_mut().zip(state) {
                col[lane] = v;
            }
        }
        a.assign((0..37).map(|i| 1 + i % 10), 10);
        for n in a.noise.iter_mut() {
            *n = rng.random::<f32>() * 4.0 - 2.0;
        }
        let mut b = a.clone();
        a.roll(&k);
        b.roll_lanes::<8>(&k);
        // Every lane's steps (past them, what a chunk computes depends on its width).
        let bits = |x: &Batch| -> Vec<u32> {
            let mut v = Vec::new();
            for lane in 0..37 {
                for t in 0..x.steps[lane] {
                    v.extend(x.out.iter().map(|o| o[t * x.lanes + lane].to_bits()));
                }
            }
            v
        };
        assert_eq!(bits(&a), bits(&b));
        // Some of the states' glides end in the field, so the look-ups were exercised.
        let in_field = (0..37)
            .flat_map(|lane| (0..a.steps[lane]).map(move |t| t * a.lanes + lane))
            .filter(|&r| a.out[6][r] < off_field_penalty(&sp.grid))
            .count();
        assert!(in_field > 0);
    }
}
