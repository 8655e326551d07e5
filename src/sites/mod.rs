//! Landing sites: where an aircraft whose engine has quit can put down, and which of those it
//! can still reach.
//!
//! A [`SiteCatalogue`] is computed once per (map, aircraft type), deterministically, from the
//! map grid alone ([`catalogue`]). Every field whose surface the user allows (grass by
//! default; see [`SiteOptions::surfaces`]) gets candidate strips through the centre of its
//! largest all-admissible square (the field's pole, [`crate::terrain::poi::poles_per_label`]),
//! one per direction of a fan of [`SiteOptions::directions`] courses. A strip ([`Site`]) is the
//! clear run through that centre along the course, inside the one field, on admissible tiles
//! without obstacles, along its centreline and along both its sides
//! ([`SiteOptions::width_m`] wide), with an end margin cut off each end. It is kept when:
//!
//! * its length holds the still-air ground roll plus [`SiteOptions::roll_margin_m`];
//! * nothing stands above the glide path under its approach: along
//!   [`SiteOptions::approach_m`] before the touchdown point, every obstacle is at least
//!   [`SiteOptions::clearance_m`] below the still-air glide line. Where obstacles by the
//!   field's edge stand above it, the touchdown point is moved into the field (a displaced
//!   threshold, as on a runway with obstacles before it) until the glide clears them, to
//!   within the half-tile sampling of the approach, by up to [`SiteOptions::displace_m`], and
//!   the strip is what is left of the run beyond it;
//! * the approach starts on the map.
//!
//! Its quality in [0, 1] is the product of a surface weight (grass 1, sand 0.7, crops 0.5,
//! orchard 0.4), a length term (`min(1, length / (2 × needed))`) and a width term
//! (`min(1, half width / 40 m)`, the half side of the field's pole square).
//!
//! [`reach`] decides which sites an aircraft can reach from its state (Dubins paths at the bank
//! limit in the air mass, the sink, the wind and a height margin; [`dubins`] finds the paths),
//! and [`Feasibility`] is what a trial's record says about it. [`choose`] picks an aircraft's
//! site at spawn, by its [`Rank`] among the reachable sites, those still reachable at
//! [`ReachOptions::prefer_radius_factor`] first; [`SitesPlugin`] owns re-choosing in flight ([`Rechoose`],
//! [`rechoose_sites`]): controllers that keep per-site state refresh it when a
//! [`LandingSite`] is inserted.

pub mod dubins;
pub mod reach;

pub use reach::{Reach, ReachOptions, reach_site};

use crate::aircraft::dynamics::GlideParams;
use crate::terrain::{MapGrid, TerrainKind, poi};
use bevy_ecs::prelude::*;
use glam::Vec2;
use serde::{Deserialize, Serialize};

/// How a map's landing sites are found (every field has a default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SiteOptions {
    /// Surfaces a strip may lie on (water is never admissible).
    pub surfaces: Vec<TerrainKind>,
    /// Courses tried per field, evenly spread over 360°.
    pub directions: u32,
    /// Run cut off each end of the clear run, m.
    pub end_margin_m: f32,
    /// Length a strip needs beyond the still-air ground roll, m.
    pub roll_margin_m: f32,
    /// Length of approach checked for obstacles before touchdown, m.
    pub approach_m: f32,
    /// Height by which obstacles must stay below the glide line, m.
    pub clearance_m: f32,
    /// Smallest pole square a field needs to get strips, tiles.
    pub min_side_tiles: u32,
    /// Width of a strip, m: its run must be clear along both its sides, half this off the
    /// centreline, as along the centreline itself. A strip that runs along a field's edge
    /// leaves no room for the few metres by which a landing misses the centreline.
    pub width_m: f32,
    /// Longest displacement of the touchdown point into the field to clear obstacles under
    /// the approach, m (0: a strip whose approach is blocked at the run's end is dropped).
    pub displace_m: f32,
}

