//! The IS-MCTS planner (PAPER §5, Algorithm 3).
//!
//! [`plan`] is a library function over the pure glide kernel — it never steps the World. Each
//! of `steps` iterations draws `samples` vertices with probability proportional to their
//! weight and rolls each out `horizon` steps with the bank following a clamped random walk
//! u_t ~ N(u_{t−1}, σ); every roll-out state inside f_constr (on the map, 0 < z < z_max)
//! becomes a vertex, and a roll-out stops at its first violation. At the end the best vertex
//! is backtracked to the root.
//!
//! The tree is an array of 32-byte vertices (state, bank, cost, parent) with append-only
//! prefix sums of their weights, so a draw is a search (`tree.rs`). An iteration's roll-outs
//! run side by side in vector lanes (`rollout.rs`), all in one batch, and are appended in
//! sample order; the one-at-a-time roll-out (`roll_one`) serves the problems the lanes do not
//! cover, and the two give the same plan bit for bit. (Until the lanes took the starts near
//! the map's edges too, those went one at a time, and only the runs of other starts between
//! them shared a batch: 8 starts a run on general.ron, in chunks of 16 lanes.)
//!
//! **Value.** The paper's weight 1 / (1 + d) with d the 3D distance to the goal is far too
//! flat: measured with the numpy reference, its best vertex stays hundreds of metres up and the
//! demonstrations never reach the ground. Here the cost of a vertex accounts for the height
//! still to lose on the fixed glide: it is the distance from the goal to the point where the
//! aircraft would *stop* if it flew straight on from that vertex (glide to the ground at V/Ż,
//! then the ground roll), plus a penalty ([`off_field_penalty`], more than any distance on the
//! map) unless that glide ends *clear* in the target field: touchdown and stop on its grass,
//! every tile of the ground roll grass of the field with no obstacle, and no obstacle under
//! the final glide taller than the aircraft is high there
//! ([`crate::collision::glide::end_clear`]). So every clear stop
//! in the field ranks before every other stop, and the planner sees the trees that line a
//! field (a plain 300 m penalty let an off-field stop beat an in-field one in fields wider
//! than 300 m, and a final glide into the trees look like a landing). Vertices are drawn with weight
//! exp(−(cost − cost_root) / τ) (a softmax of −cost / τ, τ = 1000 m by default): sharp enough to
//! dive on the few states whose straight glide ends in the field, while the random walk keeps
//! exploring. The plan is the path to the cheapest vertex followed by wings-level flight.
//!

use super::config::MctsConfig;
use super::rollout::{Batch, Kernel};
use super::tree::{self, PrefixSums, Vertex};
use crate::aircraft::dynamics::{clamp_bank, fly};
use crate::collision::glide::{glide_end, step_clear};
use crate::prelude::*;
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};

/// What a stop outside the target field (or an end of glide that is not clear) adds to the
/// cost: more than any distance on the map (1.5 × its side ≥ its diagonal), so every clear
/// stop in the field ranks before every other stop, however wide the field.
#[inline(always)]
pub fn off_field_penalty(grid: &MapGrid) -> f32 {
    1.5 * grid.extent
}

/// The penalty the *sampling* weights see instead, m: the ranking is lexicographic, but a
/// weight e^(−penalty / τ) of the whole map's size would collapse the search onto the first
/// clear vertex it finds, where a mild one keeps exploring for a better landing (measured:
/// the median stop moved from a few metres to ~200 m from the goal with the full penalty).
pub const EXPLORE_PENALTY_M: f32 = 300.0;

/// The cost a vertex's sampling weight uses: its cost with [`EXPLORE_PENALTY_M`] in place of
/// the full penalty. The one formula of the scalar and the lockstep roll-outs.
#[inline(always)]
pub(crate) fn explore_cost(cost: f32, ok: bool, penalty: f32) -> f32 {
    if ok {
        cost
    } else {
        cost - (penalty - EXPLORE_PENALTY_M)
    }
}

