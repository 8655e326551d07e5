//! `Bc` and `Mbop`: aircraft flown by learned models (PAPER §6).
//!
//! [`LearnedPlugin`] loads each model folder once ([`ModelCache`]) when the first aircraft that
//! names it spawns (its [`BcConfig`] or [`MbopConfig`], see [`config`]), and adds
//! [`fly_learned`] to `SimSystems::Control`. Every step it gathers the observations of all
//! airborne learned aircraft (the dataset's features, of the version the model reads:
//! [`crate::observation::observe`] for v1, [`crate::observation::v2::observation`] from the
//! aircraft's map, goal and wind for v2, and [`crate::observation::v3::observation`] for v3,
//! with the strip found at the aircraft's first decision: its chosen site, else
//! [`crate::sites::goal_site`]) and evaluates them in one batch per model:
//!
//! * **BC**: one policy forward pass for every aircraft of the model; the bank is the
//!   normalised action times the bank limit, clipped to it.
//! * **MBOP**: the aircraft due for a decision go into one [`trajopt`] call per (model,
//!   settings), i.e. one policy and one dynamics pass over all N × aircraft trajectories per
//!   horizon step ([`trajopt_v2`] for v2 and v3 models, from each aircraft's kinematic state). Each
//!   aircraft draws its trajectory noise from its own random stream, so the
//!   result does not depend on batching or threads. Between decisions (`replan_every` > 1) the
//!   aircraft flies its plan.
//!
//! A model output that is not finite ends that aircraft's trial as a controller failure
//! ([`ControllerFault`]) with a message; the other aircraft of the batch fly on.

pub mod config;

pub use config::{BcConfig, MbopConfig};

use crate::aircraft::dynamics::clamp_bank;
use crate::aircraft::{Active, AircraftRng, KinematicsQuery};
use crate::episode::ControllerFault;
use crate::learn::mbop::{Kinematics, trajopt_v2};
use crate::learn::{LearnError, MbopParams, ModelSet, trajopt};
use crate::observation::{ObsVersion, observe, v2, v3};
use crate::prelude::*;
use crate::sites::{LandingSite, goal_site};
use crate::terrain::grids_by_id;
use rand_distr::{Distribution, StandardNormal};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Model folders loaded so far, by path.
#[derive(Resource, Default)]
pub struct ModelCache(pub HashMap<PathBuf, Arc<ModelSet>>);

impl ModelCache {
    /// The models of `dir`, loaded on first use.
    pub fn get(&mut self, dir: &Path) -> Result<Arc<ModelSet>, LearnError> {
        if let Some(m) = self.0.get(dir) {
            return Ok(m.clone());
        }
        let m = Arc::new(ModelSet::load(dir)?);
        self.0.insert(dir.to_path_buf(), m.clone());
        Ok(m)
    }
}

/// Per-aircraft state of a learned controller.
#[derive(Component, Clone, Debug)]
pub struct LearnedPilot {
    /// The models.
    pub models: Arc<ModelSet>,
    /// MBOP settings (None: BC).
    pub mbop: Option<(MbopParams, u32)>,
    /// MBOP's current plan (normalised actions).
    pub plan: Vec<f32>,
    /// Step of the last MBOP decision.
    pub decided_at: Option<u64>,
    /// The landing strip a v3 model is told about, found at its first decision: the chosen
    /// site, else the goal's strip ([`crate::sites::goal_site`]); `Some(None)` when it has none.
    pub strip: Option<Option<crate::sites::Site>>,
}

/// Registers the set-up observer and [`fly_learned`].
pub struct LearnedPlugin;

impl Plugin for LearnedPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<ModelCache>();
        app.init_resource::<crate::sites::CatalogueOptions>();
        app.add_observer(setup_bc);
        app.add_observer(setup_mbop);
        app.add_observer(forget_strip);
        app.add_systems(SimSchedule, crate::sim::in_control(fly_learned));
    }
}

/// Observer: a landing site replaced in flight (`BestReachable(recheck_s: …)`) makes a
/// learned aircraft look its strip up again (observation v3).
fn forget_strip(ins: On<Insert<LandingSite>>, mut q: Query<&mut LearnedPilot>) {
    if let Ok(mut pilot) = q.get_mut(ins.entity) {
        pilot.strip = None;
    }
}

fn setup_bc(
    add: On<Add<BcConfig>>,
    q: Query<&BcConfig>,
    cache: ResMut<ModelCache>,
    commands: Commands,
) {
    let Ok(cfg) = q.get(add.entity) else {
        return;
    };
    setup_pilot(add.entity, &cfg.model, None, cache, commands);
}