impl Default for SiteOptions {
    fn default() -> Self {
        SiteOptions {
            surfaces: vec![TerrainKind::Grass],
            directions: 16,
            end_margin_m: 24.0,
            roll_margin_m: 30.0,
            approach_m: 400.0,
            clearance_m: 3.0,
            min_side_tiles: 3,
            width_m: 30.0,
            displace_m: 400.0,
        }
    }
}

impl SiteOptions {
    /// Checks the values; the error is `(field, message)`.
    #[allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)]
    pub fn validate(&self) -> Result<(), (String, String)> {
        let e = |f: &str, m: &str| Err((f.to_string(), m.to_string()));
        if self.surfaces.is_empty() {
            return e("surfaces", "no surface is allowed: at least one is needed");
        }
        if self.surfaces.contains(&TerrainKind::Water) {
            return e("surfaces", "water is never a landing surface");
        }
        if !(1..=360).contains(&self.directions) {
            return e("directions", "must be 1 to 360");
        }
        for (f, v) in [
            ("end_margin_m", self.end_margin_m),
            ("roll_margin_m", self.roll_margin_m),
            ("approach_m", self.approach_m),
            ("clearance_m", self.clearance_m),
            ("width_m", self.width_m),
            ("displace_m", self.displace_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return e(f, "must be a finite number ≥ 0");
            }
        }
        if self.min_side_tiles == 0 {
            return e("min_side_tiles", "must be at least 1");
        }
        Ok(())
    }
}

impl SiteOptions {
    /// Per terrain kind (by discriminant): may a strip lie on it? Water never.
    pub fn admissible(&self) -> [bool; 6] {
        let mut ok = [false; 6];
        for k in &self.surfaces {
            ok[*k as usize] = true;
        }
        ok[TerrainKind::Water as usize] = false;
        ok
    }
}

/// Surface weight in a site's quality.
pub fn surface_weight(kind: TerrainKind) -> f32 {
    match kind {
        TerrainKind::Grass => 1.0,
        TerrainKind::Sand => 0.7,
        TerrainKind::Crops => 0.5,
        TerrainKind::Orchard => 0.4,
        TerrainKind::Forest => 0.1,
        TerrainKind::Water => 0.0,
    }
}

/// One landing strip.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Site {
    /// Voronoi field the strip lies in.
    pub field: u32,
    /// Its surface.
    pub kind: TerrainKind,
    /// Threshold: the first touchdown point, m.
    pub touchdown: [f32; 2],
    /// Unit landing course (the heading at touchdown and during the roll).
    pub course: [f32; 2],
    /// Usable length from the threshold, m.
    pub length_m: f32,
    /// Half side of the field's pole square (lateral room), m.
    pub half_width_m: f32,
    /// Room for a straight final before the threshold, on the map and at most 3 km, m.
    pub final_room_m: f32,
    /// Quality in [0, 1] (see the module docs).
    pub quality: f32,
}

impl Site {
    /// Threshold as a vector.
    pub fn threshold(&self) -> Vec2 {
        Vec2::from_array(self.touchdown)
    }

    /// Course as a vector.
    pub fn dir(&self) -> Vec2 {
        Vec2::from_array(self.course)
    }

    /// The goal point controllers aim at: the middle of the strip.
    pub fn aim(&self) -> Vec2 {
        self.threshold() + self.dir() * (0.5 * self.length_m)
    }
}

/// The landing sites of one map for one aircraft type, in a deterministic order (by field,
/// then course).
#[derive(Clone, Debug, PartialEq)]
pub struct SiteCatalogue {
    /// The strips.
    pub sites: Vec<Site>,
    /// Side of the square map, m: the paths of the reach model stay on it.
    pub extent_m: f32,
}

