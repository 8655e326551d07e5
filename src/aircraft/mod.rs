//! Aircraft: components and the dynamics system.
//!
//! [`AircraftPlugin`] puts [`integrate_glide`] in [`SimSystems::Dynamics`].
//!
//! The kinematic state lives in struct-of-arrays columns — one component per hot scalar:
//! [`PosX`], [`PosY`], [`PosZ`], [`DirX`], [`DirY`] (unit heading vector), plus the flight
//! [`dynamics::Phase`] and the rarely touched [`GlideAux`] — so that bevy's contiguous
//! iteration hands the dynamics system plain `f32` slices that the batch kernel
//! ([`lanes::advance`]) vectorises. [`glider_state`] assembles the same data into the
//! kernel's [`GliderState`] for anyone who wants one aircraft (controllers, tests, planners).
//!
//! The dynamics pass also classifies each aircraft in [`StepFlags`] (near the ground, out of
//! bounds, stopped), so the collision and termination passes only touch the few that need
//! them. Glide parameters are shared per aircraft type: each aircraft holds an
//! [`AircraftType`] index into the [`AircraftTable`] resource.
//!
//! Other components: [`ControlInput`] (the controller's bank command), [`Surface`] (terrain
//! under the aircraft), [`Goal`], [`AircraftId`], [`AircraftRng`] and the [`Active`] marker
//! that is removed when the aircraft's trial ends. [`AircraftBundle`] holds only these: the
//! plugins that work on aircraft attach their own components (collision's `Contact`, health's
//! `Health`, a controller's config), and the episode plugin counts trials with hooks on
//! [`Active`]. [`StepSummary`] is the OR of the step's flags, so later passes can skip a step
//! in which nothing happened.

pub mod dynamics;
pub mod lanes;

use crate::sim::{SimClock, SimConfig, SimSystems};
use crate::terrain::{MapGrid, MapId};
use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;
use dynamics::{GlideParams, GliderState, Phase};
use glam::{Vec2, Vec3};

/// East position, m.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq)]
#[repr(transparent)]
pub struct PosX(pub f32);
/// North position, m.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq)]
#[repr(transparent)]
pub struct PosY(pub f32);
/// Height above ground, m.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq)]
#[repr(transparent)]
pub struct PosZ(pub f32);
/// cos θ of the heading.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq)]
#[repr(transparent)]
pub struct DirX(pub f32);
/// sin θ of the heading.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq)]
#[repr(transparent)]
pub struct DirY(pub f32);

/// State that only the scalar kernel keeps up to date: valid for aircraft near the ground
/// ([`StepFlags::LOW`]) and for all aircraft on the ground.
#[derive(Component, Clone, Copy, Debug, Default, PartialEq)]
pub struct GlideAux {
    /// Position at the start of the last step (the swept segment for collisions).
    pub prev: Vec3,
    /// Ground speed while rolling, m/s.
    pub speed: f32,
    /// Bank applied during the last scalar step, rad.
    pub bank: f32,
}

bitflags::bitflags! {
    /// What the last step did to an aircraft, one byte per aircraft so that the later passes
    /// scan a dense column. The dynamics pass ([`lanes::advance`]) writes `LOW`, `OUT` and
    /// `STOPPED`; the damage pass of [`crate::health`] adds `DEAD`; the termination pass of
    /// [`crate::episode`] reads them all.
    #[derive(Component, Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
    #[repr(transparent)]
    pub struct StepFlags: u8 {
        /// Below the obstacle ceiling of its map or on the ground: the collision pass must look.
        const LOW = 1;
        /// Outside f_constr (left the map or climbed above the ceiling).
        const OUT = 2;
        /// Stopped on the ground.
        const STOPPED = 4;
        /// Health exhausted (set by the damage pass).
        const DEAD = 8;
        /// The flags that end a trial.
        const ENDS = 2 | 4 | 8;
        // Bit 7 is the batch kernel's internal "needs the scalar kernel" mark.
        const _ = !0;
    }
}

/// The read-only columns that make up an aircraft's kinematic state.
#[derive(bevy_ecs::query::QueryData)]
pub struct KinematicsQuery {
    /// East, m.
    pub x: &'static PosX,
    /// North, m.
    pub y: &'static PosY,
    /// Up, m.
    pub z: &'static PosZ,
    /// cos θ.
    pub dx: &'static DirX,
    /// sin θ.
    pub dy: &'static DirY,
    /// Flight phase.
    pub phase: &'static Phase,
    /// State kept by the scalar kernel.
    pub aux: &'static GlideAux,
}

