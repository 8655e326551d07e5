//! The recorder thread's side of [`super::RerunPlugin`]: [`Writer`] owns the
//! `RecordingStream`, turns the simulation's messages into Rerun entities (maps, batched
//! positions sent as columns, paths, scalars, events, camera frames) and never panics: a
//! failing sink only warns once.

use super::{GroupInfo, MapStatic, Msg, RerunConfig, RerunSink, StepMsg};
use crate::prelude::*;
use std::collections::HashMap;

/// (step, sim_time, per group the positions of its active aircraft).
type PendingStep = (i64, f64, Vec<Vec<[f32; 3]>>);

/// (step, sim_time, altitude m, bank °, health) of one aircraft at one step.
type ScalarRow = (i64, f64, f32, f32, i32);

/// The recorder thread's state: owns the stream and the path/scalar buffers.
pub(super) struct Writer {
    rec: ::rerun::RecordingStream,
    cfg: RerunConfig,
    groups: Vec<GroupInfo>,
    paths: Vec<HashMap<u32, Vec<[f32; 3]>>>,
    scalars: HashMap<(u16, u32), Vec<ScalarRow>>,
    /// Buffered positions: (step, sim_time, per group the active aircraft's positions),
    /// sent as columns every `position_flush` steps.
    pending: Vec<PendingStep>,
    last_step: u64,
    warned: bool,
    /// Map names by map id (from the static message).
    map_names: Vec<String>,
    /// Per map, the strips chosen again in flight so far.
    rechosen: HashMap<u16, Vec<[[f32; 3]; 2]>>,
}

impl Writer {
    pub(super) fn new(rec: ::rerun::RecordingStream, cfg: RerunConfig) -> Self {
        Writer {
            rec,
            cfg,
            groups: Vec::new(),
            paths: Vec::new(),
            scalars: HashMap::new(),
            pending: Vec::new(),
            last_step: 0,
            warned: false,
            map_names: Vec::new(),
            rechosen: HashMap::new(),
        }
    }

    /// Sends the buffered positions: per group one columnar chunk (one row per step).
    fn flush_positions(&mut self) {
        if self.pending.is_empty() {
            return;
        }
        let pending = std::mem::take(&mut self.pending);
        let steps = ::rerun::TimeColumn::new_sequence("step", pending.iter().map(|p| p.0));
        let times = ::rerun::TimeColumn::new_duration_secs("sim_time", pending.iter().map(|p| p.1));
        for g in 0..self.groups.len() {
            let lengths: Vec<usize> = pending
                .iter()
                .map(|p| p.2.get(g).map_or(0, |v| v.len()))
                .collect();
            let flat: Vec<[f32; 3]> = pending
                .iter()
                .flat_map(|p| p.2.get(g).into_iter().flatten().copied())
                .collect();
            let path = format!("world/aircraft/{}", self.groups[g].name);
            match ::rerun::Points3D::new(flat).columns(lengths) {
                Ok(cols) => {
                    let r = self
                        .rec
                        .send_columns(path, [steps.clone(), times.clone()], cols);
                    self.check(r);
                }
                Err(e) => self.check::<(), _>(Err(e)),
            }
        }
    }

    fn check<T, E: std::fmt::Display>(&mut self, r: Result<T, E>) {
        if let Err(e) = r
            && !self.warned
        {
            log::warn!("rerun logging failed (the run goes on): {e}");
            self.warned = true;
        }
    }

    fn group_name(&self, g: u16) -> String {
        self.groups
            .get(g as usize)
            .map_or_else(|| format!("group{g}"), |g| g.name.clone())
    }

    pub(super) fn handle(&mut self, m: Msg) {
        match m {
            Msg::Static { maps, groups } => {
                self.paths = vec![HashMap::new(); groups.len().max(1)];
                // Colour and size of each group's points, once; positions come as columns.
                for g in &groups {
                    let c = g.colour;
                    let style = ::rerun::Points3D::update_fields()
                        .with_colors([::rerun::Color::from_rgb(c[0], c[1], c[2])])
                        .with_radii([8.0f32]);
                    let r = self
                        .rec
                        .log_static(format!("world/aircraft/{}", g.name), &style);
                    self.check(r);
                }
                self.groups = groups;
                self.map_names = maps.iter().map(|m| m.0.name.clone()).collect();
                for (grid, goal, field, strips) in maps {
                    self.log_map(map_static(&grid, goal, field, strips));
                }
            }
            Msg::Step(s) => self.log_step(*s),
            Msg::Finish => {}
        }
    }