/// Whether a roll-out state lies inside f_constr: on the map and 0 < z < z_max. The one test
/// of the scalar roll-out and of the lanes' lengths ([`super::rollout::Kernel::edge_steps`]).
#[inline(always)]
pub(crate) fn in_f_constr(x: f32, y: f32, z: f32, extent: f32, z_max: f32) -> bool {
    x > 0.0 && x < extent && y > 0.0 && y < extent && z > 0.0 && z < z_max
}

/// Everything the planner needs to know about the problem.
#[derive(Clone, Copy, Debug)]
pub struct PlanProblem<'a> {
    /// Start state.
    pub start: GliderState,
    /// Aircraft parameters.
    pub params: &'a GlideParams,
    /// The map (field look-ups and bounds).
    pub grid: &'a MapGrid,
    /// Goal on the ground, m.
    pub goal: Vec2,
    /// Target field id.
    pub field: u32,
    /// Ceiling of f_constr, m.
    pub z_max: f32,
    /// Step length, s.
    pub dt: f32,
}

/// A scenario group's planning problem without its start: the map, goal and aircraft.
#[derive(Clone, Debug)]
pub struct ScenarioProblem {
    /// The group's map.
    pub grid: MapGrid,
    /// Its goal.
    pub goal: Goal,
    /// Its aircraft.
    pub params: GlideParams,
    /// Tile size of the map, m (start boxes are in tiles).
    pub tile_m: f32,
    /// Ceiling of f_constr, m.
    pub z_max: f32,
    /// Step length, s.
    pub dt: f32,
}

impl ScenarioProblem {
    /// The problem from `start`.
    pub fn from(&self, start: GliderState) -> PlanProblem<'_> {
        PlanProblem {
            start,
            params: &self.params,
            grid: &self.grid,
            goal: self.goal.pos,
            field: self.goal.field,
            z_max: self.z_max,
            dt: self.dt,
        }
    }
}

/// A planned trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Bank per step from the start to the best vertex, rad.
    pub banks: Vec<f32>,
    /// States along the plan, the start first (one more than `banks`).
    pub states: Vec<GliderState>,
    /// Cost of the best vertex, m (see the module docs).
    pub cost: f32,
    /// Predicted stopping point when flying straight on after the plan, m.
    pub predicted_stop: Vec2,
    /// Whether that stop and its touchdown lie in the target field.
    pub predicted_in_field: bool,
    /// Vertices in the tree.
    pub tree_size: usize,
    /// Roll-out steps simulated.
    pub rollout_steps: u64,
}

/// Cost of a state (see the module docs) and its straight-glide stopping point.
#[inline(always)]
pub fn state_cost(p: &PlanProblem, x: f32, y: f32, z: f32, cx: f32, sy: f32) -> (f32, Vec2, bool) {
    state_cost_within(p, f32::INFINITY, true, x, y, z, cx, sy)
}

/// Farthest tile centre of the target field from the goal, plus half a tile diagonal: no
/// point farther from the goal can be in the field.
pub fn field_radius(p: &PlanProblem) -> f32 {
    let g = p.grid;
    let mut r2 = 0f32;
    for (cell, (&f, &k)) in g.data.fields.iter().zip(&g.data.kinds).enumerate() {
        if f == p.field && k == TerrainKind::Grass as u8 {
            let c = g.tile_centre(cell as u32 % g.size, cell as u32 / g.size);
            r2 = r2.max(c.distance_squared(p.goal));
        }
    }
    r2.sqrt() + g.tile_m * std::f32::consts::FRAC_1_SQRT_2
}

/// [`state_cost`] that skips the field look-ups for points farther than `radius` from the goal
/// (they cannot be in the field), with the same result. Without `clear`, the end of the glide
/// is only required to touch down and stop in the field (the search's cost; the tile walk of
/// [`crate::collision::glide::end_clear`] is left to the choice of the plan's end, [`clear_best`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn state_cost_within(
    p: &PlanProblem,
    radius: f32,
    clear: bool,
    x: f32,
    y: f32,
    z: f32,
    cx: f32,
    sy: f32,
) -> (f32, Vec2, bool) {
    let (d, stop, ok) = glide_end(
        p.params, p.grid, p.goal, p.field, radius, clear, x, y, z, cx, sy,
    );
    let cost = d + if ok { 0.0 } else { off_field_penalty(p.grid) };
    (cost, stop, ok)
}

