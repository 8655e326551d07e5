//! IS-MCTS (PAPER §5, Algorithm 3): the demonstration planner and the `Mcts` controller.
//!
//! [`plan`] is a library function over the pure glide kernel — it never steps the World. The
//! tree is a set of struct-of-arrays columns (state, bank, parent) with an append-only prefix
//! sum of vertex weights, so drawing a vertex is a binary search. Each of `steps` iterations
//! draws `samples` vertices with probability proportional to their weight and rolls each out
//! `horizon` steps with the bank following a clamped random walk u_t ~ N(u_{t−1}, σ); every
//! roll-out state inside f_constr (on the map, 0 < z < z_max) becomes a vertex, and a
//! roll-out stops at its first violation. At the end the best vertex is backtracked to the
//! root.
//!
//! **Value.** The paper's weight 1 / (1 + d) with d the 3D distance to the goal is far too
//! flat: measured with the numpy reference, its best vertex stays hundreds of metres up and the
//! demonstrations never reach the ground. Here the cost of a vertex accounts for the height
//! still to lose on the fixed glide: it is the distance from the goal to the point where the
//! aircraft would *stop* if it flew straight on from that vertex (glide to the ground at V/Ż,
//! then the ground roll), plus a penalty of [`OFF_FIELD_PENALTY_M`] when that touchdown or
//! stopping point lies outside the target field. Vertices are drawn with weight
//! exp(−(cost − cost_root) / τ) (a softmax of −cost / τ, τ = 40 m by default): sharp enough to
//! dive on the few states whose straight glide ends in the field, while the random walk keeps
//! exploring. The plan is the path to the cheapest vertex followed by wings-level flight.
//!
//! [`MctsPlugin`]'s controller plans each `Mcts` aircraft at its first step (all aircraft in
//! parallel, each with its own random stream) and flies the plan; with `replan_every` it plans
//! again from its current state every that many steps.

pub mod dataset;

use crate::aircraft::dynamics::{clamp_bank, fly};
use crate::aircraft::{Active, AircraftRng, KinematicsQuery, glider_state};
use crate::prelude::*;
use crate::scenario::MctsConfig;
use rand::{Rng, RngExt};
use rand_distr::{Distribution, StandardNormal};

/// Cost added when the straight-glide touchdown or stop lies outside the target field, m.
pub const OFF_FIELD_PENALTY_M: f32 = 300.0;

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
    pub goal: crate::scenario::ResolvedGoal,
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
    /// Generates the group's map and resolves its goal (the error names the goal field).
    pub fn new(s: &Scenario, group: usize) -> Result<Self, crate::scenario::ScenarioError> {
        let g = &s.groups[group];
        let mi = s.map_index(g).unwrap_or(0);
        let m = &s.maps[mi];
        let grid = MapGrid::new(
            &m.name,
            m.seed,
            &m.terrain,
            crate::terrain::generate(&m.terrain, m.seed),
        );
        let (spec, field) = match &g.goal {
            Some(goal) => (goal.clone(), format!("groups[{group}].goal")),
            None => (s.goal.clone(), "goal".to_string()),
        };
        let goal =
            crate::scenario::resolve_goal(&grid, &spec).map_err(|msg| s.invalid(&field, msg))?;
        Ok(ScenarioProblem {
            grid,
            goal,
            params: g.aircraft.params(),
            tile_m: m.terrain.tile_m,
            z_max: s.limits.z_max_m,
            dt: s.limits.dt_s,
        })
    }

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

#[inline(always)]
fn in_field(p: &PlanProblem, q: Vec2) -> bool {
    let g = p.grid;
    if !g.contains(q.x, q.y) {
        return false;
    }
    let c = g.cell_clamped(q.x, q.y);
    g.data.fields[c] == p.field && g.data.kinds[c] == TerrainKind::Grass as u8
}