/// The kinematic columns of one aircraft (one item of [`KinematicsQuery`]).
pub type Kinematics<'w, 's> = KinematicsQueryItem<'w, 's>;

impl KinematicsQueryItem<'_, '_> {
    /// The kernel's [`GliderState`].
    #[inline]
    pub fn state(&self) -> GliderState {
        GliderState {
            pos: Vec3::new(self.x.0, self.y.0, self.z.0),
            dir: Vec2::new(self.dx.0, self.dy.0),
            prev: self.aux.prev,
            bank: self.aux.bank,
            speed: self.aux.speed,
            phase: *self.phase,
        }
    }
}

/// Assembles the kernel's [`GliderState`] from an aircraft's columns.
#[inline]
pub fn glider_state(k: Kinematics) -> GliderState {
    k.state()
}

/// The columns of a state, to insert or spawn.
pub fn kinematics_bundle(s: &GliderState) -> (PosX, PosY, PosZ, DirX, DirY, Phase, GlideAux) {
    (
        PosX(s.pos.x),
        PosY(s.pos.y),
        PosZ(s.pos.z),
        DirX(s.dir.x),
        DirY(s.dir.y),
        s.phase,
        GlideAux {
            prev: s.prev,
            speed: s.speed,
            bank: s.bank,
        },
    )
}

/// The bank command a controller writes each step, rad (clamped by the dynamics).
#[derive(Component, Clone, Copy, Debug, Default, PartialEq)]
#[repr(transparent)]
pub struct ControlInput {
    /// Commanded bank, rad (positive turns towards +θ, i.e. left/counter-clockwise).
    pub bank: f32,
}

/// Index of the aircraft's parameters in [`AircraftTable`].
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct AircraftType(pub u16);

/// Glide parameters of every aircraft type in the world.
#[derive(Resource, Clone, Debug, Default)]
pub struct AircraftTable(pub Vec<GlideParams>);

/// Terrain kind under the aircraft after the last dynamics pass (`TerrainKind as u8`).
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(transparent)]
pub struct Surface(pub u8);

/// Marker: the aircraft's trial is still running.
#[derive(Component, Clone, Copy, Debug, Default)]
pub struct Active;

/// Where the aircraft should land.
#[derive(Component, Clone, Copy, Debug, PartialEq)]
pub struct Goal {
    /// Goal point on the ground, m.
    pub pos: Vec2,
    /// Voronoi field id of the target field.
    pub field: u32,
}

/// Stable identity of an aircraft: its group (scenario order) and index within the group.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct AircraftId {
    /// Group index.
    pub group: u16,
    /// Index within the group.
    pub index: u32,
}

/// The aircraft's own random stream (for stochastic controllers), seeded from the scenario
/// seed and its identity, so results never depend on the thread count.
#[derive(Component, Clone, Debug)]
pub struct AircraftRng(pub rand_pcg::Pcg64Mcg);

/// Bitwise OR of every aircraft's step flags this step (dynamics and damage write it; the
/// collision and termination passes skip the step when their bits are clear).
#[derive(Resource, Debug, Default)]
pub struct StepSummary(std::sync::atomic::AtomicU8);

impl StepSummary {
    /// Adds flags.
    pub fn add(&self, f: StepFlags) {
        self.0
            .fetch_or(f.bits(), std::sync::atomic::Ordering::Relaxed);
    }

    /// The flags so far.
    pub fn get(&self) -> StepFlags {
        StepFlags::from_bits_retain(self.0.load(std::sync::atomic::Ordering::Relaxed))
    }

    /// Clears for a new step.
    pub fn clear(&self) {
        self.0.store(0, std::sync::atomic::Ordering::Relaxed);
    }
}

/// Puts [`integrate_glide`] in [`SimSystems::Dynamics`].
#[derive(Default)]
pub struct AircraftPlugin;

impl Plugin for AircraftPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<AircraftTable>();
        app.init_resource::<StepSummary>();
        app.add_systems(
            crate::sim::SimSchedule,
            integrate_glide.in_set(SimSystems::Dynamics),
        );
    }
}

/// The columns the dynamics pass reads and writes.
pub type DynamicsQuery = (
    &'static mut PosX,
    &'static mut PosY,
    &'static mut PosZ,
    &'static mut DirX,
    &'static mut DirY,
    &'static mut Phase,
    &'static mut GlideAux,
    &'static ControlInput,
    &'static AircraftType,
    &'static MapId,
    &'static mut Surface,
    &'static mut StepFlags,
);