/// e^x for |x| ≤ 80 without libm: 2^(x log₂e) split into an exponent and a degree-5
/// polynomial on [-½, ½] (relative error < 1e-5). Deterministic everywhere, which is all the selection
/// weights need.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    let t = x.clamp(-80.0, 80.0) * std::f32::consts::LOG2_E;
    // Round to the nearest integer without a libm call, so the fraction is in [-0.5, 0.5]
    // where the polynomial is accurate.
    let h = t + 0.5;
    // `h as i32` without the saturation checks, which keep a vectorised loop from using
    // packed conversions. SAFETY: |h| < 117 after the clamp, or h is NaN, which becomes 0
    // exactly as `as` would make it.
    let tr = unsafe { (if h.is_nan() { 0.0 } else { h }).to_int_unchecked::<i32>() } as f32;
    let i = if tr > h { tr - 1.0 } else { tr };
    let f = t - i;
    let p = 1.0
        + f * (std::f32::consts::LN_2
            + f * (0.240_226_5 + f * (0.055_504_11 + f * (0.009_618_129 + f * 0.001_333_355))));
    // SAFETY: i is a whole number in [-116, 116] (0 for NaN).
    let e = unsafe { i.to_int_unchecked::<i32>() };
    f32::from_bits(((e + 127) as u32) << 23) * p
}

/// A thread's planning memory, reused from plan to plan (a fresh 80 MB tree per
/// demonstration spends its time in page faults).
struct Workspace {
    tree: Vec<Vertex>,
    sums: PrefixSums,
    batch: Batch,
    /// This iteration's drawn vertices: (index, vertex).
    draws: Vec<(usize, Vertex)>,
    /// Per sample of a batch: steps rolled out and vertices kept.
    lens: Vec<(usize, usize)>,
    /// This iteration's uniforms and the prefix-sum blocks they fall in (in the end, the
    /// drawn vertex).
    us: Vec<(f64, usize)>,
    /// The target-field mask of the map (see [`Kernel`]).
    target: Vec<u32>,
}

thread_local! {
    static WORKSPACE: std::cell::RefCell<Workspace> = std::cell::RefCell::new(Workspace {
        tree: Vec::new(),
        sums: PrefixSums::new(),
        batch: Batch::default(),
        draws: Vec::new(),
        lens: Vec::new(),
        us: Vec::new(),
        target: Vec::new(),
    });
}

/// Plans from `p.start` (deterministic in `rng`).
pub fn plan(p: &PlanProblem, cfg: &MctsConfig, rng: &mut impl Rng) -> Plan {
    WORKSPACE.with(|w| plan_dispatch(p, cfg, rng, &mut w.borrow_mut(), true))
}

/// [`plan`] with the one-at-a-time roll-out only: the reference the lockstep roll-outs must
/// equal bit for bit.
#[cfg(test)]
fn plan_scalar(p: &PlanProblem, cfg: &MctsConfig, rng: &mut impl Rng) -> Plan {
    WORKSPACE.with(|w| plan_dispatch(p, cfg, rng, &mut w.borrow_mut(), false))
}

/// What one plan's roll-outs add to: the tree, its prefix sums, the best vertex and the
/// step count.
struct Growth<'a> {
    tree: &'a mut Vec<Vertex>,
    sums: &'a mut PrefixSums,
    best: (f32, usize),
    /// The cheapest vertex whose glide ends clear in the field, and the cheapest outside it
    /// (see [`consider_end`]).
    best_clear: (f32, usize),
    best_off: (f32, usize),
    penalty: f32,
    rollout_steps: u64,
    c0: f32,
    inv_tau: f32,
}