    fn log_map(&mut self, m: MapStatic) {
        let (w, h, px) = m.image;
        let img = ::rerun::Image::from_rgb24(px, [w, h]);
        let r = self.rec.log_static(format!("maps/{}/image", m.name), &img);
        self.check(r);
        let e = m.extent;
        let ground =
            ::rerun::Mesh3D::new([[0.0, 0.0, 0.0], [e, 0.0, 0.0], [e, e, 0.0], [0.0, e, 0.0]])
                .with_triangle_indices([[0, 1, 2], [0, 2, 3]])
                .with_vertex_texcoords([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
                .with_albedo_texture_image(img);
        let r = self
            .rec
            .log_static(format!("world/{}/ground", m.name), &ground);
        self.check(r);
        let (pos, col): (Vec<[f32; 3]>, Vec<[u8; 3]>) = m.obstacles.into_iter().unzip();
        let pts = ::rerun::Points3D::new(pos)
            .with_colors(
                col.into_iter()
                    .map(|c| ::rerun::Color::from_rgb(c[0], c[1], c[2])),
            )
            .with_radii([3.0f32]);
        let r = self
            .rec
            .log_static(format!("world/{}/obstacles", m.name), &pts);
        self.check(r);
        let goal = ::rerun::Points3D::new([[m.goal[0], m.goal[1], 1.0]])
            .with_colors([::rerun::Color::from_rgb(220, 20, 20)])
            .with_radii([12.0f32])
            .with_labels(["goal"]);
        let r = self.rec.log_static(format!("world/{}/goal", m.name), &goal);
        self.check(r);
        let outline = ::rerun::LineStrips3D::new(m.outline)
            .with_colors([::rerun::Color::from_rgb(255, 255, 255)])
            .with_radii([1.5f32]);
        let r = self
            .rec
            .log_static(format!("world/{}/target_field", m.name), &outline);
        self.check(r);
        if !m.strips.is_empty() {
            let strips = ::rerun::LineStrips3D::new(m.strips)
                .with_colors([::rerun::Color::from_rgb(255, 215, 0)])
                .with_radii([4.0f32]);
            let r = self
                .rec
                .log_static(format!("world/{}/sites", m.name), &strips);
            self.check(r);
        }
        let r = self.rec.log_static(
            format!("maps/{}/goal", m.name),
            &::rerun::Points2D::new([[m.goal[0] / e * w as f32, (1.0 - m.goal[1] / e) * h as f32]])
                .with_colors([::rerun::Color::from_rgb(220, 20, 20)])
                .with_radii([6.0f32]),
        );
        self.check(r);
    }

    fn log_step(&mut self, mut s: StepMsg) {
        self.rec.set_time_sequence("step", s.step as i64);
        self.rec.set_duration_secs("sim_time", s.t);
        self.last_step = s.step;
        self.pending
            .push((s.step as i64, s.t, std::mem::take(&mut s.positions)));
        if self.pending.len() as u64 >= self.cfg.position_flush.max(1) {
            self.flush_positions();
        }
        for &(g, i, p, bank, hp) in &s.samples {
            if let Some(m) = self.paths.get_mut(g as usize) {
                m.entry(i).or_default().push(p);
            }
            if i < self.cfg.scalars_per_group {
                self.scalars.entry((g, i)).or_default().push((
                    s.step as i64,
                    s.t,
                    p[2],
                    bank.to_degrees(),
                    hp,
                ));
            }
        }
        let mut maps_changed: Vec<u16> = Vec::new();
        for &(m, strip) in &s.sites {
            self.rechosen.entry(m).or_default().push(strip);
            if !maps_changed.contains(&m) {
                maps_changed.push(m);
            }
        }
        for m in maps_changed {
            let Some(name) = self.map_names.get(m as usize) else {
                continue;
            };
            let strips = ::rerun::LineStrips3D::new(self.rechosen[&m].iter().copied())
                .with_colors([::rerun::Color::from_rgb(255, 120, 0)])
                .with_radii([4.0f32]);
            let r = self
                .rec
                .log(format!("world/{name}/sites_rechosen"), &strips);
            self.check(r);
        }
        if let Some(first) = s.events.first() {
            // One row per step holding all of this step's outcome events.
            let log = ::rerun::TextLog::new(first.as_str())
                .with_many_text(s.events.iter().map(|e| e.as_str()));
            let r = self.rec.log("events", &log);
            self.check(r);
        }
        for (g, i, w, h, px) in s.cameras {
            let path = format!("camera/{}/{i}", self.group_name(g));
            let r = self.rec.log(path, &::rerun::Image::from_rgb24(px, [w, h]));
            self.check(r);
        }
        if self.cfg.path_every > 0 && s.step.is_multiple_of(self.cfg.path_every) {
            self.log_paths();
        }
    }

    fn log_paths(&mut self) {
        for g in 0..self.groups.len() {
            let Some(m) = self.paths.get(g) else { continue };
            let mut keys: Vec<&u32> = m.keys().collect();
            keys.sort();
            let strips: Vec<Vec<[f32; 3]>> = keys.into_iter().map(|k| m[k].clone()).collect();
            let c = self.groups[g].colour;
            let ls = ::rerun::LineStrips3D::new(strips)
                .with_colors([::rerun::Color::from_rgb(c[0], c[1], c[2])])
                .with_radii([1.0f32]);
            let r = self
                .rec
                .log(format!("world/paths/{}", self.groups[g].name), &ls);
            self.check(r);
        }
    }

    pub(super) fn close(&mut self) {
        self.flush_positions();
        self.rec.set_time_sequence("step", self.last_step as i64);
        self.log_paths();
        let mut keys: Vec<(u16, u32)> = self.scalars.keys().copied().collect();
        keys.sort();
        for key in keys {
            let rows = &self.scalars[&key];
            let base = format!("aircraft/{}/{}", self.group_name(key.0), key.1);
            let steps = ::rerun::TimeColumn::new_sequence("step", rows.iter().map(|r| r.0));
            let times =
                ::rerun::TimeColumn::new_duration_secs("sim_time", rows.iter().map(|r| r.1));
            for (name, vals) in [
                (
                    "altitude",
                    rows.iter().map(|r| r.2 as f64).collect::<Vec<f64>>(),
                ),
                ("bank", rows.iter().map(|r| r.3 as f64).collect()),
                ("health", rows.iter().map(|r| r.4 as f64).collect()),
            ] {
                let cols = ::rerun::Scalars::new(vals).columns_of_unit_batches();
                match cols {
                    Ok(cols) => {
                        let r = self.rec.send_columns(
                            format!("{base}/{name}"),
                            [steps.clone(), times.clone()],
                            cols,
                        );
                        self.check(r);
                    }
                    Err(e) => self.check::<(), _>(Err(e)),
                }
            }
        }
        // A file is flushed to the end; a viewer that went away (or never answered) must not
        // hold the run hostage, so streams get a bounded wait.
        let r = match self.cfg.sink {
            RerunSink::File(_) => self.rec.flush_blocking(),
            _ => self
                .rec
                .flush_with_timeout(std::time::Duration::from_secs(10)),
        };
        self.check(r);
    }
}

/// What the recorder logs once per map (built on the recorder thread).
fn map_static(grid: &MapGrid, goal: Vec2, field: u32, strips: Vec<[[f32; 3]; 2]>) -> MapStatic {
    let img = crate::terrain::png::render_map(grid, (512 / grid.size).max(1), Some(goal));
    let obstacles = grid
        .data
        .obstacles
        .iter()
        .map(|o| {
            let c = grid.tile_centre(o.cell % grid.size, o.cell / grid.size);
            ([c.x, c.y, o.height], o.kind.colour())
        })
        .collect();
    // Outline of the target field: tile edges between it and anything else.
    let n = grid.size;
    let inside = |x: i64, y: i64| {
        x >= 0 && y >= 0 && x < n as i64 && y < n as i64 && {
            let c = (y as u32 * n + x as u32) as usize;
            grid.data.fields[c] == field && grid.data.kinds[c] == TerrainKind::Grass as u8
        }
    };
    let t = grid.tile_m;
    let mut outline = Vec::new();
    for y in 0..n as i64 {
        for x in 0..n as i64 {
            if !inside(x, y) {
                continue;
            }
            let (x0, y0, x1, y1) = (
                x as f32 * t,
                y as f32 * t,
                (x + 1) as f32 * t,
                (y + 1) as f32 * t,
            );
            if !inside(x - 1, y) {
                outline.push([[x0, y0, 0.5], [x0, y1, 0.5]]);
            }
            if !inside(x + 1, y) {
                outline.push([[x1, y0, 0.5], [x1, y1, 0.5]]);
            }
            if !inside(x, y - 1) {
                outline.push([[x0, y0, 0.5], [x1, y0, 0.5]]);
            }
            if !inside(x, y + 1) {
                outline.push([[x0, y1, 0.5], [x1, y1, 0.5]]);
            }
        }
    }
    MapStatic {
        name: grid.name.clone(),
        extent: grid.extent,
        image: (img.width(), img.height(), img.into_raw()),
        obstacles,
        goal: goal.to_array(),
        outline,
        strips,
    }
}
