//! Rerun recording and live streaming (`engine run --rrd PATH | --spawn | --connect [URL]`).
//!
//! [`RerunPlugin`] adds one system in `SimSystems::Log`, [`record_step`]. It never calls Rerun
//! itself: it copies what this step shows (positions per controller group, new outcomes,
//! camera frames that are due) into a message for a recorder thread that owns the
//! `RecordingStream`. The simulation therefore never waits for encoding or I/O, a failing sink
//! only produces warnings, and nothing in the logging path can panic the run.
//!
//! A recording holds, on the timelines `step` and `sim_time`:
//! * `maps/<map>/image`: each map as a static image; `world/<map>/ground`: the same image as a
//!   textured ground plane in 3D; `world/<map>/obstacles` (points at their tops, coloured by
//!   kind); `world/<map>/goal` and `world/<map>/target_field` (the field's outline);
//! * `world/aircraft/<group>`: one batched points entity per group, coloured by controller
//!   (positions buffered and sent as columns every [`RerunConfig::position_flush`] steps:
//!   one chunk per group instead of one message per step);
//! * `world/paths/<group>`: each aircraft's path as line strips (at the end, and every
//!   [`RerunConfig::path_every`] steps when streaming live);
//! * `aircraft/<group>/<index>/{altitude,bank,health}`: scalars for the first
//!   [`RerunConfig::scalars_per_group`] aircraft of each group, sent as columns at the end;
//! * `events`: one text event per outcome;
//! * `camera/<group>/<index>`: camera frames of camera aircraft, every
//!   [`RerunConfig::camera_every`] steps.

use crate::aircraft::{Active, AircraftId, ControlInput, PosX, PosY, PosZ};
use crate::episode::OutcomeRecord;
use crate::health::Health;
use crate::prelude::*;
use crate::sim::GroupNames;
use crate::vision::CameraImage;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::mpsc::{Sender, channel};
use std::thread::JoinHandle;

/// Where a recording goes.
#[derive(Clone, Debug, PartialEq)]
pub enum RerunSink {
    /// An `.rrd` file (written to a temporary name, renamed at the end).
    File(PathBuf),
    /// Spawn a viewer (`rerun` on PATH) and stream to it.
    Spawn,
    /// Stream to a running viewer at this gRPC URL (default: the local viewer).
    Connect(Option<String>),
}

/// Recording settings.
#[derive(Clone, Debug, PartialEq)]
pub struct RerunConfig {
    /// Destination.
    pub sink: RerunSink,
    /// Log positions every this many steps.
    pub every: u64,
    /// Refresh the path line strips every this many steps (0: only at the end).
    pub path_every: u64,
    /// Send the buffered positions (as columns) every this many steps.
    pub position_flush: u64,
    /// Scalars (altitude, bank, health) for this many aircraft per group.
    pub scalars_per_group: u32,
    /// Log camera frames every this many steps.
    pub camera_every: u64,
}

impl Default for RerunConfig {
    fn default() -> Self {
        RerunConfig {
            sink: RerunSink::File(PathBuf::from("run.rrd")),
            every: 1,
            path_every: 100,
            position_flush: 50,
            scalars_per_group: 32,
            camera_every: 10,
        }
    }
}

impl RerunConfig {
    /// With this sink. A file gets the paths once, at the end (playback shows them whole);
    /// a live viewer gets them refreshed every 100 steps so they grow while it watches.
    pub fn with_sink(mut self, sink: RerunSink) -> Self {
        self.path_every = if matches!(sink, RerunSink::File(_)) {
            0
        } else {
            100
        };
        self.sink = sink;
        self
    }
}

/// Adds the recorder (see the module docs).
pub struct RerunPlugin {
    /// Settings.
    pub config: RerunConfig,
}

/// Group display data.
#[derive(Clone, Debug)]
struct GroupInfo {
    name: String,
    colour: [u8; 3],
}