/// Keeps the candidates for the plan's end as vertices are appended: a vertex that touches
/// down and stops in the field (cost below the penalty) and is cheaper than the best clear one
/// so far is checked with the tile walk ([`state_cost`] with [`crate::collision::glide::end_clear`]); the cheapest
/// vertex outside the field is the fallback. The one bookkeeping of the scalar and the
/// lockstep appends (first of equal costs wins, in tree order).
#[inline(always)]
fn consider_end(
    p: &PlanProblem,
    penalty: f32,
    v: &Vertex,
    id: usize,
    best_clear: &mut (f32, usize),
    best_off: &mut (f32, usize),
) {
    if v.cost < penalty {
        if v.cost < best_clear.0 && state_cost(p, v.x, v.y, v.z, v.cx, v.sy).2 {
            *best_clear = (v.cost, id);
        }
    } else if v.cost < best_off.0 {
        *best_off = (v.cost, id);
    }
}

impl Growth<'_> {
    #[inline(always)]
    fn weight(&self, c: f32) -> f32 {
        fast_exp((self.c0 - c) * self.inv_tau)
    }

    /// Appends a vertex of cost `c` and weight `w`; returns its index.
    #[inline(always)]
    fn push(&mut self, p: &PlanProblem, v: Vertex, w: f32) -> usize {
        let id = self.tree.len();
        self.tree.push(v);
        // f32 is enough for the weight itself (cost differences of tens of τ at most); the
        // prefix sums accumulate in f64.
        self.sums.push(w as f64);
        if v.cost < self.best.0 {
            self.best = (v.cost, id);
        }
        consider_end(
            p,
            self.penalty,
            &v,
            id,
            &mut self.best_clear,
            &mut self.best_off,
        );
        id
    }

    /// The plan's end: the cheapest clear vertex in the field, else the cheapest outside it,
    /// else the search's best.
    fn end(&self) -> (f32, usize) {
        if self.best_clear.0.is_finite() {
            self.best_clear
        } else if self.best_off.0.is_finite() {
            self.best_off
        } else {
            self.best
        }
    }
}

