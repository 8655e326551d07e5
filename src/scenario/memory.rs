//! What a scenario needs in memory, checked before anything is allocated: a scenario that
//! passes validation but would not fit (four billion aircraft, a 8192² map with tile entities
//! on a laptop) is refused with the field that asks for the most and an estimate, instead of
//! aborting half-way in an allocation.
//!
//! The estimate is per aircraft, per tile and per camera map, with the costs measured on this
//! engine (a 8192² map needs 13.8 GB with tile entities and 3.5 GB without). The budget is the
//! smallest of the memory the system has available (`MemAvailable`) and the process's
//! address-space and data limits (`ulimit -v`, `ulimit -d`); `DEADSTICK_MEMORY_BUDGET_MB`
//! replaces it (for tests, or to leave room for other work).

use super::{ControllerSpec, Scenario, ScenarioError};

/// Bytes per aircraft: its components, its results record and its line of `results.json`.
pub const AIRCRAFT_BYTES: u64 = 2048;
/// More bytes per IS-MCTS aircraft: its plan (a bank per step).
pub const MCTS_AIRCRAFT_BYTES: u64 = 8192;
/// Bytes per tile: the grids and the generation's work arrays (3.5 GB for 8192²).
pub const TILE_BYTES: u64 = 52;
/// More bytes per tile with `tile_entities` (13.8 GB for 8192²).
pub const TILE_ENTITY_BYTES: u64 = 153;

/// An estimate: the bytes needed, and the field that asks for most of them.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    /// Bytes in all.
    pub bytes: u64,
    /// The field with the largest share, e.g. `groups[0].count` or `maps[0].terrain.size`.
    pub field: String,
    /// That field's share, bytes.
    pub field_bytes: u64,
}

/// The memory `s` needs when it is flown.
pub fn estimate(s: &Scenario) -> Estimate {
    let mut parts: Vec<(String, u64)> = Vec::new();
    // The maps cameras fly over, found once (not once per map).
    let camera_maps: std::collections::HashSet<usize> = s
        .groups
        .iter()
        .filter(|g| g.camera.is_some())
        .filter_map(|g| s.map_index(g))
        .collect();
    for (i, m) in s.maps.iter().enumerate() {
        let tiles = (m.terrain.size as u64).pow(2);
        let per = TILE_BYTES
            + if m.terrain.tile_entities {
                TILE_ENTITY_BYTES
            } else {
                0
            };
        let cameras = camera_maps.contains(&i);
        // The base image the cameras see: 3 bytes per pixel.
        let px = crate::vision::tile_px_for(m.terrain.size) as u64;
        let base = if cameras { tiles * px * px * 3 } else { 0 };
        parts.push((
            format!("maps[{i}].terrain.size"),
            tiles.saturating_mul(per).saturating_add(base),
        ));
    }
    for (i, g) in s.groups.iter().enumerate() {
        let mut per = AIRCRAFT_BYTES;
        if matches!(g.controller, ControllerSpec::Mcts(_)) {
            per += MCTS_AIRCRAFT_BYTES;
        }
        if let Some(c) = &g.camera {
            per += 2 * c.width as u64 * c.height as u64 * 3;
        }
        parts.push((
            format!("groups[{i}].count"),
            (g.count as u64).saturating_mul(per),
        ));
    }
    let bytes = parts.iter().fold(0u64, |a, (_, b)| a.saturating_add(*b));
    let (field, field_bytes) = parts
        .into_iter()
        .max_by_key(|(_, b)| *b)
        .unwrap_or_else(|| ("groups".into(), 0));
    Estimate {
        bytes,
        field,
        field_bytes,
    }
}

/// The bytes this process may use (see the module docs); `None` when nothing says.
pub fn budget() -> Option<u64> {
    if let Ok(v) = std::env::var("DEADSTICK_MEMORY_BUDGET_MB") {
        return v.trim().parse::<u64>().ok().map(|mb| mb << 20);
    }
    let mut least: Option<u64> = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("MemAvailable:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<u64>().ok())
        })
        .map(|kb| kb * 1024);
    #[cfg(unix)]
    for res in [libc::RLIMIT_AS, libc::RLIMIT_DATA] {
        let mut r = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit writes the limit into `r`, a valid, owned struct.
        if unsafe { libc::getrlimit(res, &mut r) } == 0 && r.rlim_cur != libc::RLIM_INFINITY {
            let cur: u64 = r.rlim_cur;
            least = Some(least.map_or(cur, |l| l.min(cur)));
        }
    }
    least
}

fn gb(b: u64) -> String {
    let g = b as f64 / 1e9;
    if g >= 1000.0 {
        format!("{:.1} TB", g / 1000.0)
    } else {
        format!("{g:.1} GB")
    }
}

/// Refuses `s` when its estimate exceeds the budget, naming the field that asks for most.
pub fn check(s: &Scenario) -> Result<(), ScenarioError> {
    let Some(budget) = budget() else {
        return Ok(());
    };
    let e = estimate(s);
    if e.bytes <= budget {
        return Ok(());
    }
    let hint = if e.field.starts_with("maps") {
        "; a smaller map, or `tile_entities: false`, needs less"
    } else {
        "; fewer aircraft per run (or --shard) need less"
    };
    Err(s.invalid(
        &e.field,
        format!(
            "the run needs about {} of memory ({} for this field), more than the {} this \
             process can use{hint}",
            gb(e.bytes),
            gb(e.field_bytes),
            gb(budget)
        ),
    ))
}