fn setup_mbop(
    add: On<Add<MbopConfig>>,
    q: Query<&MbopConfig>,
    cache: ResMut<ModelCache>,
    commands: Commands,
) {
    let Ok(cfg) = q.get(add.entity) else {
        return;
    };
    let mbop = Some((cfg.params(), cfg.replan_every));
    setup_pilot(add.entity, &cfg.model, mbop, cache, commands);
}

/// Gives a learned aircraft its pilot, or a controller fault if its models do not load.
fn setup_pilot(
    e: Entity,
    dir: &str,
    mbop: Option<(MbopParams, u32)>,
    mut cache: ResMut<ModelCache>,
    mut commands: Commands,
) {
    match cache.get(Path::new(dir)) {
        Ok(models) => {
            let plan = mbop.map_or(Vec::new(), |(p, _)| vec![0.0; p.horizon]);
            commands.entity(e).insert(LearnedPilot {
                models,
                mbop,
                plan,
                decided_at: None,
                strip: None,
            });
        }
        Err(err) => {
            commands
                .entity(e)
                .insert(ControllerFault(format!("cannot load models: {err}")));
        }
    }
}

/// The columns [`fly_learned`] reads and writes.
#[derive(bevy_ecs::query::QueryData)]
#[query_data(mutable)]
pub struct LearnedQuery {
    /// The aircraft.
    pub entity: Entity,
    /// Its kinematic state.
    pub kinematics: KinematicsQuery,
    /// Aircraft type.
    pub ty: &'static AircraftType,
    /// Its map.
    pub map: &'static MapId,
    /// Its goal.
    pub goal: &'static Goal,
    /// The models and MBOP's plan.
    pub pilot: &'static mut LearnedPilot,
    /// The bank command.
    pub input: &'static mut ControlInput,
    /// Its random stream.
    pub rng: &'static mut AircraftRng,
    /// Its chosen landing site (`BestReachable`), if any.
    pub site: Option<&'static LandingSite>,
}

/// A batch key: the model folder (by identity) and, for MBOP, its settings, all of them (a
/// batch is flown with its first aircraft's settings, so aircraft whose settings differ in
/// any field must not share a batch).
type BatchKey = (usize, Option<(MbopParams, u32)>);