/// [`plan_in`] compiled for AVX2 where the CPU has it (the draws' block counts use it; the
/// roll-outs pick their own vector width, see [`Batch::roll`]).
fn plan_dispatch(
    p: &PlanProblem,
    cfg: &MctsConfig,
    rng: &mut impl Rng,
    ws: &mut Workspace,
    lanes: bool,
) -> Plan {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("popcnt") {
        // SAFETY: the CPU has the features the function was compiled for.
        return unsafe { plan_avx2(p, cfg, rng, ws, lanes) };
    }
    plan_in(p, cfg, rng, ws, lanes)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
unsafe fn plan_avx2(
    p: &PlanProblem,
    cfg: &MctsConfig,
    rng: &mut impl Rng,
    ws: &mut Workspace,
    lanes: bool,
) -> Plan {
    plan_in(p, cfg, rng, ws, lanes)
}

#[inline(always)]
fn plan_in(
    p: &PlanProblem,
    cfg: &MctsConfig,
    rng: &mut impl Rng,
    ws: &mut Workspace,
    lanes: bool,
) -> Plan {
    let cap = 1 + cfg.steps as usize * cfg.samples as usize * cfg.horizon as usize;
    let Workspace {
        tree,
        sums,
        batch,
        draws,
        lens,
        us,
        target,
    } = ws;
    tree.clear();
    tree::reserve_huge(tree, cap);
    sums.reset(cap);
    let s0 = p.start;
    let radius = field_radius(p);
    let (c_root, _, ok_root) = state_cost(p, s0.pos.x, s0.pos.y, s0.pos.z, s0.dir.x, s0.dir.y);
    let penalty = off_field_penalty(p.grid);
    let c0 = explore_cost(c_root, ok_root, penalty);
    let mut g = Growth {
        tree,
        sums,
        best: (c_root, 0),
        best_clear: (f32::INFINITY, 0),
        best_off: (f32::INFINITY, 0),
        penalty,
        rollout_steps: 0,
        c0,
        inv_tau: 1.0 / cfg.tau_m,
    };
    let root = Vertex {
        x: s0.pos.x,
        y: s0.pos.y,
        z: s0.pos.z,
        cx: s0.dir.x,
        sy: s0.dir.y,
        bank: s0.bank,
        cost: c_root,
        parent: u32::MAX,
    };
    g.push(p, root, g.weight(c0));
    let horizon = cfg.horizon as usize;
    let kernel = if lanes {
        Kernel::new(p, target, cfg.sigma_rad, horizon, radius, c0, g.inv_tau)
    } else {
        None
    };
    for _ in 0..cfg.steps {
        // Draw all of this iteration's vertices from the tree as it stands (Algorithm 3's
        // multinomial), then fetch them: the searches and loads are independent, so their
        // cache misses overlap instead of queueing one behind the other.
        let total = g.sums.total();
        draws.clear();
        us.clear();
        for _ in 0..cfg.samples {
            let u = rng.random::<f64>() * total;
            us.push((u, g.sums.find_top(u)));
        }
        // One pass per level: each pass's loads were prefetched by the one before.
        for j in (1..PrefixSums::DEPTH).rev() {
            for (u, b) in us.iter_mut() {
                *b = g.sums.find_down(j, *b, *u);
            }
        }
        for (u, b) in us.iter_mut() {
            *b = g.sums.find_down(0, *b, *u);
            tree::prefetch::<false, _>(&g.tree[*b]);
        }
        draws.extend(us.iter().map(|&(_, i)| (i, g.tree[i])));
        match &kernel {
            Some(kern) => roll_batch(p, kern, draws, batch, lens, &mut g, rng),
            None => {
                for &d in draws.iter() {
                    roll_one(p, cfg, radius, d, &mut g, rng);
                }
            }
        }
    }
    // The end: the cheapest vertex whose glide ends clear, then backtrack.
    let best = g.end();
    let tree = &*g.tree;
    let mut path = Vec::new();
    let mut i = best.1;
    while i != u32::MAX as usize {
        path.push(i);
        i = tree[i].parent as usize;
    }
    path.reverse();
    let states: Vec<GliderState> = path
        .iter()
        .map(|&i| {
            let t = tree[i];
            GliderState {
                pos: Vec3::new(t.x, t.y, t.z),
                dir: Vec2::new(t.cx, t.sy),
                prev: Vec3::new(t.x, t.y, t.z),
                bank: t.bank,
                speed: 0.0,
                phase: Phase::Flying,
            }
        })
        .collect();
    let banks = path.iter().skip(1).map(|&i| tree[i].bank).collect();
    let b = tree[best.1];
    let (cost, stop, ok) = state_cost(p, b.x, b.y, b.z, b.cx, b.sy);
    Plan {
        banks,
        states,
        cost,
        predicted_stop: stop,
        predicted_in_field: ok,
        tree_size: tree.len(),
        rollout_steps: g.rollout_steps,
    }
}

/// Rolls one sample out the plain way: a step at a time, a normal drawn per step, stopping at
/// the first state outside f_constr.
#[inline(always)]
fn roll_one(
    p: &PlanProblem,
    cfg: &MctsConfig,
    radius: f32,
    (mut v, start): (usize, Vertex),
    g: &mut Growth,
    rng: &mut impl Rng,
) {
    #[cfg(test)]
    tests::ROUTED.with(|r| r.set((r.get().0, r.get().1, r.get().2 + 1)));
    let (extent, z_max, limit, dt) = (p.grid.extent, p.z_max, p.params.bank_limit, p.dt);
    let penalty = g.penalty;
    let Vertex {
        mut x,
        mut y,
        mut z,
        mut cx,
        mut sy,
        bank: mut ph,
        ..
    } = start;
    let mut alive = true;
    for _ in 0..cfg.horizon {
        let n: f32 = StandardNormal.sample(rng);
        ph = clamp_bank(ph + cfg.sigma_rad * n, limit);
        let (x0, y0, z0) = (x, y, z);
        (x, y, z, cx, sy) = fly(x, y, z, cx, sy, ph, p.params, dt);
        g.rollout_steps += 1;
        if !in_f_constr(x, y, z, extent, z_max) {
            break;
        }
        let (c, _, ok) = state_cost_within(p, radius, false, x, y, z, cx, sy);
        alive = alive && step_clear(p.grid, x0, y0, z0, x, y, z);
        let vertex = Vertex {
            x,
            y,
            z,
            cx,
            sy,
            bank: ph,
            cost: if alive { c } else { f32::INFINITY },
            parent: v as u32,
        };
        let w = if alive {
            g.weight(explore_cost(c, ok, penalty))
        } else {
            0.0
        };
        v = g.push(p, vertex, w);
    }
}

/// How far ahead of the tree's end the appends prefetch, in vertices (about one iteration's
/// worth; see [`tree::prefetch`]).
const AHEAD: usize = 512;

/// Rolls an iteration's samples out in lockstep (see [`rollout`]) and appends their vertices
/// in sample order.
#[inline(always)]
fn roll_batch(
    p: &PlanProblem,
    kern: &Kernel,
    draws: &[(usize, Vertex)],
    batch: &mut Batch,
    lens: &mut Vec<(usize, usize)>,
    g: &mut Growth,
    rng: &mut impl Rng,
) {
    batch.resize(draws.len(), kern.horizon);
    let lanes = batch.lanes;
    lens.clear();
    kern.z_steps(draws, lens);
    // The normals in the one-at-a-time order: the first sample's steps, then the next's. A
    // start near the map's edges may leave it sideways, so its length comes from flying its
    // positions as its normals are drawn.
    batch.drawn.clear();
    for (d, len) in draws.iter().zip(lens.iter_mut()) {
        if kern.clear_of_edges(&d.1) {
            for _ in 0..len.0 {
                batch.drawn.push(StandardNormal.sample(rng));
            }
        } else {
            #[cfg(test)]
            tests::ROUTED.with(|r| r.set((r.get().0, r.get().1 + 1, r.get().2)));
            *len = kern.edge_steps(&d.1, rng, &mut batch.drawn);
        }
    }
    #[cfg(test)]
    tests::ROUTED.with(|r| r.set((r.get().0 + draws.len() as u64, r.get().1, r.get().2)));
    batch.assign(lens.iter().map(|l| l.0), kern.horizon);
    let n = batch.drawn.len();
    g.rollout_steps += n as u64;
    let h = kern.horizon;
    batch.drawn.resize(n + h, 0.0);
    let mut off = 0;
    for (k, &(_, v)) in draws.iter().enumerate() {
        let lane = batch.lane_of[k];
        for (col, value) in batch
            .start
            .iter_mut()
            .zip([v.x, v.y, v.z, v.cx, v.sy, v.bank])
        {
            col[lane] = value;
        }
        // A whole horizon each, whatever the sample's length: the steps past it are ignored,
        // and a fixed count keeps the loop free of mispredicted exits.
        for (t, &x) in batch.drawn[off..off + h].iter().enumerate() {
            batch.noise[t * lanes + lane] = x;
        }
        off += lens[k].0;
    }
    batch.roll(kern);
    // Append in sample order: the vertices and the best, then their weights' prefix sums.
    let o = &batch.out;
    let base = g.tree.len();
    let total: usize = lens.iter().map(|l| l.1).sum();
    g.tree.reserve(total);
    let tree_ptr = g.tree.as_ptr();
    let spare = &mut g.tree.spare_capacity_mut()[..total];
    let mut best = g.best;
    let (mut best_clear, mut best_off, penalty) = (g.best_clear, g.best_off, g.penalty);
    let mut j = 0;
    for (k, (&(v0, _), &(_, kept))) in draws.iter().zip(lens.iter()).enumerate() {
        let lane = batch.lane_of[k];
        for t in 0..kept {
            let r = t * lanes + lane;
            let cost = o[6][r];
            if cost < best.0 {
                best = (cost, base + j);
            }
            // Fetch the lines AHEAD vertices on, one at a time, as the tree grows.
            let next = base + j + AHEAD;
            if next.is_multiple_of(2) {
                tree::prefetch::<true, _>(tree_ptr.wrapping_add(next));
                if next.is_multiple_of(8) {
                    g.sums.prefetch_write(next);
                }
            }
            let v = Vertex {
                x: o[0][r],
                y: o[1][r],
                z: o[2][r],
                cx: o[3][r],
                sy: o[4][r],
                bank: o[5][r],
                cost,
                parent: if t == 0 { v0 } else { base + j - 1 } as u32,
            };
            consider_end(p, penalty, &v, base + j, &mut best_clear, &mut best_off);
            spare[j].write(v);
            j += 1;
        }
    }
    // SAFETY: the loop above initialised exactly the first `total` spare slots.
    unsafe { g.tree.set_len(base + total) };
    g.best = best;
    (g.best_clear, g.best_off) = (best_clear, best_off);
    for (&(_, kept), &lane) in lens.iter().zip(&batch.lane_of) {
        g.sums
            .extend((0..kept).map(|t| o[7][t * lanes + lane] as f64));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{Scenario, spawn_start};
    use rand::SeedableRng;
    use std::cell::Cell;

    thread_local! {
        /// Samples this thread rolled out in lanes, of those the ones from near the map's
        /// edges (their lengths found by flying their positions first), and one at a time.
        pub(super) static ROUTED: Cell<(u64, u64, u64)> = const { Cell::new((0, 0, 0)) };
    }

    fn default_problem() -> (Scenario, ScenarioProblem) {
        let s = Scenario::load("scenarios/default.ron").expect("default.ron");
        let sp = ScenarioProblem::new(&s, 0).expect("problem");
        (s, sp)
    }

    /// The bits of everything a plan holds.
    fn bits(p: &Plan) -> Vec<u64> {
        let f = |x: f32| x.to_bits() as u64;
        let mut v = vec![
            p.tree_size as u64,
            p.rollout_steps,
            f(p.cost),
            p.predicted_in_field as u64,
        ];
        v.extend([f(p.predicted_stop.x), f(p.predicted_stop.y)]);
        v.extend(p.banks.iter().map(|&b| f(b)));
        for s in &p.states {
            v.extend([s.pos.x, s.pos.y, s.pos.z, s.dir.x, s.dir.y, s.bank].map(f));
        }
        v
    }

    /// Plans both ways from the same seed and requires plans equal bit for bit; returns how
    /// many samples the lane planner rolled out in lanes, how many of those started near
    /// the map's edges, and how many it rolled out one at a time.
    fn assert_same(
        sp: &ScenarioProblem,
        start: GliderState,
        cfg: &MctsConfig,
        seed: u64,
    ) -> (u64, u64, u64) {
        let p = sp.from(start);
        ROUTED.with(|r| r.set((0, 0, 0)));
        let lanes = plan(&p, cfg, &mut rand_pcg::Pcg64Mcg::seed_from_u64(seed));
        let routed = ROUTED.with(|r| r.get());
        let scalar = plan_scalar(&p, cfg, &mut rand_pcg::Pcg64Mcg::seed_from_u64(seed));
        assert_eq!(bits(&lanes), bits(&scalar), "start {start:?}, cfg {cfg:?}");
        // Only a start above the ceiling by more than a step's sink grows no tree.
        assert_eq!(
            lanes.tree_size > 1,
            start.pos.z < p.z_max + 3.85,
            "{start:?}"
        );
        routed
    }

    /// Recorded plans, so a change shared by both roll-out paths cannot slip through either.
    /// Re-recorded when the obstacle checks took the collision pass's rule: start 0's plan
    /// of 150 iterations now ends outside the field (its cost carries the penalty: no end it
    /// found is clear by that rule); start 3's is unchanged. (The
    /// shipped dataset and `models/default` came from the planner before that change.)
    #[test]
    fn plans_match_the_recorded_ones() {
        let (s, sp) = default_problem();
        for (i, tau, tree, steps, cost, len, banks) in [
            (
                0u32,
                1000.0f32,
                147048usize,
                147609u64,
                0x45caf2d5u32,
                256usize,
                [0xbe35e205u32, 0xbe57662c, 0x3e8c436c, 0x3e8e9b92],
            ),
            (
                3,
                40.0,
                147949,
                148375,
                0x45defe02,
                188,
                [0x3db4944c, 0x3e62ef63, 0x3e8058dd, 0xbd0ce468],
            ),
        ] {
            let cfg = MctsConfig {
                steps: 150,
                tau_m: tau,
                ..Default::default()
            };
            let p = sp.from(spawn_start(&s, 0, i, sp.tile_m));
            let r = plan(&p, &cfg, &mut rand_pcg::Pcg64Mcg::seed_from_u64(i as u64));
            assert_eq!(
                (
                    r.tree_size,
                    r.rollout_steps,
                    r.cost.to_bits(),
                    r.banks.len()
                ),
                (tree, steps, cost, len)
            );
            assert_eq!(
                r.banks[..4].iter().map(|b| b.to_bits()).collect::<Vec<_>>(),
                banks
            );
        }
    }

    #[test]
    fn lockstep_rollouts_plan_exactly_as_one_at_a_time() {
        let (s, sp) = default_problem();
        let cfg = MctsConfig {
            steps: 150,
            ..Default::default()
        };
        // Paper starts, with the default and a sharp temperature: nearly all in lanes.
        for i in 0..3 {
            let start = spawn_start(&s, 0, i, sp.tile_m);
            let (in_lanes, near_edges, alone) = assert_same(&sp, start, &cfg, i as u64);
            assert!(
                in_lanes > 20 * near_edges && alone == 0,
                "{in_lanes} {near_edges} {alone}"
            );
            let sharp = MctsConfig {
                tau_m: 40.0,
                ..cfg.clone()
            };
            assert!(assert_same(&sp, start, &sharp, 7 + i as u64).0 > 0);
        }
        // Sample counts that leave the last chunk of lanes part-filled, long and short horizons.
        let start = spawn_start(&s, 0, 5, sp.tile_m);
        for (samples, horizon) in [(7, 10), (33, 1), (100, 25)] {
            let c = MctsConfig {
                samples,
                horizon,
                steps: 60,
                ..cfg.clone()
            };
            assert!(assert_same(&sp, start, &c, 3).0 > 0);
        }
        // Low down, so roll-outs end on the ground; above the ceiling by more than a step's
        // sink, so the first step leaves f_constr; near a corner of the map, so starts near the
        // edges (some of whose roll-outs leave the map sideways) mix with the others; with
        // wind.
        let e = sp.grid.extent;
        let mut windy = sp.clone();
        windy.params.wind = Vec2::new(6.0, -4.0);
        for (problem, pos, mixed) in [
            (&sp, Vec3::new(0.5 * e, 0.5 * e, 40.0), false),
            (&sp, Vec3::new(0.5 * e, 0.5 * e, sp.z_max + 10.0), false),
            (&sp, Vec3::new(60.0, 80.0, 300.0), true),
            (&windy, spawn_start(&s, 0, 1, sp.tile_m).pos, false),
        ] {
            let start = GliderState::new(pos, 0.7);
            let (in_lanes, near_edges, alone) = assert_same(problem, start, &cfg, 11);
            assert!(near_edges > 0 || !mixed, "{pos}: {in_lanes} {near_edges}");
            assert_eq!(alone, 0, "{pos}");
            if pos.z < sp.z_max {
                assert!(in_lanes > near_edges, "{pos}: {in_lanes} {near_edges}");
            }
        }
        // A start near the west edge whose heading vector is not of unit length (the kernel
        // renormalises it on the way).
        let mut odd = GliderState::new(Vec3::new(370.0, 0.5 * e, 500.0), 0.0);
        odd.dir = Vec2::new(-2.0, 0.3);
        assert!(assert_same(&sp, odd, &cfg, 12).1 > 0);
    }

    #[test]
    fn problems_the_lanes_do_not_cover_plan_one_at_a_time() {
        let (s, sp) = default_problem();
        let cfg = MctsConfig {
            steps: 60,
            ..Default::default()
        };
        let start = spawn_start(&s, 0, 2, sp.tile_m);
        // A sink that grows with the bank, and a bank limit that turns more than 0.5 rad a step.
        let mut load = sp.clone();
        load.params.sink_model = SinkModel::LoadFactor;
        let mut steep = sp.clone();
        steep.params.c_phi = 2.0;
        steep.params.bank_limit = 80f32.to_radians();
        for problem in [&load, &steep] {
            let (in_lanes, _, alone) = assert_same(problem, start, &cfg, 4);
            assert!(in_lanes == 0 && alone > 0);
        }
    }
}
