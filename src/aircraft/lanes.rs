//! The batch form of the glide step over struct-of-arrays columns: one fused pass that moves
//! every airborne aircraft, looks up the tile under it and classifies it, so the rarer work
//! (swept collision near the ground, ground roll, termination) only visits the few aircraft
//! that need it.
//!
//! The ECS dynamics system hands this kernel the component columns of each table (bevy's
//! contiguous iteration gives plain slices), and the benchmark's hand-written loop hands it
//! plain `Vec`s: both run exactly this code. The common lane — airborne, staying above the
//! tallest obstacle of the map — is branch-free and vectorises; it is compiled for AVX-512
//! and AVX2 as well as the baseline and picked at run time (the arithmetic is the same IEEE
//! operations in every version: no fused multiply-add is formed, so results do not depend on
//! the CPU). Every other lane is finished by the scalar kernel [`super::dynamics::step`].

use super::dynamics::{GlideParams, GliderState, Phase, SinkModel, clamp_bank, fly_small, step};
use super::{ControlInput, GlideAux, StepFlags, Surface};
use crate::terrain::ROLL_FRICTION;
use glam::{Vec2, Vec3};

// The kernel works on the flags' bytes: the vector lanes write plain u8.
const LOW: u8 = StepFlags::LOW.bits();
const OUT: u8 = StepFlags::OUT.bits();
const STOPPED: u8 = StepFlags::STOPPED.bits();
/// Internal: the lane needs the scalar kernel.
const FIX: u8 = 128;

/// What the batch kernel needs to know about the world of one run of aircraft.
#[derive(Clone, Copy, Debug)]
pub struct LaneCtx<'a> {
    /// Glide parameters of the run.
    pub params: &'a GlideParams,
    /// Step length, s.
    pub dt: f32,
    /// Tallest obstacle of the map, m (at least 0).
    pub ceiling: f32,
    /// Map side, m.
    pub extent: f32,
    /// Ceiling of f_constr, m.
    pub z_max: f32,
    /// Terrain kind per tile, row-major, widened to u32 so the look-up vectorises as a gather
    /// ([`MapGrid::kinds_wide`](crate::terrain::MapGrid::kinds_wide)).
    pub kinds: &'a [u32],
    /// Tiles per side.
    pub size: u32,
    /// 1 / tile size.
    pub inv_tile: f32,
}

impl<'a> LaneCtx<'a> {
    /// The context of aircraft with parameters `params` on `grid`.
    pub fn for_map(
        grid: &'a crate::terrain::MapGrid,
        params: &'a GlideParams,
        dt: f32,
        z_max: f32,
    ) -> Self {
        LaneCtx {
            params,
            dt,
            ceiling: grid.data.max_obstacle_height,
            extent: grid.extent,
            z_max,
            kinds: &grid.kinds_wide,
            size: grid.size,
            inv_tile: grid.inv_tile,
        }
    }

    #[inline(always)]
    fn kind_at(&self, x: f32, y: f32) -> u8 {
        let last = self.size as i32 - 1;
        let ix = ((x * self.inv_tile) as i32).clamp(0, last);
        let iy = ((y * self.inv_tile) as i32).clamp(0, last);
        let i = (iy * self.size as i32 + ix) as usize;
        // SAFETY: ix, iy are clamped to [0, size), and kinds has size² entries (checked in
        // `advance`).
        unsafe { *self.kinds.get_unchecked(i) as u8 }
    }

    #[inline(always)]
    fn outside(&self, x: f32, y: f32, z: f32) -> bool {
        !(x >= 0.0 && x < self.extent && y >= 0.0 && y < self.extent && z <= self.z_max)
    }
}

/// The columns of one run of aircraft (all slices the same length).
pub struct Lanes<'a> {
    /// East, m.
    pub x: &'a mut [f32],
    /// North, m.
    pub y: &'a mut [f32],
    /// Up, m.
    pub z: &'a mut [f32],
    /// cos θ.
    pub dx: &'a mut [f32],
    /// sin θ.
    pub dy: &'a mut [f32],
    /// Flight phase.
    pub phase: &'a mut [Phase],
    /// Rarely used state.
    pub aux: &'a mut [GlideAux],
    /// Bank commands.
    pub cmd: &'a [ControlInput],
    /// Terrain kind under each aircraft (written).
    pub surface: &'a mut [Surface],
    /// Step flags (written).
    pub flags: &'a mut [StepFlags],
}

/// Advances one run of aircraft by one step (see the module docs). Returns the bitwise OR of
/// the lanes' new step flags, so later passes can skip a step in which nothing happened.
pub fn advance(ctx: &LaneCtx, l: Lanes) -> StepFlags {
    StepFlags::from_bits_retain(advance_bits(ctx, l))
}

