//! Rerun recording and live streaming (`engine run --rrd PATH | --spawn | --connect [URL]`).
//!
//! [`RerunPlugin`] is the engine's one Rerun path. [`RerunPlugin::start`] opens the sink (an
//! error is a [`RecordingError`]); the plugin then adds one system in `SimSystems::Log`,
//! [`record_step`], and finishes the recording when the app exits (or, at the latest, when the
//! app is dropped). [`LossLog`] (`losses.rs`) records `engine train`'s loss curves beside it.
//! [`record_step`] never calls Rerun itself: it copies what this step shows (positions per controller group, new outcomes,
//! camera frames that are due) into a message for a recorder thread that owns the
//! `RecordingStream`. The simulation therefore never waits for encoding or I/O, a failing sink
//! only produces warnings, and nothing in the logging path can panic the run.
//!
//! A recording holds, on the timelines `step` and `sim_time`:
//! * `maps/<map>/image`: each map as a static image; `world/<map>/ground`: the same image as a
//!   textured ground plane in 3D; `world/<map>/obstacles` (points at their tops, coloured by
//!   kind); `world/<map>/goal` and `world/<map>/target_field` (the field's outline);
//!   `world/<map>/sites`: the landing strips chosen for `BestReachable` goals at spawn, as
//!   lines from threshold to end; `world/<map>/sites_rechosen`: those chosen again in flight
//!   (`recheck_s`), on the timelines from the step they were chosen (each row holds every
//!   strip chosen again so far), each with an `events` line;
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

mod losses;
mod writer;

pub use losses::LossLog;
use writer::Writer;

/// A recording that cannot be made: the sink could not be opened or the recorder not started.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot record: {0}")]
pub struct RecordingError(pub String);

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
    /// The started recorder, moved into the world by `build`.
    recorder: Mutex<Option<RerunRecorder>>,
}

impl RerunPlugin {
    /// Opens the sink of `config` and starts the recorder thread.
    pub fn start(config: RerunConfig) -> Result<Self, RecordingError> {
        Ok(RerunPlugin {
            recorder: Mutex::new(Some(start_recorder(config)?)),
        })
    }
}

/// Group display data.
#[derive(Clone, Debug)]
pub(crate) struct GroupInfo {
    pub(crate) name: String,
    pub(crate) colour: [u8; 3],
}

pub(crate) enum Msg {
    Static {
        maps: Vec<MapEntry>,
        groups: Vec<GroupInfo>,
    },
    Step(Box<StepMsg>),
    Finish,
}

/// One map as the recorder gets it: grid, goal, target field, chosen landing strips.
pub(crate) type MapEntry = (MapGrid, Vec2, u32, Vec<[[f32; 3]; 2]>);

pub(crate) struct MapStatic {
    pub(crate) name: String,
    pub(crate) extent: f32,
    pub(crate) image: (u32, u32, Vec<u8>),
    pub(crate) obstacles: Vec<([f32; 3], [u8; 3])>,
    pub(crate) goal: [f32; 2],
    pub(crate) outline: Vec<[[f32; 3]; 2]>,
    pub(crate) strips: Vec<[[f32; 3]; 2]>,
}

pub(crate) struct StepMsg {
    pub(crate) step: u64,
    pub(crate) t: f64,
    /// Per group: positions of its active aircraft.
    pub(crate) positions: Vec<Vec<[f32; 3]>>,
    /// (group, index, position, altitude, bank, health) for every active aircraft.
    pub(crate) samples: Vec<(u16, u32, [f32; 3], f32, i32)>,
    pub(crate) events: Vec<String>,
    pub(crate) cameras: Vec<(u16, u32, u32, u32, Vec<u8>)>,
    /// Strips chosen again in flight this step: (map, threshold to end).
    pub(crate) sites: Vec<(u16, [[f32; 3]; 2])>,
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
pub fn start_recorder(config: RerunConfig) -> Result<RerunRecorder, RecordingError> {
    start_recorder_inner(config).map_err(RecordingError)
}

fn start_recorder_inner(config: RerunConfig) -> Result<RerunRecorder, String> {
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
        let recorder = self.recorder.lock().ok().and_then(|mut r| r.take());
        let Some(recorder) = recorder else {
            log::error!("the Rerun plugin was built twice; recording only once");
            return;
        };
        app.insert_resource(recorder);
        app.add_systems(SimSchedule, record_step.in_set(SimSystems::Log));
        app.add_systems(Last, finish_recording);
    }
}

/// Finishes the recording when the app exits.
fn finish_recording(mut exit: MessageReader<AppExit>, recorder: Res<RerunRecorder>) {
    if exit.read().next().is_some() {
        recorder.finish();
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
    // The strips chosen for `BestReachable` goals, once each, in a stable order.
    let mut strips: HashMap<u16, Vec<[[f32; 3]; 2]>> = HashMap::new();
    let mut sq = world.query::<(&MapId, &crate::sites::LandingSite)>();
    for (m, site) in sq.iter(world) {
        let a = site.0.threshold();
        let b = a + site.0.dir() * site.0.length_m;
        strips
            .entry(m.0)
            .or_default()
            .push([[a.x, a.y, 1.0], [b.x, b.y, 1.0]]);
    }
    for v in strips.values_mut() {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        v.dedup();
    }
    let mut q = world.query::<(&MapId, &MapGrid)>();
    let mut maps: Vec<(u16, MapEntry)> = q
        .iter(world)
        .map(|(id, grid)| {
            let (goal, field) = goals.get(&id.0).copied().unwrap_or((Vec2::ZERO, u32::MAX));
            let s = strips.remove(&id.0).unwrap_or_default();
            (id.0, (grid.clone(), goal, field, s))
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
        sites: Vec::new(),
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
    // Sites chosen again in flight this step.
    let changes: Vec<(Entity, crate::sites::Site)> = world
        .get_resource::<crate::sites::SiteChanges>()
        .map(|c| c.0.clone())
        .unwrap_or_default();
    if !changes.is_empty() {
        let names = world
            .get_resource::<GroupNames>()
            .map(|g| g.0.clone())
            .unwrap_or_default();
        for (e, site) in changes {
            let (Some(id), Some(map)) = (world.get::<AircraftId>(e), world.get::<MapId>(e)) else {
                continue;
            };
            let a = site.threshold();
            let b = a + site.dir() * site.length_m;
            msg.sites.push((map.0, [[a.x, a.y, 1.0], [b.x, b.y, 1.0]]));
            let g = names.get(id.group as usize).cloned().unwrap_or_default();
            msg.events.push(format!(
                "{g}#{}: landing site chosen again: field {} at ({:.0}, {:.0}) m",
                id.index, site.field, a.x, a.y
            ));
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
