//! Aircraft: components and the dynamics system.
//!
//! [`AircraftPlugin`] puts [`integrate_glide`] in [`SimSystems::Dynamics`]. It walks the
//! aircraft table by table with bevy's contiguous (slice) iteration, in parallel on the
//! compute task pool, and applies the pure kernel [`dynamics::step`] to each active aircraft.
//! Glide parameters are shared per aircraft type: each aircraft holds an [`AircraftType`]
//! index into the [`AircraftTable`] resource, which keeps the hot component small.
//!
//! Components: [`GliderState`](dynamics::GliderState) (kinematics), [`ControlInput`] (the
//! controller's bank command), [`AircraftType`], [`Surface`] (terrain under the aircraft, set
//! by collision), [`Goal`], [`AircraftId`], [`AircraftRng`] and the [`Active`] marker that is
//! removed when the aircraft's trial ends.

pub mod dynamics;

use crate::sim::{SimClock, SimSystems};
use crate::terrain::{MapId, ROLL_FRICTION};
use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;
use dynamics::{GlideParams, GliderState};
use glam::Vec2;

/// The bank command a controller writes each step, rad (clamped by the dynamics).
#[derive(Component, Clone, Copy, Debug, Default, PartialEq)]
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

/// Terrain kind under the aircraft after the last collision pass (`TerrainKind as u8`).
#[derive(Component, Clone, Copy, Debug, Default, PartialEq, Eq)]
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

/// Puts [`integrate_glide`] in [`SimSystems::Dynamics`].
#[derive(Default)]
pub struct AircraftPlugin;

impl Plugin for AircraftPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<AircraftTable>();
        app.add_systems(
            crate::sim::SimSchedule,
            integrate_glide.in_set(SimSystems::Dynamics),
        );
    }
}

/// Applies [`dynamics::step`] to a slice of aircraft of one table.
#[inline]
pub fn step_slice(
    states: &mut [GliderState],
    inputs: &[ControlInput],
    types: &[AircraftType],
    surfaces: &[Surface],
    table: &[GlideParams],
    dt: f32,
) {
    if table.len() == 1 {
        let p = &table[0];
        for ((s, u), g) in states.iter_mut().zip(inputs).zip(surfaces) {
            *s = dynamics::step(s, u.bank, p, ROLL_FRICTION[(g.0 as usize).min(5)], dt);
        }
    } else {
        for (((s, u), t), g) in states.iter_mut().zip(inputs).zip(types).zip(surfaces) {
            let p = &table[t.0 as usize];
            *s = dynamics::step(s, u.bank, p, ROLL_FRICTION[(g.0 as usize).min(5)], dt);
        }
    }
}

/// Steps every active aircraft with the glide kernel (parallel, slice by slice).
#[allow(clippy::type_complexity)]
pub fn integrate_glide(
    clock: Res<SimClock>,
    status: Res<crate::sim::SimStatus>,
    table: Res<AircraftTable>,
    mut q: Query<
        (&mut GliderState, &ControlInput, &AircraftType, &Surface),
        (With<Active>, With<MapId>),
    >,
) {
    let dt = clock.dt;
    let table = &table.0[..];
    if status.parallel {
        if let Ok(it) = q.contiguous_par_iter_mut() {
            it.for_each(|(mut s, u, t, g)| {
                step_slice(s.bypass_change_detection(), u, t, g, table, dt)
            });
            return;
        }
    } else if let Ok(it) = q.contiguous_iter_mut() {
        for (mut s, u, t, g) in it {
            step_slice(s.bypass_change_detection(), u, t, g, table, dt);
        }
        return;
    }
    q.par_iter_mut().for_each(|(mut s, u, t, g)| {
        let p = &table[t.0 as usize];
        *s = dynamics::step(&s, u.bank, p, ROLL_FRICTION[(g.0 as usize).min(5)], dt);
    });
}

/// The components of one aircraft.
pub type AircraftBundle = (
    (
        GliderState,
        ControlInput,
        AircraftType,
        Surface,
        crate::collision::Contact,
        crate::health::Health,
        crate::health::DestroyedCrops,
        MapId,
    ),
    (
        Goal,
        AircraftId,
        AircraftRng,
        Active,
        crate::scenario::ControllerSpec,
    ),
);

/// Everything needed to spawn one aircraft.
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
    /// Health points.
    pub health: i32,
    /// Its controller.
    pub controller: crate::scenario::ControllerSpec,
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
        (
            (
                self.state,
                ControlInput::default(),
                self.ty,
                Surface(self.surface),
                crate::collision::Contact::default(),
                crate::health::Health::new(self.health),
                crate::health::DestroyedCrops::default(),
                self.map,
            ),
            (
                self.goal,
                self.id,
                AircraftRng(rand_pcg::Pcg64Mcg::seed_from_u64(self.rng_seed)),
                Active,
                self.controller,
            ),
        )
    }
}

/// Spawns one aircraft (and counts it as active).
pub fn spawn_aircraft(world: &mut World, a: AircraftSpawn) -> Entity {
    let e = world.spawn(a.bundle()).id();
    world.get_resource_or_init::<crate::sim::SimStatus>().active += 1;
    e
}