/// Cost of a state (see the module docs) and its straight-glide stopping point.
#[inline(always)]
pub fn state_cost(p: &PlanProblem, x: f32, y: f32, z: f32, cx: f32, sy: f32) -> (f32, Vec2, bool) {
    state_cost_within(p, f32::INFINITY, x, y, z, cx, sy)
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
/// (they cannot be in the field), with the same result.
#[inline(always)]
fn state_cost_within(
    p: &PlanProblem,
    radius: f32,
    x: f32,
    y: f32,
    z: f32,
    cx: f32,
    sy: f32,
) -> (f32, Vec2, bool) {
    let prm = p.params;
    let ground_speed = prm.airspeed + prm.wind.x * cx + prm.wind.y * sy;
    let glide = z.max(0.0) * ground_speed / prm.sink_rate;
    let dir = Vec2::new(cx, sy);
    let touchdown = Vec2::new(x, y) + dir * glide;
    let stop = touchdown + dir * (ground_speed * ground_speed / (2.0 * prm.roll_decel));
    let d = stop.distance(p.goal);
    let ok = d <= radius
        && touchdown.distance(p.goal) <= radius
        && in_field(p, stop)
        && in_field(p, touchdown);
    let cost = d + if ok { 0.0 } else { OFF_FIELD_PENALTY_M };
    (cost, stop, ok)
}

/// One tree vertex: 32 bytes, so fetching a drawn vertex touches one cache line.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
struct Vertex {
    x: f32,
    y: f32,
    z: f32,
    cx: f32,
    sy: f32,
    bank: f32,
    cost: f32,
    parent: u32,
}

/// Append-only prefix sums of vertex weights with a coarse index (the sum at the end of every
/// block of [`BLOCK`] vertices), so a draw is a search of the small coarse array and then of
/// one block instead of a binary search over the whole tree.
struct PrefixSums {
    fine: Vec<f64>,
    coarse: Vec<f64>,
}

const BLOCK: usize = 32;

impl PrefixSums {
    fn with_capacity(n: usize) -> Self {
        PrefixSums {
            fine: Vec::with_capacity(n),
            coarse: Vec::with_capacity(n / BLOCK + 1),
        }
    }

    #[inline]
    fn push(&mut self, w: f64) {
        let total = self.total() + w;
        self.fine.push(total);
        if self.fine.len().is_multiple_of(BLOCK) {
            self.coarse.push(total);
        }
    }

    #[inline]
    fn total(&self) -> f64 {
        self.fine.last().copied().unwrap_or(0.0)
    }

    /// The block whose weight interval holds `u` (0 ≤ u < total).
    #[inline]
    fn block(&self, u: f64) -> usize {
        self.coarse.partition_point(|&c| c <= u)
    }

    /// The vertex of block `b` whose weight interval holds `u`.
    #[inline]
    fn in_block(&self, b: usize, u: f64) -> usize {
        let lo = b * BLOCK;
        let hi = (lo + BLOCK).min(self.fine.len());
        (lo + self.fine[lo..hi].partition_point(|&c| c <= u)).min(self.fine.len() - 1)
    }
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
    let tr = h as i32 as f32;
    let i = if tr > h { tr - 1.0 } else { tr };
    let f = t - i;
    let p = 1.0
        + f * (std::f32::consts::LN_2
            + f * (0.240_226_5 + f * (0.055_504_11 + f * (0.009_618_129 + f * 0.001_333_355))));
    f32::from_bits(((i as i32 + 127) as u32) << 23) * p
}

thread_local! {
    /// Each thread's tree and prefix sums, reused from plan to plan (a fresh 80 MB tree per
    /// demonstration spends its time in page faults).
    static WORKSPACE: std::cell::RefCell<(Vec<Vertex>, PrefixSums)> =
        std::cell::RefCell::new((Vec::new(), PrefixSums::with_capacity(0)));
}

/// Plans from `p.start` (deterministic in `rng`).
pub fn plan(p: &PlanProblem, cfg: &MctsConfig, rng: &mut impl Rng) -> Plan {
    WORKSPACE.with(|w| {
        let mut w = w.borrow_mut();
        let (tree, sums) = &mut *w;
        plan_in(p, cfg, rng, tree, sums)
    })
}

fn plan_in(
    p: &PlanProblem,
    cfg: &MctsConfig,
    rng: &mut impl Rng,
    tree: &mut Vec<Vertex>,
    sums: &mut PrefixSums,
) -> Plan {
    let cap = 1 + cfg.steps as usize * cfg.samples as usize * cfg.horizon as usize;
    tree.clear();
    tree.reserve(cap);
    sums.fine.clear();
    sums.coarse.clear();
    sums.fine.reserve(cap);
    let s0 = p.start;
    let radius = field_radius(p);
    let (c0, _, _) = state_cost(p, s0.pos.x, s0.pos.y, s0.pos.z, s0.dir.x, s0.dir.y);
    let inv_tau = 1.0 / cfg.tau_m;
    // f32 is enough for the weight itself (cost differences of tens of τ at most); the
    // prefix sums accumulate in f64.
    let weight = |c: f32| fast_exp((c0 - c) * inv_tau) as f64;
    tree.push(Vertex {
        x: s0.pos.x,
        y: s0.pos.y,
        z: s0.pos.z,
        cx: s0.dir.x,
        sy: s0.dir.y,
        bank: s0.bank,
        cost: c0,
        parent: u32::MAX,
    });
    sums.push(weight(c0));
    let (extent, z_max, limit, dt) = (p.grid.extent, p.z_max, p.params.bank_limit, p.dt);
    let prm = *p.params;
    let sigma = cfg.sigma_rad;
    let mut best = (c0, 0usize);
    let mut rollout_steps = 0u64;
    let mut draws: Vec<(usize, Vertex)> = Vec::with_capacity(cfg.samples as usize);
    let mut us: Vec<(f64, usize)> = Vec::with_capacity(cfg.samples as usize);
    for _ in 0..cfg.steps {
        // Draw all of this iteration's vertices from the tree as it stands (Algorithm 3's
        // multinomial), then fetch them: the searches and loads are independent, so their
        // cache misses overlap instead of queueing one behind the other.
        let total = sums.total();
        draws.clear();
        us.clear();
        for _ in 0..cfg.samples {
            let u = rng.random::<f64>() * total;
            us.push((u, sums.block(u)));
        }
        for &(u, b) in &us {
            draws.push((sums.in_block(b, u), tree[0]));
        }
        for d in draws.iter_mut() {
            d.1 = tree[d.0];
        }
        for &(v0, start) in &draws {
            let mut v = v0;
            let Vertex {
                mut x,
                mut y,
                mut z,
                mut cx,
                mut sy,
                bank: mut ph,
                ..
            } = start;
            for _ in 0..cfg.horizon {
                let n: f32 = StandardNormal.sample(rng);
                ph = clamp_bank(ph + sigma * n, limit);
                (x, y, z, cx, sy) = fly(x, y, z, cx, sy, ph, &prm, dt);
                rollout_steps += 1;
                if !(x > 0.0 && x < extent && y > 0.0 && y < extent && z > 0.0 && z < z_max) {
                    break;
                }
                let (c, _, _) = state_cost_within(p, radius, x, y, z, cx, sy);
                let id = tree.len();
                tree.push(Vertex {
                    x,
                    y,
                    z,
                    cx,
                    sy,
                    bank: ph,
                    cost: c,
                    parent: v as u32,
                });
                sums.push(weight(c));
                if c < best.0 {
                    best = (c, id);
                }
                v = id;
            }
        }
    }
    // Backtrack.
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
        rollout_steps,
    }
}

