//! Health and damage.
//!
//! [`HealthPlugin`] puts [`apply_damage`] in [`SimSystems::Damage`]. It consumes the step's
//! [`Collided`] messages (draining them, so nothing accumulates between steps) and applies the
//! damage rules of PAPER §1: a tree or water is a crash (health to 0); a rock or a stump costs
//! 1 health; a crop costs 1 health and is destroyed — for that aircraft only (its own
//! [`DestroyedCrops`]) unless the scenario opted into [`SharedDestruction`].
//!
//! Health owns what a crash is: the [`CrashCause`] of the last damage, and the
//! [`StepFlags::DEAD`] flag it raises when the points run out, which the episode's
//! termination pass turns into an outcome. [`Health`] and [`DestroyedCrops`] are components
//! required by `Active`, so every aircraft has them (one point of health unless its spawner
//! gives another).

use crate::aircraft::{Active, StepFlags, StepSummary};
use crate::collision::{Collided, HitKind};
use crate::sim::SimSystems;
use crate::terrain::ObstacleKind;
use bevy_app::{App, Plugin};
use bevy_ecs::message::Messages;
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;

/// Why an aircraft crashed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
pub enum CrashCause {
    /// Hit a tree.
    Tree,
    /// Touched down or rolled into water.
    Water,
    /// Health exhausted by rocks, stumps or crops.
    Damage,
}

/// Health points; the trial ends as a crash when they reach 0.
#[derive(Component, Clone, Copy, Debug, PartialEq, Eq)]
pub struct Health {
    /// Current points.
    pub hp: i32,
    /// Points at spawn.
    pub max: i32,
    /// Cause of the last damage taken.
    pub last_cause: Option<CrashCause>,
}

impl Default for Health {
    fn default() -> Self {
        Health::new(1)
    }
}

impl Health {
    /// Full health of `hp` points.
    pub fn new(hp: i32) -> Self {
        Health {
            hp,
            max: hp,
            last_cause: None,
        }
    }
}

/// Crops this aircraft destroyed (obstacle indices on its map).
#[derive(Component, Clone, Debug, Default, PartialEq, Eq)]
pub struct DestroyedCrops(pub Vec<u32>);

/// When present, crops destroyed by any aircraft are gone for all (per map: `(map, index)`).
#[derive(Resource, Clone, Debug, Default)]
pub struct SharedDestruction(pub HashSet<(u16, u32)>);

/// Registers [`apply_damage`] and gives every aircraft its [`Health`] and
/// [`DestroyedCrops`].
#[derive(Default)]
pub struct HealthPlugin;

impl Plugin for HealthPlugin {
    fn build(&self, app: &mut App) {
        app.register_required_components::<Active, Health>();
        app.register_required_components::<Active, DestroyedCrops>();
        app.add_systems(
            crate::sim::SimSchedule,
            apply_damage.in_set(SimSystems::Damage),
        );
    }
}

/// Applies the damage rules to this step's contacts.
pub fn apply_damage(
    mut msgs: ResMut<Messages<Collided>>,
    mut q: Query<(&mut Health, &mut DestroyedCrops, &mut StepFlags)>,
    mut shared: Option<ResMut<SharedDestruction>>,
    summary: Res<StepSummary>,
) {
    for c in msgs.drain() {
        let Ok((mut h, mut crops, mut flags)) = q.get_mut(c.aircraft) else {
            continue;
        };
        match c.hit {
            HitKind::Water => {
                h.hp = 0;
                h.last_cause = Some(CrashCause::Water);
            }
            HitKind::Obstacle { kind, .. } if kind.is_tree() => {
                h.hp = 0;
                h.last_cause = Some(CrashCause::Tree);
            }
            HitKind::Obstacle {
                index,
                kind: ObstacleKind::Crop,
            } => {
                let gone = match shared.as_deref_mut() {
                    Some(s) => {
                        let gone = !s.0.insert((c.map.0, index));
                        if !gone {
                            crops.0.push(index);
                        }
                        gone
                    }
                    None => {
                        if crops.0.contains(&index) {
                            true
                        } else {
                            crops.0.push(index);
                            false
                        }
                    }
                };
                if !gone {
                    h.hp -= 1;
                    h.last_cause = Some(CrashCause::Damage);
                }
            }
            HitKind::Obstacle { .. } => {
                h.hp -= 1;
                h.last_cause = Some(CrashCause::Damage);
            }
        }
        if h.hp <= 0 {
            flags.insert(StepFlags::DEAD);
            summary.add(StepFlags::DEAD);
        }
    }
}
