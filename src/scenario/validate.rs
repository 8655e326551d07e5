//! Checking a parsed scenario: every value that parses but makes no sense (a bank limit of 90°
//! or more, a negative speed, a start outside the map, a goal off the map …) is refused with
//! the path of its field, which loading turns into a file, line and column. Each controller's
//! settings are checked by its own plugin ([`crate::controller::ControllerConfig`]).

// `!(x > 0.0)` is deliberate throughout validation: it also refuses NaN.
#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    clippy::nonminimal_bool,
    clippy::collapsible_match
)]

use super::{GoalSpec, HeadingSpec, Scenario};
use glam::Vec2;

/// Checks a name that becomes part of a file path (a run folder, a dataset folder) or of a
/// Rerun entity path (maps, groups, conditions, controllers): 1 to 100 characters of letters,
/// digits, `_`, `-` and `.`, not starting with `.` (so never `..`, a hidden file, a path
/// separator or a control character). A scenario shared by someone else can therefore never
/// make a run write outside its folder.
pub fn check_name(name: &str) -> Result<(), String> {
    let ok_char = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.');
    if name.is_empty() || name.len() > 100 {
        return Err(format!(
            "`{}` must have 1 to 100 characters",
            name.escape_debug()
        ));
    }
    if name.starts_with('.') || !name.chars().all(ok_char) {
        return Err(format!(
            "`{}` may hold only letters, digits, `_`, `-` and `.`, and may not start with `.` \
             (names become file and entity paths)",
            name.escape_debug()
        ));
    }
    Ok(())
}

