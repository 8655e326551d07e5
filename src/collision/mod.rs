//! Collision: swept obstacle and water contacts.
//!
//! [`CollisionPlugin`] puts [`detect_collisions`] in [`SimSystems::Collision`]. It visits only
//! the aircraft the dynamics pass flagged [`StepFlags::LOW`] (below the tallest obstacle of their map, or
//! on the ground) and walks every tile the last step's segment crossed (an exact grid traversal, so a 35 m step never tunnels through
//! a 16 m tile). An obstacle is hit when the aircraft is in its tile below its height; water is
//! hit when the aircraft is on the ground (touchdown or roll) in a water tile. Each hit is a
//! [`Collided`] message for the damage system. Flying over water or obstacles is fine.

pub mod glide;

use crate::aircraft::dynamics::Phase;
use crate::aircraft::{Active, GlideAux, PosX, PosY, PosZ, StepFlags, StepSummary};
use crate::sim::SimSystems;
use crate::terrain::{MapGrid, MapId, ObstacleKind, TerrainKind};
use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;
use glam::Vec3;

/// What an aircraft hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HitKind {
    /// An obstacle (index into its map's obstacle table).
    Obstacle {
        /// Obstacle index.
        index: u32,
        /// Its kind.
        kind: ObstacleKind,
    },
    /// On the ground in water.
    Water,
}

/// An aircraft hit something during the last step.
#[derive(Message, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Collided {
    /// The aircraft.
    pub aircraft: Entity,
    /// Its map.
    pub map: MapId,
    /// What it hit.
    pub hit: HitKind,
}

/// Last obstacle an aircraft touched, so passing over one obstacle across two steps counts once.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Contact {
    /// Obstacle index, `u32::MAX` for none.
    pub last_obstacle: u32,
}

impl Default for Contact {
    fn default() -> Self {
        Contact {
            last_obstacle: u32::MAX,
        }
    }
}

/// Registers the [`Collided`] message and [`detect_collisions`], and gives every aircraft its
/// [`Contact`] (a component required by `Active`).
#[derive(Default)]
pub struct CollisionPlugin;

impl Plugin for CollisionPlugin {
    fn build(&self, app: &mut App) {
        app.add_message::<Collided>();
        app.register_required_components::<Active, Contact>();
        app.add_systems(
            crate::sim::SimSchedule,
            detect_collisions.in_set(SimSystems::Collision),
        );
    }
}

/// `x.floor() as i32`, without the libm call `floor` is on the baseline x86-64 target
/// (which lacks SSE4.1's rounding instruction): the same integer for every input, NaN
/// (0) and the saturated ends included.
#[inline(always)]
fn floor_i32(x: f32) -> i32 {
    let t = x as i32;
    if (t as f32) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// Calls `visit(cell, t_exit)` for every tile the segment a→b crosses, in order, where
/// `t_exit ∈ [0, 1]` is the segment parameter where it leaves the tile (Amanatides–Woo).
#[inline]
pub fn traverse_cells(
    grid: &MapGrid,
    a: glam::Vec2,
    b: glam::Vec2,
    mut visit: impl FnMut(usize, f32),
) {
    let inv = grid.inv_tile;
    let n = grid.size as i32;
    let (ax, ay) = (a.x * inv, a.y * inv);
    let (bx, by) = (b.x * inv, b.y * inv);
    let mut ix = floor_i32(ax);
    let mut iy = floor_i32(ay);
    let ex = floor_i32(bx);
    let ey = floor_i32(by);
    let (dx, dy) = (bx - ax, by - ay);
    let sx = if dx > 0.0 { 1 } else { -1 };
    let sy = if dy > 0.0 { 1 } else { -1 };
    let tdx = if dx != 0.0 {
        (1.0 / dx).abs()
    } else {
        f32::INFINITY
    };
    let tdy = if dy != 0.0 {
        (1.0 / dy).abs()
    } else {
        f32::INFINITY
    };
    let mut tmx = if dx > 0.0 {
        ((ix + 1) as f32 - ax) * tdx
    } else if dx < 0.0 {
        (ax - ix as f32) * tdx
    } else {
        f32::INFINITY
    };
    let mut tmy = if dy > 0.0 {
        ((iy + 1) as f32 - ay) * tdy
    } else if dy < 0.0 {
        (ay - iy as f32) * tdy
    } else {
        f32::INFINITY
    };
    let max_cells = (ex - ix).abs() + (ey - iy).abs() + 1;
    for _ in 0..max_cells {
        let t_exit = tmx.min(tmy).min(1.0);
        if ix >= 0 && iy >= 0 && ix < n && iy < n {
            visit((iy * n + ix) as usize, t_exit);
        }
        if ix == ex && iy == ey {
            break;
        }
        if tmx < tmy {
            tmx += tdx;
            ix += sx;
        } else {
            tmy += tdy;
            iy += sy;
        }
    }
}

/// Checks the swept segment `prev → pos` of one aircraft; returns its new last-obstacle index.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn check_segment(
    e: Entity,
    prev: Vec3,
    pos: Vec3,
    phase: Phase,
    map: MapId,
    grid: &MapGrid,
    last_obstacle: u32,
    out: &mut MessageWriter<Collided>,
) -> u32 {
    let (z0, z1) = (prev.z, pos.z);
    let on_ground = phase != Phase::Flying;
    let mut last = last_obstacle;
    traverse_cells(grid, prev.truncate(), pos.truncate(), |cell, t_exit| {
        // Lowest height inside this tile: the descent is monotone, so at the exit.
        let z = z0 + (z1 - z0) * t_exit;
        if on_ground && z <= 0.0 && grid.data.kinds[cell] == TerrainKind::Water as u8 {
            out.write(Collided {
                aircraft: e,
                map,
                hit: HitKind::Water,
            });
        }
        let oi = grid.data.cell_obstacle[cell];
        if oi != u32::MAX && oi != last {
            let o = &grid.data.obstacles[oi as usize];
            if z < o.height {
                out.write(Collided {
                    aircraft: e,
                    map,
                    hit: HitKind::Obstacle {
                        index: oi,
                        kind: o.kind,
                    },
                });
                last = oi;
            }
        }
    });
    last
}