fn advance_bits(ctx: &LaneCtx, l: Lanes) -> u8 {
    let n = l.x.len();
    assert!(
        l.y.len() == n
            && l.z.len() == n
            && l.dx.len() == n
            && l.dy.len() == n
            && l.phase.len() == n
            && l.aux.len() == n
            && l.cmd.len() == n
            && l.surface.len() == n
            && l.flags.len() == n,
        "lane columns differ in length"
    );
    assert_eq!(
        ctx.kinds.len(),
        (ctx.size * ctx.size) as usize,
        "kinds grid size"
    );
    let vector_ok = ctx.params.sink_model == SinkModel::Constant
        && (ctx.params.c_phi * ctx.params.bank_limit * ctx.dt).abs() <= 0.5;
    let mut l = l;
    let any = if vector_ok {
        fast_pass(ctx, &mut l)
    } else {
        for f in l.flags.iter_mut() {
            *f = StepFlags::from_bits_retain(FIX);
        }
        FIX
    };
    if any & FIX != 0 {
        fix_pass(ctx, l) | (any & !FIX)
    } else {
        any
    }
}

fn fast_pass(ctx: &LaneCtx, l: &mut Lanes) -> u8 {
    let n = l.x.len();
    let (x, y, z, dx, dy) = (&mut *l.x, &mut *l.y, &mut *l.z, &mut *l.dx, &mut *l.dy);
    // SAFETY: `Phase` is `repr(u8)` (read only as bytes here); `ControlInput`, `Surface` and
    // `StepFlags` are `repr(transparent)` over f32 / u8, and every u8 is a valid `Surface` and
    // `StepFlags`. The new slices reborrow the columns exclusively for this call.
    let (phase, cmd, surface, flags) = unsafe {
        (
            std::slice::from_raw_parts(l.phase.as_ptr() as *const u8, n),
            std::slice::from_raw_parts(l.cmd.as_ptr() as *const f32, n),
            std::slice::from_raw_parts_mut(l.surface.as_mut_ptr() as *mut u8, n),
            std::slice::from_raw_parts_mut(l.flags.as_mut_ptr() as *mut u8, n),
        )
    };
    #[cfg(target_arch = "x86_64")]
    {
        let bits = std::is_x86_feature_detected!("bmi1")
            && std::is_x86_feature_detected!("bmi2")
            && std::is_x86_feature_detected!("lzcnt")
            && std::is_x86_feature_detected!("popcnt");
        if bits
            && std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512bw")
            && std::is_x86_feature_detected!("avx512vl")
            && std::is_x86_feature_detected!("avx512dq")
            && std::is_x86_feature_detected!("avx2")
        {
            // SAFETY: the CPU has the features the function was compiled for.
            return unsafe { fast_avx512(ctx, x, y, z, dx, dy, phase, cmd, surface, flags) };
        }
        if bits && std::is_x86_feature_detected!("avx2") {
            // SAFETY: as above.
            return unsafe { fast_avx2(ctx, x, y, z, dx, dy, phase, cmd, surface, flags) };
        }
    }
    fast_body(ctx, x, y, z, dx, dy, phase, cmd, surface, flags)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,bmi1,bmi2,lzcnt,popcnt")]
#[allow(clippy::too_many_arguments)]
unsafe fn fast_avx512(
    ctx: &LaneCtx,
    x: &mut [f32],
    y: &mut [f32],
    z: &mut [f32],
    dx: &mut [f32],
    dy: &mut [f32],
    phase: &[u8],
    cmd: &[f32],
    surface: &mut [u8],
    flags: &mut [u8],
) -> u8 {
    fast_body(ctx, x, y, z, dx, dy, phase, cmd, surface, flags)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2,lzcnt,popcnt")]
#[allow(clippy::too_many_arguments)]
unsafe fn fast_avx2(
    ctx: &LaneCtx,
    x: &mut [f32],
    y: &mut [f32],
    z: &mut [f32],
    dx: &mut [f32],
    dy: &mut [f32],
    phase: &[u8],
    cmd: &[f32],
    surface: &mut [u8],
    flags: &mut [u8],
) -> u8 {
    fast_body(ctx, x, y, z, dx, dy, phase, cmd, surface, flags)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn fast_body(
    ctx: &LaneCtx,
    x: &mut [f32],
    y: &mut [f32],
    z: &mut [f32],
    dx: &mut [f32],
    dy: &mut [f32],
    phase: &[u8],
    cmd: &[f32],
    surface: &mut [u8],
    flags: &mut [u8],
) -> u8 {
    let n = x.len();
    let (x, y, z, dx, dy) = (
        &mut x[..n],
        &mut y[..n],
        &mut z[..n],
        &mut dx[..n],
        &mut dy[..n],
    );
    let (phase, cmd, surface, flags) = (&phase[..n], &cmd[..n], &mut surface[..n], &mut flags[..n]);
    // Copies into locals: the compiler then knows no store below can change them, which is
    // what lets the loop vectorise.
    let p = *ctx.params;
    let p = &p;
    let c = LaneCtx { ..*ctx };
    let ctx = &c;
    let floor = ctx.ceiling.max(0.0);
    // Chunks that stay in L1: first the arithmetic (vectorised), then the tile look-ups
    // (gathers) over the same, still cached, positions.
    const CHUNK: usize = 512;
    let mut any = 0u8;
    let mut start = 0;
    while start < n {
        let end = (start + CHUNK).min(n);
        let (x, y, z) = (&mut x[start..end], &mut y[start..end], &mut z[start..end]);
        let (dx, dy) = (&mut dx[start..end], &mut dy[start..end]);
        let (phase, cmd) = (&phase[start..end], &cmd[start..end]);
        let (surface, flags) = (&mut surface[start..end], &mut flags[start..end]);
        let m = x.len();
        let (y, z, dx, dy, phase, cmd, flags) = (
            &mut y[..m],
            &mut z[..m],
            &mut dx[..m],
            &mut dy[..m],
            &phase[..m],
            &cmd[..m],
            &mut flags[..m],
        );
        for i in 0..m {
            let b = clamp_bank(cmd[i], p.bank_limit);
            let (nx, ny, nz, ncx, nsy) = fly_small(x[i], y[i], z[i], dx[i], dy[i], b, p, ctx.dt);
            let simple = phase[i] == Phase::Flying as u8 && nz > floor;
            x[i] = if simple { nx } else { x[i] };
            y[i] = if simple { ny } else { y[i] };
            z[i] = if simple { nz } else { z[i] };
            dx[i] = if simple { ncx } else { dx[i] };
            dy[i] = if simple { nsy } else { dy[i] };
            let inside =
                nx >= 0.0 && nx < ctx.extent && ny >= 0.0 && ny < ctx.extent && nz <= ctx.z_max;
            let out = if inside { 0 } else { OUT };
            let f = if simple { out } else { FIX };
            flags[i] = f;
            any |= f;
        }
        let surface = &mut surface[..m];
        for i in 0..m {
            surface[i] = ctx.kind_at(x[i], y[i]);
        }
        start = end;
    }
    any
}

fn fix_pass(ctx: &LaneCtx, l: Lanes) -> u8 {
    let p = ctx.params;
    let mut any = 0u8;
    for i in 0..l.x.len() {
        if l.flags[i].bits() & FIX == 0 {
            continue;
        }
        let s = GliderState {
            pos: Vec3::new(l.x[i], l.y[i], l.z[i]),
            dir: Vec2::new(l.dx[i], l.dy[i]),
            prev: l.aux[i].prev,
            bank: l.aux[i].bank,
            speed: l.aux[i].speed,
            phase: l.phase[i],
        };
        let friction = ROLL_FRICTION[(l.surface[i].0 as usize).min(5)];
        let n = step(&s, l.cmd[i].bank, p, friction, ctx.dt);
        l.x[i] = n.pos.x;
        l.y[i] = n.pos.y;
        l.z[i] = n.pos.z;
        l.dx[i] = n.dir.x;
        l.dy[i] = n.dir.y;
        l.phase[i] = n.phase;
        l.aux[i] = GlideAux {
            prev: n.prev,
            speed: n.speed,
            bank: n.bank,
        };
        l.surface[i].0 = ctx.kind_at(n.pos.x, n.pos.y);
        let mut f = if n.pos.z.min(n.prev.z) < ctx.ceiling || n.phase != Phase::Flying {
            LOW
        } else {
            0
        };
        if ctx.outside(n.pos.x, n.pos.y, n.pos.z) {
            f |= OUT;
        }
        if n.phase == Phase::Stopped {
            f |= STOPPED;
        }
        l.flags[i] = StepFlags::from_bits_retain(f);
        any |= f;
    }
    any
}

/// Applied bank of an aircraft for observers: the clamped command while flying.
#[inline]
pub fn applied_bank(cmd: f32, p: &GlideParams, phase: Phase) -> f32 {
    if phase == Phase::Flying {
        clamp_bank(cmd, p.bank_limit)
    } else {
        0.0
    }
}