/// Length of clear run from `from` along `dir` over tiles of `field` whose kind is admissible
/// and that hold no obstacle, on the centreline and `half_width` m to either side of it,
/// sampled every quarter tile, up to `cap`.
#[allow(clippy::too_many_arguments)]
fn clear_run(
    grid: &MapGrid,
    ok: &[bool; 6],
    field: u32,
    from: Vec2,
    dir: Vec2,
    half_width: f32,
    cap: f32,
) -> f32 {
    let step = 0.25 * grid.tile_m;
    let side = dir.perp() * half_width;
    let clear = |p: Vec2| {
        grid.cell(p.x, p.y).is_some_and(|cell| {
            ok[grid.data.kinds[cell] as usize]
                && grid.data.fields[cell] == field
                && grid.data.cell_obstacle[cell] == u32::MAX
        })
    };
    let mut d = 0.0;
    while d < cap {
        let p = from + dir * (d + step);
        if !(clear(p) && clear(p + side) && clear(p - side)) {
            break;
        }
        d += step;
    }
    d
}

/// How far the touchdown point at `threshold` (course `u`) must move along the course for
/// every obstacle along [`SiteOptions::approach_m`] before it to stand at least
/// [`SiteOptions::clearance_m`] below the still-air glide line (`ratio` metres forward per
/// metre of sink), sampled every half tile: `None` past `most` (at most
/// [`SiteOptions::displace_m`], and no further than the run leaves the roll). An obstacle
/// found above the line moves the point just far enough for that sample to clear it, and the
/// approach from there is checked again; the samples move with the point, so an obstacle can
/// be found again a little nearer, and the point may end up to half a tile further in than
/// the least displacement that clears.
fn displacement(
    grid: &MapGrid,
    threshold: Vec2,
    u: Vec2,
    ratio: f32,
    most: f32,
    o: &SiteOptions,
) -> Option<f32> {
    let mut d = 0.0f32;
    'scan: loop {
        let thr = threshold + u * d;
        let mut x = 0.0;
        while x < o.approach_m {
            let h = grid.obstacle_height_at(thr - u * x);
            if h > 0.0 && h + o.clearance_m > x / ratio {
                // Just past where this sample meets the line: d grows by at least a tenth of
                // a metre a hit, so the scan ends.
                d += (h + o.clearance_m) * ratio - x + 0.1;
                if d > most {
                    return None;
                }
                continue 'scan;
            }
            x += 0.5 * grid.tile_m;
        }
        return Some(d);
    }
}

/// The strips through `centre` inside `field`, one per course of the fan that passes the checks
/// of the module docs. `half_width_m` is the lateral room recorded on them.
pub fn strips_through(
    grid: &MapGrid,
    centre: Vec2,
    field: u32,
    half_width_m: f32,
    p: &GlideParams,
    o: &SiteOptions,
) -> Vec<Site> {
    let ok = o.admissible();
    let Some(cell) = grid.cell(centre.x, centre.y) else {
        return Vec::new();
    };
    let kind = TerrainKind::from_u8(grid.data.kinds[cell]);
    if !ok[kind as usize] || grid.data.fields[cell] != field {
        return Vec::new();
    }
    let need = p.roll_distance() + o.roll_margin_m;
    let ratio = p.glide_ratio();
    let cap = 4.0 * need + 2.0 * o.end_margin_m;
    let mut out = Vec::new();
    for k in 0..o.directions {
        let a = k as f32 * std::f32::consts::TAU / o.directions as f32;
        let u = Vec2::new(a.cos(), a.sin());
        let w = 0.5 * o.width_m;
        let back = clear_run(grid, &ok, field, centre, -u, w, cap);
        let fwd = clear_run(grid, &ok, field, centre, u, w, cap);
        let length = back + fwd - 2.0 * o.end_margin_m;
        if length < need {
            continue;
        }
        // The approach: every obstacle under it below the glide line, the touchdown point
        // displaced into the run as far as that takes, and its start on the map.
        let most = o.displace_m.min(length - need);
        let thr = centre - u * (back - o.end_margin_m);
        let Some(d) = displacement(grid, thr, u, ratio, most, o) else {
            continue;
        };
        let length = length - d;
        if length < need {
            // Only by a rounding unit past `most`.
            continue;
        }
        let threshold = centre - u * (back - o.end_margin_m - d);
        let start = threshold - u * o.approach_m;
        if !grid.contains(start.x, start.y) {
            continue;
        }
        // Room for a final: along −u from the threshold to 150 m inside the map's edge.
        let room = (0..=24)
            .map(|k| k as f32 * 125.0)
            .take_while(|d| {
                let q = threshold - u * *d;
                q.x > 150.0 && q.y > 150.0 && q.x < grid.extent - 150.0 && q.y < grid.extent - 150.0
            })
            .last()
            .unwrap_or(0.0);
        let quality = surface_weight(kind)
            * (length / (2.0 * need)).min(1.0)
            * (half_width_m / 40.0).min(1.0);
        out.push(Site {
            field,
            kind,
            touchdown: threshold.to_array(),
            course: u.to_array(),
            length_m: length,
            half_width_m,
            final_room_m: room,
            quality,
        });
    }
    out
}