/// Per-aircraft state of the MCTS controller.
#[derive(Component, Clone, Debug, Default)]
pub struct MctsPilot {
    /// The plan being flown (empty until the first plan).
    pub banks: Vec<f32>,
    /// Step at which the plan started.
    pub plan_step: u64,
    /// Whether a plan exists.
    pub planned: bool,
}

/// Registers the set-up observer and [`fly_mcts`] in `SimSystems::Control`.
pub struct MctsPlugin;

impl Plugin for MctsPlugin {
    fn build(&self, app: &mut App) {
        app.add_observer(setup_mcts);
        app.add_systems(
            SimSchedule,
            (fly_mcts, fly_replay).in_set(SimSystems::Control),
        );
        // Before the termination pass: the schedule applies its removal of `Active` before
        // the Log set, which would miss the step in which a trial ends.
        app.add_systems(
            SimSchedule,
            log_trajectories
                .in_set(SimSystems::Termination)
                .before(crate::episode::terminate_trials),
        );
    }
}

fn setup_mcts(add: On<Add<ControllerSpec>>, q: Query<&ControllerSpec>, mut commands: Commands) {
    if let Ok(ControllerSpec::Mcts(_)) = q.get(add.entity) {
        commands.entity(add.entity).insert(MctsPilot::default());
    }
}