enum Msg {
    Static {
        maps: Vec<(MapGrid, Vec2, u32)>,
        groups: Vec<GroupInfo>,
    },
    Step(Box<StepMsg>),
    Finish,
}

struct MapStatic {
    name: String,
    extent: f32,
    image: (u32, u32, Vec<u8>),
    obstacles: Vec<([f32; 3], [u8; 3])>,
    goal: [f32; 2],
    outline: Vec<[[f32; 3]; 2]>,
}

struct StepMsg {
    step: u64,
    t: f64,
    /// Per group: positions of its active aircraft.
    positions: Vec<Vec<[f32; 3]>>,
    /// (group, index, position, altitude, bank, health) for every active aircraft.
    samples: Vec<(u16, u32, [f32; 3], f32, i32)>,
    events: Vec<String>,
    cameras: Vec<(u16, u32, u32, u32, Vec<u8>)>,
}

/// The live recorder: the sender to its thread.
#[derive(Resource)]
pub struct RerunRecorder {
    tx: Mutex<Option<Sender<Msg>>>,
    handle: Mutex<Option<JoinHandle<()>>>,
    done: Mutex<Option<std::sync::mpsc::Receiver<()>>>,
    config: RerunConfig,
    started: bool,
}

impl RerunRecorder {
    /// Flushes and closes the recording (also done when the app is dropped).
    pub fn finish(&self) {
        if let Ok(mut tx) = self.tx.lock()
            && let Some(tx) = tx.take()
        {
            let _ = tx.send(Msg::Finish);
        }
        // A file is always written to the end. A live viewer that does not take the data
        // (gone, or never there) must not hold the run: after a bounded wait the recorder is
        // left behind and ends with the process.
        let waited = match (
            &self.config.sink,
            self.done.lock().ok().and_then(|mut d| d.take()),
        ) {
            (RerunSink::File(_), _) | (_, None) => true,
            (_, Some(done)) => done
                .recv_timeout(std::time::Duration::from_secs(30))
                .is_ok(),
        };
        if !waited {
            log::warn!(
                "the Rerun viewer did not take the recording within 30 s; leaving it behind"
            );
            if let Ok(mut h) = self.handle.lock() {
                h.take();
            }
            return;
        }
        if let Ok(mut h) = self.handle.lock()
            && let Some(h) = h.take()
            && h.join().is_err()
        {
            log::warn!("rerun recorder thread panicked; the recording may be incomplete");
        }
    }

    fn send(&self, m: Msg) {
        if let Ok(tx) = self.tx.lock()
            && let Some(tx) = tx.as_ref()
        {
            let _ = tx.send(m);
        }
    }
}

impl Drop for RerunRecorder {
    fn drop(&mut self) {
        self.finish();
    }
}

/// The viewer layout a recording opens with: the 3D world large on the left with the event
/// log under it; the map and camera frames (tabs) and the altitude, bank and health series on
/// the right.
pub fn layout() -> ::rerun::blueprint::Blueprint {
    use ::rerun::blueprint::{
        Blueprint, Horizontal, Spatial2DView, Spatial3DView, Tabs, TextLogView, TimeSeriesView,
        Vertical,
    };
    Blueprint::new(
        Horizontal::new([
            Vertical::new([
                Spatial3DView::new("World").with_origin("/world").into(),
                TextLogView::new("Events").with_origin("/events").into(),
            ])
            .with_row_shares([3.0, 1.0])
            .into(),
            Vertical::new([
                Tabs::new([
                    Spatial2DView::new("Map").with_origin("/maps").into(),
                    Spatial2DView::new("Cameras").with_origin("/camera").into(),
                ])
                .into(),
                TimeSeriesView::new("Altitude m, bank °, health")
                    .with_origin("/aircraft")
                    .into(),
            ])
            .into(),
        ])
        .with_column_shares([2.0, 1.0]),
    )
}