/// The catalogue of `grid` for an aircraft with parameters `p` (see the module docs). One
/// O(tiles) pass finds every field's pole; the strips cost O(fields × directions × run).
pub fn catalogue(grid: &MapGrid, p: &GlideParams, o: &SiteOptions) -> SiteCatalogue {
    let n = grid.size as usize;
    let ok = o.admissible();
    let mask: Vec<bool> = grid
        .data
        .kinds
        .iter()
        .zip(&grid.data.cell_obstacle)
        .map(|(&k, &ob)| ok[k as usize] && ob == u32::MAX)
        .collect();
    let poles = poi::poles_per_label(&mask, &grid.data.fields, n, n);
    let mut sites = Vec::new();
    for (field, pole) in poles {
        if pole.side < o.min_side_tiles {
            continue;
        }
        let (cx, cy) = pole.centre_tiles();
        let centre = Vec2::new(cx * grid.tile_m, cy * grid.tile_m);
        let half = 0.5 * pole.side as f32 * grid.tile_m;
        sites.extend(strips_through(grid, centre, field, half, p, o));
    }
    SiteCatalogue {
        sites,
        extent_m: grid.extent,
    }
}

/// What a trial's record says about whether its task could be done at all, computed from its
/// start state at spawn (see [`reach`]).
#[derive(Component, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Feasibility {
    /// The aircraft's goal could be reached from its start (some strip through the goal or in
    /// the goal's field is reachable).
    pub goal_reachable: bool,
    /// Some site of the catalogue could be reached.
    pub any_reachable: bool,
    /// Height to spare at the goal's best strip, m (negative: short by that much; none when
    /// no strip through the goal or in its field holds the roll).
    pub margin_m: Option<f32>,
    /// Height to spare at the best-margin site of the catalogue, m (none without sites).
    pub best_margin_m: Option<f32>,
    /// Quality of the best reachable site less that of the goal's strip (0 when the goal is
    /// the best; the best's quality when the goal is unreachable; none when nothing is).
    pub regret: Option<f32>,
    /// Sites in the catalogue.
    pub sites: u32,
}

/// The chosen site of an aircraft whose goal is `BestReachable`: controllers that fly to a
/// strip (the scripted pattern) use its threshold and course.
#[derive(Component, Clone, Copy, Debug, PartialEq)]
pub struct LandingSite(pub Site);

/// The site catalogue of a `BestReachable` aircraft's map and type (the one its site was
/// chosen from): controllers that lose the path to their strip look for another strip of
/// the same field in it.
#[derive(Component, Clone, Debug)]
pub struct Catalogue(pub std::sync::Arc<SiteCatalogue>);

/// How `BestReachable` ranks the reachable sites. The default is `Quality`: on
/// `anywhere.ron` it lands more than `Weighted(200.0)` (the earlier default) and `Margin` for
/// every controller, because most height to spare is also most height to lose.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum Rank {
    /// Most height to spare.
    Margin,
    /// Best quality (ties: more height to spare).
    #[default]
    Quality,
    /// Height to spare plus this many metres per unit of quality.
    Weighted(f32),
}

impl Rank {
    fn score(&self, quality: f32, margin: f32) -> f32 {
        match *self {
            Rank::Margin => margin,
            Rank::Quality => quality * 1e6 + margin,
            Rank::Weighted(w) => margin + w * quality,
        }
    }