/// The columns the collision pass reads (and the contact it updates).
pub type CollisionQuery = (
    Entity,
    &'static StepFlags,
    &'static PosX,
    &'static PosY,
    &'static PosZ,
    &'static Phase,
    &'static GlideAux,
    &'static MapId,
    &'static mut Contact,
);

/// Detects obstacle and water contacts of the aircraft flagged [`StepFlags::LOW`] by the dynamics pass:
/// a scan of one byte per aircraft, then the swept check for the few near the ground.
pub fn detect_collisions(
    maps: Query<(&MapId, &MapGrid)>,
    mut aircraft: Query<CollisionQuery, With<Active>>,
    mut out: MessageWriter<Collided>,
    summary: Res<StepSummary>,
) {
    if !summary.get().contains(StepFlags::LOW) {
        return;
    }
    let grids = crate::terrain::grids_by_id(&maps);
    let Ok(it) = aircraft.contiguous_iter_mut() else {
        unreachable!("aircraft components are table-stored, so the query is dense")
    };
    for (es, fl, xs, ys, zs, ph, aux, ms, mut cont) in it {
        if !fl.iter().fold(false, |a, f| a | f.contains(StepFlags::LOW)) {
            continue;
        }
        let cont = cont.bypass_change_detection();
        for i in 0..es.len() {
            if !fl[i].contains(StepFlags::LOW) {
                continue;
            }
            let Some(Some(grid)) = grids.get(ms[i].0 as usize) else {
                continue;
            };
            let pos = Vec3::new(xs[i].0, ys[i].0, zs[i].0);
            cont[i].last_obstacle = check_segment(
                es[i],
                aux[i].prev,
                pos,
                ph[i],
                ms[i],
                grid,
                cont[i].last_obstacle,
                &mut out,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::floor_i32;
    use proptest::prelude::*;

    #[test]
    fn floor_i32_is_floor_on_the_edge_cases() {
        for x in [
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            -1e-30,
            255.999_98,
            -2_147_483_648.0,
            -2_147_483_904.0,
            2_147_483_520.0,
            2_147_483_648.0,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ] {
            assert_eq!(floor_i32(x), x.floor() as i32, "{x}");
        }
    }

    proptest! {
        #[test]
        fn floor_i32_is_floor(bits in any::<u32>()) {
            let x = f32::from_bits(bits);
            prop_assert_eq!(floor_i32(x), x.floor() as i32);
        }
    }
}