/// Steps every active aircraft: table by table, in runs of one aircraft type on one map, with
/// the batch kernel [`lanes::advance`] (in parallel over tables and chunks when the world is
/// large).
pub fn integrate_glide(
    clock: Res<SimClock>,
    cfg: Res<SimConfig>,
    status: Res<crate::sim::SimStatus>,
    summary: Res<StepSummary>,
    table: Res<AircraftTable>,
    maps: Query<(&MapId, &MapGrid)>,
    mut q: Query<DynamicsQuery, With<Active>>,
) {
    let grids = crate::terrain::grids_by_id(&maps);
    let (dt, z_max, table) = (clock.dt, cfg.z_max, &table.0[..]);
    summary.clear();
    let summary = &*summary;
    let run = |cols: DynamicsCols| summary.add(advance_runs(cols, &grids, table, dt, z_max));
    if status.parallel {
        let Ok(it) = q.contiguous_par_iter_mut() else {
            unreachable!("aircraft components are table-stored, so the query is dense")
        };
        it.for_each(|c| run(split(c)));
    } else {
        let Ok(it) = q.contiguous_iter_mut() else {
            unreachable!("aircraft components are table-stored, so the query is dense")
        };
        for c in it {
            run(split(c));
        }
    }
}

type DynamicsItem<'w> = <DynamicsQuery as bevy_ecs::query::ContiguousQueryData>::Contiguous<'w, 'w>;

/// Plain slices of one table's dynamics columns.
pub struct DynamicsCols<'a> {
    x: &'a mut [PosX],
    y: &'a mut [PosY],
    z: &'a mut [PosZ],
    dx: &'a mut [DirX],
    dy: &'a mut [DirY],
    phase: &'a mut [Phase],
    aux: &'a mut [GlideAux],
    cmd: &'a [ControlInput],
    ty: &'a [AircraftType],
    map: &'a [MapId],
    surface: &'a mut [Surface],
    flags: &'a mut [StepFlags],
}