    /// Checks the value.
    pub fn validate(&self) -> Result<(), String> {
        match self {
            Rank::Weighted(w) if !(w.is_finite() && *w >= 0.0) => {
                Err("the weight must be a finite number of metres ≥ 0".into())
            }
            _ => Ok(()),
        }
    }
}

/// Every site's verdict for one aircraft, in catalogue order (`None`: the strip cannot hold
/// the roll in this wind).
pub fn reach_all(
    cat: &SiteCatalogue,
    s: &crate::aircraft::dynamics::GliderState,
    p: &GlideParams,
    o: &ReachOptions,
) -> Vec<Option<Reach>> {
    let a = reach::Aircraft::new(s, p, o).on_map(cat.extent_m);
    cat.sites
        .iter()
        .map(|site| reach::reach_from(&a, site, p, site.kind.roll_friction(), o))
        .collect()
}

/// The best reachable site by `rank`, or when none is reachable the one with most height to
/// spare (still a best effort), with the aircraft's [`Feasibility`]. Sites also reachable at
/// [`ReachOptions::prefer_radius_factor`] come before the other reachable ones. `None` when
/// the catalogue holds no site that can hold the roll.
pub fn choose(
    cat: &SiteCatalogue,
    s: &crate::aircraft::dynamics::GliderState,
    p: &GlideParams,
    o: &ReachOptions,
    rank: Rank,
) -> Option<(Site, Reach, Feasibility)> {
    let verdicts = reach_all(cat, s, p, o);
    // The verdicts at the preferred radius, only for the sites reachable at the model's.
    let prefer = ReachOptions {
        radius_factor: o.prefer_radius_factor,
        ..*o
    };
    let pa = reach::Aircraft::new(s, p, &prefer).on_map(cat.extent_m);
    let preferred = |i: usize| {
        let site = &cat.sites[i];
        o.prefer_radius_factor <= o.radius_factor
            || reach::reach_from(&pa, site, p, site.kind.roll_friction(), &prefer)
                .is_some_and(|r| r.reachable)
    };
    let mut best: Option<(usize, (bool, f32))> = None;
    let mut fallback: Option<(usize, f32)> = None;
    let mut best_q: Option<f32> = None;
    for (i, v) in verdicts.iter().enumerate() {
        let Some(r) = v else { continue };
        let q = cat.sites[i].quality;
        if r.reachable {
            best_q = Some(best_q.map_or(q, |b: f32| b.max(q)));
            let sc = rank.score(q, r.margin_m);
            // The preferred test runs only where it could change the choice: not for a site
            // that ranks below a preferred one.
            let could_win = best.is_none_or(|(_, (pref, b))| !pref || sc > b);
            if could_win {
                let key = (preferred(i), sc);
                if best.is_none_or(|(_, b)| key > b) {
                    best = Some((i, key));
                }
            }
        }
        if fallback.is_none_or(|(_, b)| r.margin_m > b) {
            fallback = Some((i, r.margin_m));
        }
    }
    let i = best.map(|b| b.0).or(fallback.map(|f| f.0))?;
    let r = verdicts[i].expect("chosen verdicts exist");
    let site = cat.sites[i];
    let f = Feasibility {
        goal_reachable: r.reachable,
        any_reachable: best.is_some(),
        margin_m: Some(r.margin_m),
        best_margin_m: fallback.map(|f| f.1),
        regret: best_q.map(|b| if r.reachable { b - site.quality } else { b }),
        sites: cat.sites.len() as u32,
    };
    Some((site, r, f))
}

/// [`choose`], or when no site of the catalogue holds the roll in this wind the longest strip
/// as a best effort, recorded as infeasible: the site a `BestReachable` aircraft flies to,
/// for `engine run` and the vector environment alike. `None` only for an empty catalogue.
pub fn choose_or_longest(
    cat: &SiteCatalogue,
    s: &crate::aircraft::dynamics::GliderState,
    p: &GlideParams,
    o: &ReachOptions,
    rank: Rank,
) -> Option<(Site, Feasibility)> {
    if let Some((site, _, f)) = choose(cat, s, p, o, rank) {
        return Some((site, f));
    }
    let site = *cat
        .sites
        .iter()
        .max_by(|a, b| a.length_m.total_cmp(&b.length_m))?;
    let f = Feasibility {
        goal_reachable: false,
        any_reachable: false,
        margin_m: None,
        best_margin_m: None,
        regret: None,
        sites: cat.sites.len() as u32,
    };
    Some((site, f))
}