/// Opens the sink and starts the recorder thread.
pub fn start_recorder(config: RerunConfig) -> Result<RerunRecorder, String> {
    let builder =
        ::rerun::RecordingStreamBuilder::new("deadstick").with_default_blueprint(layout());
    let (rec, tmp_file) = match &config.sink {
        RerunSink::File(path) => {
            if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            }
            let name = path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
            let rec = builder
                .save(&tmp)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            (rec, Some((tmp, path.clone())))
        }
        RerunSink::Spawn => (
            builder
                .spawn()
                .map_err(|e| format!("cannot spawn the Rerun viewer: {e}"))?,
            None,
        ),
        RerunSink::Connect(url) => {
            let r = match url {
                Some(u) => builder.connect_grpc_opts(u.clone()),
                None => builder.connect_grpc(),
            };
            (
                r.map_err(|e| format!("cannot connect to the Rerun viewer: {e}"))?,
                None,
            )
        }
    };
    let (tx, rx) = channel::<Msg>();
    let (done_tx, done_rx) = channel::<()>();
    let cfg = config.clone();
    let handle = std::thread::Builder::new()
        .name("rerun-recorder".into())
        .spawn(move || {
            let mut w = Writer::new(rec, cfg);
            for m in rx {
                let done = matches!(m, Msg::Finish);
                w.handle(m);
                if done {
                    break;
                }
            }
            w.close();
            drop(w);
            let _ = done_tx.send(());
            if let Some((tmp, path)) = tmp_file
                && let Err(e) = std::fs::rename(&tmp, &path)
            {
                log::warn!("cannot move the recording to {}: {e}", path.display());
            }
        })
        .map_err(|e| format!("cannot start the recorder thread: {e}"))?;
    Ok(RerunRecorder {
        tx: Mutex::new(Some(tx)),
        handle: Mutex::new(Some(handle)),
        done: Mutex::new(Some(done_rx)),
        config,
        started: false,
    })
}

impl Plugin for RerunPlugin {
    fn build(&self, app: &mut App) {
        match start_recorder(self.config.clone()) {
            Ok(r) => {
                app.insert_resource(r);
                app.add_systems(SimSchedule, record_step.in_set(SimSystems::Log));
            }
            Err(e) => log::error!("recording disabled: {e}"),
        }
    }
}

/// Distinct colours for controller groups.
const PALETTE: [[u8; 3]; 8] = [
    [230, 57, 70],
    [29, 120, 220],
    [255, 183, 3],
    [42, 157, 143],
    [155, 93, 229],
    [244, 128, 36],
    [0, 180, 216],
    [200, 200, 200],
];

fn static_message(world: &mut World) -> Msg {
    let mut goals: HashMap<u16, (Vec2, u32)> = HashMap::new();
    let mut gq = world.query::<(&MapId, &Goal)>();
    for (m, g) in gq.iter(world) {
        goals.entry(m.0).or_insert((g.pos, g.field));
    }
    let mut q = world.query::<(&MapId, &MapGrid)>();
    let mut maps: Vec<(u16, (MapGrid, Vec2, u32))> = q
        .iter(world)
        .map(|(id, grid)| {
            let (goal, field) = goals.get(&id.0).copied().unwrap_or((Vec2::ZERO, u32::MAX));
            (id.0, (grid.clone(), goal, field))
        })
        .collect();
    maps.sort_by_key(|(id, _)| *id);
    let groups = world
        .get_resource::<GroupNames>()
        .map(|g| g.0.clone())
        .unwrap_or_default();
    Msg::Static {
        maps: maps.into_iter().map(|(_, m)| m).collect(),
        groups: groups
            .into_iter()
            .enumerate()
            .map(|(i, name)| GroupInfo {
                name,
                colour: PALETTE[i % PALETTE.len()],
            })
            .collect(),
    }
}

/// What the recorder logs once per map (built on the recorder thread).
fn map_static(grid: &MapGrid, goal: Vec2, field: u32) -> MapStatic {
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
    }
}