/// The columns the MCTS controller reads and writes.
pub type MctsQuery = (
    KinematicsQuery,
    &'static ControllerSpec,
    &'static AircraftType,
    &'static MapId,
    &'static Goal,
    &'static mut MctsPilot,
    &'static mut ControlInput,
    &'static mut AircraftRng,
);

/// Plans where due (in parallel) and writes each MCTS aircraft's bank for this step.
pub fn fly_mcts(
    clock: Res<SimClock>,
    cfg: Res<SimConfig>,
    table: Res<AircraftTable>,
    maps: Query<(&MapId, &MapGrid)>,
    mut q: Query<MctsQuery, With<Active>>,
) {
    let grids: Vec<(MapId, &MapGrid)> = maps.iter().map(|(i, g)| (*i, g)).collect();
    let (step, dt, z_max) = (clock.step, clock.dt, cfg.z_max);
    let table = &table.0;
    q.par_iter_mut()
        .for_each(|(k, spec, ty, map, goal, mut pilot, mut input, mut rng)| {
            let ControllerSpec::Mcts(mc) = spec else {
                return;
            };
            let s = glider_state(k);
            if s.phase != Phase::Flying {
                return;
            }
            let due = !pilot.planned
                || (mc.replan_every > 0 && step >= pilot.plan_step + mc.replan_every as u64);
            if due {
                let Some((_, grid)) = grids.iter().find(|(i, _)| i == map) else {
                    return;
                };
                let problem = PlanProblem {
                    start: s,
                    params: &table[ty.0 as usize],
                    grid,
                    goal: goal.pos,
                    field: goal.field,
                    z_max,
                    dt,
                };
                let p = plan(&problem, mc, &mut rng.0);
                pilot.banks = p.banks;
                pilot.plan_step = step;
                pilot.planned = true;
            }
            let i = (step - pilot.plan_step) as usize;
            input.bank = pilot.banks.get(i).copied().unwrap_or(0.0);
        });
}

/// A fixed bank sequence to fly (one per step from the start), then wings level: how the
/// dataset job replays plans in the full simulation.
#[derive(Component, Clone, Debug, Default, PartialEq)]
pub struct ReplayBanks(pub Vec<f32>);

/// Every step's (x, y, z, θ, applied bank) of an aircraft that carries it.
#[derive(Component, Clone, Debug, Default, PartialEq)]
pub struct TrajectoryLog(pub Vec<[f32; 5]>);

/// Writes the replayed bank of this step.
pub fn fly_replay(
    clock: Res<SimClock>,
    mut q: Query<(&ReplayBanks, &mut ControlInput), With<Active>>,
) {
    let i = clock.step as usize;
    for (b, mut input) in &mut q {
        input.bank = b.0.get(i).copied().unwrap_or(0.0);
    }
}

/// Appends this step's state to each trajectory log.
pub fn log_trajectories(
    table: Res<AircraftTable>,
    mut q: Query<
        (
            KinematicsQuery,
            &ControlInput,
            &AircraftType,
            &mut TrajectoryLog,
        ),
        With<Active>,
    >,
) {
    for (k, u, ty, mut log) in &mut q {
        let s = glider_state(k);
        let bank = crate::aircraft::lanes::applied_bank(u.bank, &table.0[ty.0 as usize], s.phase);
        log.0.push([s.pos.x, s.pos.y, s.pos.z, s.heading(), bank]);
    }
}