/// The strips through a fixed goal (`pos` in `field`), with the lateral room there: computed
/// once per goal, for [`goal_feasibility`].
pub fn goal_strips(
    grid: &MapGrid,
    pos: Vec2,
    field: u32,
    p: &GlideParams,
    so: &SiteOptions,
) -> Vec<Site> {
    strips_through(grid, pos, field, grid.clearance_at(pos).0, p, so)
}

/// The strip an aircraft flying to a fixed goal (`pos` in `field`) lands on when it needs one
/// (observation v3 and its scripted teacher): of the goal's own strips ([`goal_strips`] with
/// the scenario's catalogue options `so`), the one with the most length to spare beyond the
/// ground roll in this wind, the first of the fan on a tie. A function of the map, the goal,
/// the options and the aircraft (wind included) only, so a dataset and the controllers that
/// fly its models agree on it. `None` when no strip through the goal holds the roll.
pub fn goal_site(
    grid: &MapGrid,
    pos: Vec2,
    field: u32,
    p: &GlideParams,
    so: &SiteOptions,
) -> Option<Site> {
    let mut best: Option<(f32, Site)> = None;
    for st in goal_strips(grid, pos, field, p, so) {
        let u = st.dir();
        let slack =
            st.length_m - reach::roll_m(p.airspeed + p.wind.dot(u), p, st.kind.roll_friction());
        if best.is_none_or(|(b, _)| slack > b) {
            best = Some((slack, st));
        }
    }
    best.map(|b| b.1)
}

/// The [`Feasibility`] of a fixed goal in `field` whose own strips are `own`
/// ([`goal_strips`]): it is reachable when one of those or a catalogue site in its field is.
pub fn goal_feasibility(
    cat: &SiteCatalogue,
    own: &[Site],
    field: u32,
    s: &crate::aircraft::dynamics::GliderState,
    p: &GlideParams,
    o: &ReachOptions,
) -> Feasibility {
    let verdicts = reach_all(cat, s, p, o);
    // The goal's best strip by margin, and whether any of its strips is reachable (a strip
    // can have the most height to spare and still be too high to lose).
    let mut goal: Option<(f32, f32)> = None; // (margin, quality)
    let mut goal_reachable = false;
    for (site, v) in own
        .iter()
        .map(|st| {
            let v = reach_site(s, st, p, st.kind.roll_friction(), o, Some(cat.extent_m));
            (st, v)
        })
        .chain(cat.sites.iter().zip(verdicts.iter().copied()))
    {
        if site.field != field {
            continue;
        }
        let Some(r) = v else { continue };
        goal_reachable |= r.reachable;
        if goal.is_none_or(|(m, _)| r.margin_m > m) {
            goal = Some((r.margin_m, site.quality));
        }
    }
    let mut best_margin: Option<f32> = None;
    let mut best_q: Option<f32> = None;
    for (site, v) in cat.sites.iter().zip(&verdicts) {
        let Some(r) = v else { continue };
        best_margin = Some(best_margin.map_or(r.margin_m, |b| b.max(r.margin_m)));
        if r.reachable {
            best_q = Some(best_q.map_or(site.quality, |b| b.max(site.quality)));
        }
    }
    Feasibility {
        goal_reachable,
        any_reachable: best_q.is_some() || goal_reachable,
        margin_m: goal.map(|g| g.0),
        best_margin_m: best_margin,
        regret: best_q.map(|b| match goal {
            Some((_, q)) if goal_reachable => (b - q).max(0.0),
            _ => b,
        }),
        sites: cat.sites.len() as u32,
    }
}