/// The columns the recorder reads.
pub type RecordQuery = (
    &'static AircraftId,
    &'static PosX,
    &'static PosY,
    &'static PosZ,
    &'static ControlInput,
    &'static Health,
    Option<&'static CameraImage>,
);

/// Copies this step's data to the recorder thread.
pub fn record_step(world: &mut World, active: &mut QueryState<RecordQuery, With<Active>>) {
    let started = world.resource::<RerunRecorder>().started;
    if !started {
        let m = static_message(world);
        let mut r = world.resource_mut::<RerunRecorder>();
        r.started = true;
        r.send(m);
    }
    let clock = *world.resource::<SimClock>();
    let (every, camera_every) = {
        let c = &world.resource::<RerunRecorder>().config;
        (c.every, c.camera_every)
    };
    let n_groups = world.get_resource::<GroupNames>().map_or(0, |g| g.0.len());
    let step = clock.step + 1;
    let log_now = step.is_multiple_of(every.max(1));
    let cam_now = step.is_multiple_of(camera_every.max(1));
    let mut msg = StepMsg {
        step,
        t: clock.t + clock.dt as f64,
        positions: vec![Vec::new(); n_groups.max(1)],
        samples: Vec::with_capacity(world.resource::<crate::sim::SimStatus>().active),
        events: Vec::new(),
        cameras: Vec::new(),
    };
    if log_now || cam_now {
        for (id, x, y, z, u, h, cam) in active.iter(world) {
            let p = [x.0, y.0, z.0];
            if log_now {
                if let Some(v) = msg.positions.get_mut(id.group as usize) {
                    v.push(p);
                }
                msg.samples.push((id.group, id.index, p, u.bank, h.hp));
            }
            if cam_now && let Some(c) = cam.filter(|c| !c.pixels.is_empty()) {
                {
                    msg.cameras
                        .push((id.group, id.index, c.width, c.height, c.pixels.clone()));
                }
            }
        }
    }
    // Outcomes decided this step.
    let ended = world.resource::<crate::episode::EndedThisStep>().0.clone();
    if !ended.is_empty() {
        let names = world
            .get_resource::<GroupNames>()
            .map(|g| g.0.clone())
            .unwrap_or_default();
        for e in ended {
            let (Some(id), Some(r)) = (world.get::<AircraftId>(e), world.get::<OutcomeRecord>(e))
            else {
                continue;
            };
            let g = names.get(id.group as usize).cloned().unwrap_or_default();
            msg.events.push(format!(
                "{g}#{}: {} at ({:.0}, {:.0}) m, {:.0} m from the goal{}",
                id.index,
                r.outcome.label(),
                r.stop.x,
                r.stop.y,
                r.distance_to_goal,
                if r.in_target_field {
                    ", in the target field"
                } else {
                    ""
                }
            ));
        }
    }
    world
        .resource::<RerunRecorder>()
        .send(Msg::Step(Box::new(msg)));
}

/// (step, sim_time, per group the positions of its active aircraft).
type PendingStep = (i64, f64, Vec<Vec<[f32; 3]>>);

/// (step, sim_time, altitude m, bank °, health) of one aircraft at one step.
type ScalarRow = (i64, f64, f32, f32, i32);

/// The recorder thread's state: owns the stream and the path/scalar buffers.
struct Writer {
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
}

impl Writer {
    fn new(rec: ::rerun::RecordingStream, cfg: RerunConfig) -> Self {
        Writer {
            rec,
            cfg,
            groups: Vec::new(),
            paths: Vec::new(),
            scalars: HashMap::new(),
            pending: Vec::new(),
            last_step: 0,
            warned: false,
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

    fn handle(&mut self, m: Msg) {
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
                for (grid, goal, field) in maps {
                    self.log_map(map_static(&grid, goal, field));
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

    fn close(&mut self) {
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