/// Writes every learned aircraft's bank for this step (see the module docs).
#[allow(clippy::type_complexity)]
pub fn fly_learned(
    clock: Res<SimClock>,
    table: Res<AircraftTable>,
    sites: Res<crate::sites::CatalogueOptions>,
    maps: Query<(&MapId, &MapGrid)>,
    mut q: Query<LearnedQuery, (With<Active>, Without<ControllerFault>)>,
    mut commands: Commands,
) {
    let step = clock.step;
    let grids = grids_by_id(&maps);
    // Gather: batch key → (entities, observations, v2 kinematic states and contexts).
    type Batch<'g> = (
        BatchKey,
        Vec<Entity>,
        Vec<f32>,
        Vec<Kinematics>,
        Vec<v2::Context<'g>>,
    );
    let mut batches: Vec<Batch> = Vec::new();
    for mut a in &mut q {
        let s = a.kinematics.state();
        if s.phase != Phase::Flying {
            a.input.bank = 0.0;
            continue;
        }
        let pilot = &*a.pilot;
        let key: BatchKey = (Arc::as_ptr(&pilot.models) as usize, pilot.mbop);
        if let Some((p, every)) = pilot.mbop
            && let Some(t0) = pilot.decided_at
            && step < t0 + every as u64
        {
            // Between decisions: fly the plan.
            let i = ((step - t0) as usize).min(p.horizon - 1);
            let scale = pilot.models.policy.meta.action_scale;
            a.input.bank = (pilot.plan[i] * scale).clamp(-scale, scale);
            continue;
        }
        // The previous bank is the last command (clamped as the dynamics applied it): the
        // vectorised kernel does not keep `GlideAux::bank` up to date in flight.
        let params = &table.0[a.ty.0 as usize];
        let prev = clamp_bank(a.input.bank, params.bank_limit);
        let (o, k, c) = match pilot.models.policy.obs() {
            ObsVersion::V1 => (observe(&s, a.goal.pos, prev).to_vec(), None, None),
            v @ (ObsVersion::V2 | ObsVersion::V3) => {
                let Some(grid) = grids.get(a.map.0 as usize).copied().flatten() else {
                    let e = a.entity;
                    fault(
                        &mut commands,
                        e,
                        &mut a.input,
                        "its map is not in the world".into(),
                    );
                    continue;
                };
                let mut ctx = v2::Context::new(grid, a.goal.pos, a.goal.field, params);
                if v.sees_strip() {
                    let strip = match a.pilot.strip {
                        Some(st) => st,
                        None => {
                            let st = match a.site {
                                Some(LandingSite(site)) => Some(*site),
                                None => goal_site(grid, a.goal.pos, a.goal.field, params, &sites.0),
                            };
                            a.pilot.strip = Some(st);
                            st
                        }
                    };
                    ctx = ctx.with_strip(strip);
                }
                let th = s.heading();
                let mut o = Vec::with_capacity(v.dim());
                v3::observe_into(
                    v.sees_strip(),
                    &ctx,
                    [s.pos.x, s.pos.y, s.pos.z, th, prev],
                    &mut o,
                );
                (o, Some([s.pos.x, s.pos.y, s.pos.z, th, prev]), Some(ctx))
            }
        };
        let i = match batches.iter().position(|b| b.0 == key) {
            Some(i) => i,
            None => {
                batches.push((key, Vec::new(), Vec::new(), Vec::new(), Vec::new()));
                batches.len() - 1
            }
        };
        let b = &mut batches[i];
        b.1.push(a.entity);
        b.2.extend_from_slice(&o);
        b.3.extend(k);
        b.4.extend(c);
    }
    for (key, ents, obs, kins, ctxs) in batches {
        let Ok(first) = q.get(ents[0]) else {
            continue;
        };
        let models = first.pilot.models.clone();
        let mbop = first.pilot.mbop;
        let scale = models.policy.meta.action_scale;
        match key.1 {
            None => {
                let out = models.policy.predict_rows(&obs);
                for (i, &e) in ents.iter().enumerate() {
                    let Ok(mut a) = q.get_mut(e) else {
                        continue;
                    };
                    let limit = table.0[a.ty.0 as usize].bank_limit;
                    let input = &mut *a.input;
                    match &out {
                        Ok(u) if u[i].is_finite() => {
                            input.bank = (u[i] * scale).clamp(-limit, limit);
                        }
                        Ok(u) => fault(&mut commands, e, input, format!("BC policy gave {}", u[i])),
                        Err(err) => fault(&mut commands, e, input, format!("BC policy: {err}")),
                    }
                }
            }
            Some(_) => {
                let (p, every) = mbop.expect("an MBOP batch");
                let Ok((dynamics, value)) = models.mbop() else {
                    for &e in &ents {
                        if let Ok(mut a) = q.get_mut(e) {
                            fault(&mut commands, e, &mut a.input, "MBOP models missing".into());
                        }
                    }
                    continue;
                };
                let h = p.horizon;
                let mut plans = Vec::with_capacity(ents.len() * h);
                let mut noise = Vec::with_capacity(ents.len() * p.n * h);
                for &e in &ents {
                    let Ok(mut a) = q.get_mut(e) else {
                        continue;
                    };
                    let pilot = &*a.pilot;
                    // The previous plan, shifted so that its step 1 is the next decision's
                    // (trajopt shifts by one more).
                    let shift = pilot.decided_at.map_or(0, |_| every as usize - 1);
                    plans.extend((0..h).map(|t| pilot.plan[(t + shift).min(h - 1)]));
                    noise.extend((0..p.n * h).map(|_| {
                        <StandardNormal as Distribution<f32>>::sample(&StandardNormal, &mut a.rng.0)
                    }));
                }
                let ok = match models.policy.obs() {
                    ObsVersion::V1 => trajopt(
                        &models.policy,
                        dynamics,
                        value,
                        &p,
                        scale,
                        &obs,
                        &mut plans,
                        &noise,
                    ),
                    ObsVersion::V2 | ObsVersion::V3 => trajopt_v2(
                        &models.policy,
                        dynamics,
                        value,
                        &p,
                        scale,
                        &kins,
                        &ctxs,
                        &mut plans,
                        &noise,
                    ),
                };
                for (i, &e) in ents.iter().enumerate() {
                    let Ok(mut a) = q.get_mut(e) else {
                        continue;
                    };
                    let limit = table.0[a.ty.0 as usize].bank_limit;
                    let (pilot, input) = (&mut *a.pilot, &mut *a.input);
                    match &ok {
                        Ok(flags) if flags[i] => {
                            pilot.plan.copy_from_slice(&plans[i * h..(i + 1) * h]);
                            pilot.decided_at = Some(step);
                            input.bank = (pilot.plan[0] * scale).clamp(-limit, limit);
                        }
                        Ok(_) => fault(
                            &mut commands,
                            e,
                            input,
                            "MBOP returns or actions not finite".into(),
                        ),
                        Err(err) => fault(&mut commands, e, input, format!("MBOP: {err}")),
                    }
                }
            }
        }
    }
}

fn fault(commands: &mut Commands, e: Entity, input: &mut ControlInput, msg: String) {
    input.bank = 0.0;
    commands.entity(e).insert(ControllerFault(msg));
}