impl Scenario {
    /// Checks every value; the error is `(field path, message)`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        fn err<T>(field: impl Into<String>, msg: impl Into<String>) -> Result<T, (String, String)> {
            Err((field.into(), msg.into()))
        }
        if let Err(m) = check_name(&self.name) {
            return err("name", m);
        }
        if let Some(dir) = &self.outputs.dir
            && (dir.is_absolute()
                || dir.components().any(|c| {
                    !matches!(
                        c,
                        std::path::Component::Normal(_) | std::path::Component::CurDir
                    )
                }))
        {
            return err(
                "outputs.dir",
                format!(
                    "`{}` must be a relative path below the working directory, without `..` \
                     (give any other folder with --out)",
                    dir.display()
                ),
            );
        }
        if self.maps.is_empty() {
            return err("maps", "at least one map is needed");
        }
        if let Some(w) = &self.dataset
            && let Some(g) = self
                .groups
                .iter()
                .find(|g| matches!(g.controller, super::ControllerSpec::Mcts(_)))
                .or(self.groups.first())
        {
            w.validate(self.limits.z_max_m, g)?;
        }
        if self.maps.len() > u16::MAX as usize {
            return err("maps", "too many maps");
        }
        // Sets, not pairwise scans: a scenario may hold very many maps or groups.
        let mut map_names = std::collections::HashSet::new();
        for (i, m) in self.maps.iter().enumerate() {
            let f = |n: &str| format!("maps[{i}].terrain.{n}");
            let t = &m.terrain;
            if let Err(msg) = check_name(&m.name) {
                return err(format!("maps[{i}].name"), msg);
            }
            if !map_names.insert(m.name.as_str()) {
                return err(
                    format!("maps[{i}].name"),
                    format!("duplicate map name `{}`", m.name),
                );
            }
            if !(8..=8192).contains(&t.size) {
                return err(f("size"), format!("must be 8..=8192 tiles, got {}", t.size));
            }
            if !(t.tile_m > 0.0 && t.tile_m.is_finite()) {
                return err(f("tile_m"), format!("must be positive, got {}", t.tile_m));
            }
            if t.noise_scales_tiles.is_empty() || t.noise_scales_tiles.iter().any(|s| !(*s > 0.0)) {
                return err(f("noise_scales_tiles"), "needs at least one positive scale");
            }
            if !(t.beach_width >= 0.0) {
                return err(f("beach_width"), "must be ≥ 0");
            }
            let p = &t.prior;
            let w = [p.grass, p.orchard, p.crops, p.forest];
            if w.iter().any(|v| !(*v >= 0.0)) || w.iter().sum::<f64>() <= 0.0 {
                return err(f("prior"), "weights must be ≥ 0 and not all 0");
            }
            for (name, v) in [
                ("forest_density", t.forest_density),
                ("crop_density", t.crop_density),
                ("orchard_density", t.orchard_density),
                ("apple_fraction", t.apple_fraction),
                ("banana_density", t.banana_density),
            ] {
                if !(0.0..=1.0).contains(&v) {
                    return err(f(name), format!("must be in [0, 1], got {v}"));
                }
            }
            for (name, h) in [
                ("forest_tree_height_m", t.forest_tree_height_m),
                ("apple_tree_height_m", t.apple_tree_height_m),
                ("banana_tree_height_m", t.banana_tree_height_m),
                ("crop_height_m", t.crop_height_m),
                ("stump_height_m", t.stump_height_m),
                ("rock_height_m", t.rock_height_m),
            ] {
                if !(h.0 >= 0.0 && h.1 >= h.0) {
                    return err(
                        f(name),
                        format!("needs 0 ≤ min ≤ max, got ({}, {})", h.0, h.1),
                    );
                }
            }
        }
        let l = &self.limits;
        if !(l.dt_s > 0.0 && l.dt_s <= 10.0) {
            return err(
                "limits.dt_s",
                format!("must be in (0, 10] s, got {}", l.dt_s),
            );
        }
        if l.max_steps == 0 {
            return err("limits.max_steps", "must be at least 1");
        }
        if !(l.z_max_m > 0.0) {
            return err(
                "limits.z_max_m",
                format!("must be positive, got {}", l.z_max_m),
            );
        }
        self.validate_goal(&self.goal, "goal", None)?;
        self.landing
            .sites
            .validate()
            .map_err(|(f, m)| (format!("landing.sites.{f}"), m))?;
        self.landing
            .reach
            .validate()
            .map_err(|(f, m)| (format!("landing.reach.{f}"), m))?;
        if self.groups.is_empty() {
            return err("groups", "at least one aircraft group is needed");
        }
        let mut checked_models = std::collections::HashSet::new();
        let mut group_names = std::collections::HashSet::new();
        let map_index: std::collections::HashMap<&str, usize> = self
            .maps
            .iter()
            .enumerate()
            .rev()
            .map(|(i, m)| (m.name.as_str(), i))
            .collect();
        for (i, g) in self.groups.iter().enumerate() {
            let f = |n: &str| format!("groups[{i}].{n}");
            // The groups of an evaluation matrix are named condition/controller/seed from
            // names checked in the matrix.
            if g.cell.is_none()
                && let Err(m) = check_name(&g.name)
            {
                return err(f("name"), m);
            }
            if !group_names.insert(g.name.as_str()) {
                return err(f("name"), format!("duplicate group name `{}`", g.name));
            }
            if g.count == 0 {
                return err(f("count"), "must be at least 1");
            }
            if g.health < 1 {
                return err(f("health"), format!("must be at least 1, got {}", g.health));
            }
            let mi = match &g.map {
                None => Some(0),
                Some(name) => map_index.get(name.as_str()).copied(),
            };
            let Some(mi) = mi else {
                return err(
                    f("map"),
                    format!("no map named `{}`", g.map.as_deref().unwrap_or("")),
                );
            };
            let a = &g.aircraft;
            if !(a.airspeed_mps > 0.0 && a.airspeed_mps.is_finite()) {
                return err(
                    f("aircraft.airspeed_mps"),
                    format!("must be positive, got {}", a.airspeed_mps),
                );
            }
            if !(a.sink_rate_mps > 0.0 && a.sink_rate_mps.is_finite()) {
                return err(
                    f("aircraft.sink_rate_mps"),
                    format!("must be positive, got {}", a.sink_rate_mps),
                );
            }
            if !(a.c_phi > 0.0 && a.c_phi.is_finite()) {
                return err(
                    f("aircraft.c_phi"),
                    format!("must be positive, got {}", a.c_phi),
                );
            }
            if !(a.bank_limit_deg > 0.0 && a.bank_limit_deg < 90.0) {
                return err(
                    f("aircraft.bank_limit_deg"),
                    format!("must be in (0, 90) degrees, got {}", a.bank_limit_deg),
                );
            }
            if !(a.roll_decel_mps2 > 0.0 && a.roll_decel_mps2.is_finite()) {
                return err(
                    f("aircraft.roll_decel_mps2"),
                    format!("must be positive, got {}", a.roll_decel_mps2),
                );
            }
            if !(a.wind_mps.0.is_finite() && a.wind_mps.1.is_finite())
                || Vec2::new(a.wind_mps.0, a.wind_mps.1).length() >= a.airspeed_mps
            {
                return err(
                    f("aircraft.wind_mps"),
                    "must be finite and slower than the airspeed",
                );
            }
            if let Err(m) = g.controller.validate() {
                return err(f("controller"), m);
            }
            if let Err(m) = g.controller.check_model(&mut checked_models) {
                return err(f("controller"), m);
            }
            if g.goal.as_ref().unwrap_or(&self.goal).per_aircraft()
                && let Err(m) = g.controller.flies_any_goal()
            {
                return err(f("controller"), m);
            }
            let t = &self.maps[mi].terrain;
            let n = t.size as f32;
            let s = &g.start;
            let (cx, cy, cz) = s.centre_tiles;
            let (hx, hy) = s.half_xy_tiles;
            if !(hx >= 0.0 && hy >= 0.0 && s.depth_tiles >= 0.0) {
                return err(f("start.half_xy_tiles"), "extents must be ≥ 0");
            }
            if !(cx - hx >= 0.0 && cx + hx <= n && cy - hy >= 0.0 && cy + hy <= n) {
                return err(
                    f("start.centre_tiles"),
                    format!(
                        "start box x {}..{}, y {}..{} tiles is not inside the {}×{} map",
                        cx - hx,
                        cx + hx,
                        cy - hy,
                        cy + hy,
                        t.size,
                        t.size
                    ),
                );
            }
            let ztop = cz * t.tile_m;
            let zbot = (cz - s.depth_tiles) * t.tile_m;
            if !(zbot > 0.0 && ztop <= l.z_max_m) {
                return err(
                    f("start.centre_tiles"),
                    format!(
                        "start heights {zbot}..{ztop} m must lie in (0, z_max_m = {}]",
                        l.z_max_m
                    ),
                );
            }
            match &s.heading_deg {
                HeadingSpec::Fixed(h) if !h.is_finite() => {
                    return err(f("start.heading_deg"), "must be finite");
                }
                HeadingSpec::Uniform(a, b) if !(a.is_finite() && b.is_finite() && a <= b) => {
                    return err(f("start.heading_deg"), "needs finite lo ≤ hi");
                }
                _ => {}
            }
            if let Some(goal) = &g.goal {
                self.validate_goal(goal, &f("goal"), Some(mi))?;
            }
            if let Some(c) = &g.camera {
                if !(1..=8192).contains(&c.width) || !(1..=8192).contains(&c.height) {
                    return err(
                        f("camera"),
                        format!(
                            "frame size must be 1..=8192 pixels, got {}×{}",
                            c.width, c.height
                        ),
                    );
                }
                if !(c.fov_deg > 0.0 && c.fov_deg < 90.0) {
                    return err(
                        f("camera.fov_deg"),
                        format!("must be in (0, 90) degrees, got {}", c.fov_deg),
                    );
                }
                if c.every_steps == 0 {
                    return err(f("camera.every_steps"), "must be at least 1");
                }
            }
        }
        Ok(())
    }

    fn validate_goal(
        &self,
        goal: &GoalSpec,
        field: &str,
        map: Option<usize>,
    ) -> Result<(), (String, String)> {
        let maps: Vec<usize> = match map {
            Some(m) => vec![m],
            None => (0..self.maps.len()).collect(),
        };
        for mi in maps {
            let t = &self.maps[mi].terrain;
            let ext = t.extent_m();
            let p = match goal {
                GoalSpec::Poi | GoalSpec::PoiAnyGrass => continue,
                GoalSpec::BestReachable {
                    rank,
                    recheck_s,
                    commit_m,
                } => {
                    if let Err(m) = rank.validate() {
                        return Err((format!("{field}.rank"), m));
                    }
                    if !(recheck_s.is_finite() && *recheck_s >= 0.0) {
                        return Err((
                            format!("{field}.recheck_s"),
                            format!(
                                "must be a finite number of seconds ≥ 0 (0: never), not {recheck_s}"
                            ),
                        ));
                    }
                    if !(commit_m.is_finite() && *commit_m >= 0.0) {
                        return Err((
                            format!("{field}.commit_m"),
                            format!("must be a finite number of metres ≥ 0, not {commit_m}"),
                        ));
                    }
                    continue;
                }
                GoalSpec::Tile(x, y) => {
                    if *x >= t.size || *y >= t.size {
                        return Err((
                            field.into(),
                            format!("tile ({x}, {y}) is outside the {}×{} map", t.size, t.size),
                        ));
                    }
                    continue;
                }
                GoalSpec::Metres(x, y) => Vec2::new(*x, *y),
            };
            if !(p.x >= 0.0 && p.y >= 0.0 && p.x < ext && p.y < ext) {
                return Err((
                    field.into(),
                    format!("({}, {}) m is outside the {ext} m map", p.x, p.y),
                ));
            }
        }
        Ok(())
    }
}