fn split(c: DynamicsItem<'_>) -> DynamicsCols<'_> {
    let (
        mut x,
        mut y,
        mut z,
        mut dx,
        mut dy,
        mut phase,
        mut aux,
        cmd,
        ty,
        map,
        mut surface,
        mut flags,
    ) = c;
    // The kinematic columns change every step; nothing reads their change ticks, so the
    // per-row tick writes are skipped.
    let x = x.bypass_change_detection() as *mut [PosX];
    let y = y.bypass_change_detection() as *mut [PosY];
    let z = z.bypass_change_detection() as *mut [PosZ];
    let dx = dx.bypass_change_detection() as *mut [DirX];
    let dy = dy.bypass_change_detection() as *mut [DirY];
    let phase = phase.bypass_change_detection() as *mut [Phase];
    let aux = aux.bypass_change_detection() as *mut [GlideAux];
    let surface = surface.bypass_change_detection() as *mut [Surface];
    let flags = flags.bypass_change_detection() as *mut [StepFlags];
    // SAFETY: each pointer comes from a distinct column slice that the query item borrows
    // for 'w; the item is consumed here, so the slices are the only access.
    unsafe {
        DynamicsCols {
            x: &mut *x,
            y: &mut *y,
            z: &mut *z,
            dx: &mut *dx,
            dy: &mut *dy,
            phase: &mut *phase,
            aux: &mut *aux,
            cmd,
            ty,
            map,
            surface: &mut *surface,
            flags: &mut *flags,
        }
    }
}

/// Reinterprets a column of `repr(transparent)` newtypes as its inner scalars.
///
/// # Safety
/// `A` must be a `#[repr(transparent)]` wrapper of `B` (same size, alignment and validity).
unsafe fn cast<A, B>(s: &mut [A]) -> &mut [B] {
    assert_eq!(std::mem::size_of::<A>(), std::mem::size_of::<B>());
    assert_eq!(std::mem::align_of::<A>(), std::mem::align_of::<B>());
    // SAFETY: the caller guarantees the layouts match; the length and lifetime carry over.
    unsafe { std::slice::from_raw_parts_mut(s.as_mut_ptr() as *mut B, s.len()) }
}

/// End of the run of equal (type, map) starting at `start`: whole chunks are compared with a
/// branch-free fold (it vectorises), the exact end is found inside the first unequal chunk.
fn run_end(ty: &[AircraftType], map: &[MapId], start: usize) -> usize {
    const CHUNK: usize = 64;
    let (t, m) = (ty[start].0, map[start].0);
    let n = ty.len();
    let mut i = start;
    while i + CHUNK <= n {
        let same = ty[i..i + CHUNK]
            .iter()
            .zip(&map[i..i + CHUNK])
            .fold(true, |a, (x, y)| a & (x.0 == t) & (y.0 == m));
        if !same {
            break;
        }
        i += CHUNK;
    }
    while i < n && ty[i].0 == t && map[i].0 == m {
        i += 1;
    }
    i
}

fn advance_runs(
    c: DynamicsCols,
    grids: &[Option<&MapGrid>],
    table: &[GlideParams],
    dt: f32,
    z_max: f32,
) -> StepFlags {
    let mut any = StepFlags::empty();
    let n = c.x.len();
    let (mut x, mut y, mut z, mut dx, mut dy) = (c.x, c.y, c.z, c.dx, c.dy);
    let (mut phase, mut aux, mut cmd, mut surface, mut flags) =
        (c.phase, c.aux, c.cmd, c.surface, c.flags);
    let mut start = 0;
    while start < n {
        let (t, m) = (c.ty[start], c.map[start]);
        let end = run_end(c.ty, c.map, start);
        let k = end - start;
        let (x0, x1) = std::mem::take(&mut x).split_at_mut(k);
        let (y0, y1) = std::mem::take(&mut y).split_at_mut(k);
        let (z0, z1) = std::mem::take(&mut z).split_at_mut(k);
        let (dx0, dx1) = std::mem::take(&mut dx).split_at_mut(k);
        let (dy0, dy1) = std::mem::take(&mut dy).split_at_mut(k);
        let (p0, p1) = std::mem::take(&mut phase).split_at_mut(k);
        let (a0, a1) = std::mem::take(&mut aux).split_at_mut(k);
        let (c0, c1) = cmd.split_at(k);
        let (s0, s1) = std::mem::take(&mut surface).split_at_mut(k);
        let (f0, f1) = std::mem::take(&mut flags).split_at_mut(k);
        (x, y, z, dx, dy, phase, aux, cmd, surface, flags) =
            (x1, y1, z1, dx1, dy1, p1, a1, c1, s1, f1);
        if let Some(Some(grid)) = grids.get(m.0 as usize) {
            let ctx = lanes::LaneCtx::for_map(grid, &table[t.0 as usize], dt, z_max);
            // SAFETY: PosX … DirY are `repr(transparent)` over f32.
            let (x0, y0, z0, dx0, dy0) =
                unsafe { (cast(x0), cast(y0), cast(z0), cast(dx0), cast(dy0)) };
            any |= lanes::advance(
                &ctx,
                lanes::Lanes {
                    x: x0,
                    y: y0,
                    z: z0,
                    dx: dx0,
                    dy: dy0,
                    phase: p0,
                    aux: a0,
                    cmd: c0,
                    surface: s0,
                    flags: f0,
                },
            );
        }
        start = end;
    }
    any
}

/// The aircraft's own components. The plugins that work on aircraft attach theirs when
/// [`Active`] is inserted (required components: `Contact` by collision, `Health` and
/// `DestroyedCrops` by health), so leaving a plugin out leaves its components out too.
pub type AircraftBundle = (
    (PosX, PosY, PosZ, DirX, DirY, Phase, GlideAux, StepFlags),
    (ControlInput, AircraftType, Surface, MapId),
    (Goal, AircraftId, AircraftRng, Active),
);

/// Everything the aircraft module needs to spawn one aircraft.
#[derive(Clone, Debug)]
pub struct AircraftSpawn {
    /// Initial kinematic state.
    pub state: GliderState,
    /// Index into [`AircraftTable`].
    pub ty: AircraftType,
    /// Its map.
    pub map: MapId,
    /// Its goal.
    pub goal: Goal,
    /// Identity.
    pub id: AircraftId,
    /// Seed of its random stream.
    pub rng_seed: u64,
    /// Terrain kind under the start (`TerrainKind as u8`).
    pub surface: u8,
}

impl AircraftSpawn {
    /// The aircraft's components.
    pub fn bundle(self) -> AircraftBundle {
        use rand::SeedableRng;
        let (px, py, pz, dx, dy, ph, aux) = kinematics_bundle(&self.state);
        (
            (px, py, pz, dx, dy, ph, aux, StepFlags::default()),
            (
                ControlInput::default(),
                self.ty,
                Surface(self.surface),
                self.map,
            ),
            (
                self.goal,
                self.id,
                AircraftRng(rand_pcg::Pcg64Mcg::seed_from_u64(self.rng_seed)),
                Active,
            ),
        )
    }
}

/// Spawns one aircraft with `extra` components (its health, its controller's config); the
/// episode plugin's hooks on [`Active`] count it.
pub fn spawn_aircraft(world: &mut World, a: AircraftSpawn, extra: impl Bundle) -> Entity {
    world.spawn((a.bundle(), extra)).id()
}