/// Re-choosing in flight (`BestReachable(recheck_s: …)`): what an aircraft needs to choose
/// again from where it is. Inserted at spawn with the aircraft's catalogue; [`SitesPlugin`]'s
/// [`rechoose_sites`] reads it.
#[derive(Component, Clone, Debug)]
pub struct Rechoose {
    /// Steps between checks (≥ 1).
    pub every_steps: u64,
    /// Height below which the aircraft keeps its site, m.
    pub commit_m: f32,
    /// The ranking of the reachable sites.
    pub rank: Rank,
    /// The reachability test.
    pub reach: ReachOptions,
    /// Its map's catalogue, shared by the aircraft of a (map, aircraft type).
    pub catalogue: std::sync::Arc<SiteCatalogue>,
    /// How many times the site changed (recorded as `site_changes`).
    pub changes: u32,
}

/// The landing-site systems: re-choosing in flight.
pub struct SitesPlugin;

impl bevy_app::Plugin for SitesPlugin {
    fn build(&self, app: &mut bevy_app::App) {
        app.init_resource::<SiteChanges>();
        app.init_resource::<CatalogueOptions>();
        app.add_systems(
            crate::sim::SimSchedule,
            rechoose_sites.in_set(crate::sim::SimSystems::Observe),
        );
    }
}

/// The scenario's catalogue options (`landing.sites`), inserted at spawn (and by the dataset
/// job into the worlds it flies its batches in): the systems that look a fixed goal's strip
/// up ([`goal_site`]) build it as the scenario's catalogue and feasibility do. Without it
/// (a world built by hand), the default options.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct CatalogueOptions(pub SiteOptions);

/// The sites chosen again in flight this step: (aircraft, its new site), in the order they
/// were chosen; [`rechoose_sites`] fills it anew every step (the Rerun recording draws them).
#[derive(Resource, Default, Debug)]
pub struct SiteChanges(pub Vec<(Entity, Site)>);

/// Every [`Rechoose::every_steps`] steps of flight above [`Rechoose::commit_m`]: an aircraft
/// whose [`LandingSite`] is no
/// longer reachable from where it is takes the best reachable one by its rank, or when none
/// is, the one with most height to spare if that has more than its own. It gets the new
/// `LandingSite` and `Goal` (the strip's middle, its field); controllers that keep per-site
/// state refresh it when a `LandingSite` is inserted. A site still reachable is kept, so an
/// aircraft does not dither between sites of about the same score.
pub fn rechoose_sites(
    clock: Res<crate::sim::SimClock>,
    mut q: Query<
        (
            Entity,
            &mut Rechoose,
            &LandingSite,
            &crate::aircraft::AircraftType,
            crate::aircraft::KinematicsQuery,
        ),
        With<crate::aircraft::Active>,
    >,
    table: Res<crate::aircraft::AircraftTable>,
    mut changed: ResMut<SiteChanges>,
    mut commands: Commands,
) {
    let step = clock.step;
    changed.0.clear();
    for (e, mut r, site, ty, k) in &mut q {
        if step == 0 || !step.is_multiple_of(r.every_steps.max(1)) {
            continue;
        }
        let s = k.state();
        if s.phase != crate::aircraft::dynamics::Phase::Flying || s.pos.z < r.commit_m {
            continue;
        }
        let p = &table.0[ty.0 as usize];
        let own = reach_site(
            &s,
            &site.0,
            p,
            site.0.kind.roll_friction(),
            &r.reach,
            Some(r.catalogue.extent_m),
        );
        if own.is_some_and(|v| v.reachable) {
            continue;
        }
        let Some((new, v, _)) = choose(&r.catalogue, &s, p, &r.reach, r.rank) else {
            continue;
        };
        let own_margin = own.map_or(f32::NEG_INFINITY, |v| v.margin_m);
        if new == site.0 || (!v.reachable && v.margin_m <= own_margin) {
            continue;
        }
        r.changes += 1;
        changed.0.push((e, new));
        commands.entity(e).insert((
            LandingSite(new),
            crate::aircraft::Goal {
                pos: new.aim(),
                field: new.field,
            },
        ));
    }
}
