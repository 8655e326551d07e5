//! Collision: swept obstacle and water contacts.
//!
//! [`CollisionPlugin`] puts [`detect_collisions`] in [`SimSystems::Collision`]. For each active
//! aircraft it records the terrain kind under it ([`Surface`], used for the roll deceleration)
//! and, only when the aircraft is below the tallest obstacle of its map, walks every tile the
//! last step's segment crossed (an exact grid traversal, so a 35 m step never tunnels through
//! a 16 m tile). An obstacle is hit when the aircraft is in its tile below its height; water is
//! hit when the aircraft is on the ground (touchdown or roll) in a water tile. Each hit is a
//! [`Collided`] message for the damage system. Flying over water or obstacles is fine.

use crate::aircraft::dynamics::{GliderState, Phase};
use crate::aircraft::{Active, Surface};
use crate::sim::SimSystems;
use crate::terrain::{MapGrid, MapId, ObstacleKind, TerrainKind};
use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;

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

/// Registers the [`Collided`] message and [`detect_collisions`].
#[derive(Default)]
pub struct CollisionPlugin;

impl Plugin for CollisionPlugin {
    fn build(&self, app: &mut App) {
        app.add_message::<Collided>();
        app.add_systems(
            crate::sim::SimSchedule,
            detect_collisions.in_set(SimSystems::Collision),
        );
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
    let mut ix = ax.floor() as i32;
    let mut iy = ay.floor() as i32;
    let ex = bx.floor() as i32;
    let ey = by.floor() as i32;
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

/// Checks one aircraft; returns its new surface kind and last-obstacle index.
#[inline]
fn check_one(
    e: Entity,
    s: &GliderState,
    map: MapId,
    grid: &MapGrid,
    last_obstacle: u32,
    out: &mut MessageWriter<Collided>,
) -> (u8, u32) {
    let kind = grid.data.kinds[grid.cell_clamped(s.pos.x, s.pos.y)];
    let low = s.pos.z.min(s.prev.z);
    if low >= grid.data.max_obstacle_height && s.phase == Phase::Flying {
        return (kind, last_obstacle);
    }
    let (z0, z1) = (s.prev.z, s.pos.z);
    let on_ground = s.phase != Phase::Flying;
    let mut last = last_obstacle;
    traverse_cells(grid, s.prev.truncate(), s.pos.truncate(), |cell, t_exit| {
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
    (kind, last)
}

/// Detects obstacle and water contacts along each active aircraft's last step, walking the
/// aircraft table slice by slice.
#[allow(clippy::type_complexity)]
pub fn detect_collisions(
    maps: Query<(&MapId, &MapGrid)>,
    mut aircraft: Query<(Entity, &GliderState, &MapId, &mut Surface, &mut Contact), With<Active>>,
    mut out: MessageWriter<Collided>,
) {
    let mut grids: Vec<Option<&MapGrid>> = Vec::new();
    for (id, g) in &maps {
        let i = id.0 as usize;
        if grids.len() <= i {
            grids.resize(i + 1, None);
        }
        grids[i] = Some(g);
    }
    let grid_of = |m: &MapId| grids.get(m.0 as usize).copied().flatten();
    if let Ok(it) = aircraft.contiguous_iter_mut() {
        for (es, ss, ms, mut surf, mut cont) in it {
            let surf = surf.bypass_change_detection();
            let cont = cont.bypass_change_detection();
            for i in 0..es.len() {
                let Some(grid) = grid_of(&ms[i]) else {
                    continue;
                };
                let (k, last) =
                    check_one(es[i], &ss[i], ms[i], grid, cont[i].last_obstacle, &mut out);
                surf[i].0 = k;
                cont[i].last_obstacle = last;
            }
        }
        return;
    }
    for (e, s, map, mut surface, mut contact) in &mut aircraft {
        let Some(grid) = grid_of(map) else { continue };
        let (k, last) = check_one(e, s, *map, grid, contact.last_obstacle, &mut out);
        if surface.0 != k {
            surface.0 = k;
        }
        if contact.last_obstacle != last {
            contact.last_obstacle = last;
        }
    }
}
