//! `deadstick._core`: the engine's vector environment ([`deadstick::vecenv::VecEnv`]) as a
//! Python class.
//!
//! [`Core`] owns the engine world and one numpy array per result (observations, rewards,
//! terminations, truncations and, with a camera, images). A step reads the actions straight
//! out of the caller's float32 array, runs the engine, which writes into those arrays, and
//! returns them (copies of them when `copy` is set, as Gymnasium's own vector environments
//! do) with the info dict in Gymnasium 1.x's vector layout (`key` and `_key` mask arrays).
//! The Python package (`deadstick/`) wraps it in `gymnasium.vector.VectorEnv` and
//! `gymnasium.Env` classes.

use deadstick::observation::{OBS_DIM, OBS_LAYOUT, ObsVersion};
use deadstick::scenario::Scenario;
use deadstick::vecenv::{AutoReset, Buffers, EnvOptions, EpisodeEnd, Reward, VecEnv};
use numpy::{
    PyArray1, PyArray2, PyArray4, PyArrayDyn, PyArrayMethods, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::path::Path;

/// The scenario used when none is given (`scenarios/gym.ron`).
const DEFAULT_SCENARIO: &str = include_str!("../../scenarios/gym.ron");

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The engine's vector environment (see the module docs).
#[pyclass(unsendable, module = "deadstick._core")]
pub struct Core {
    env: VecEnv,
    arrays: Arrays,
    /// The actions of the step being taken (copied from the caller's array).
    actions: Vec<f32>,
    copy: bool,
}

/// The result arrays the engine writes into.
struct Arrays {
    obs: Py<PyArray2<f32>>,
    reward: Py<PyArray1<f64>>,
    terminated: Py<PyArray1<bool>>,
    truncated: Py<PyArray1<bool>>,
    image: Option<Py<PyArray4<u8>>>,
}

/// Mutable slices of the result arrays.
///
/// SAFETY (for every use below): the arrays are created by [`Core::new`], contiguous, of the
/// sizes the environment expects, and only touched while the GIL is held by this call, which
/// does not run Python code while the slices live; Python code sees them only between calls.
unsafe fn slices<'py>(py: Python<'py>, c: &'py Arrays) -> Buffers<'py> {
    unsafe {
        Buffers {
            obs: c.obs.bind(py).as_slice_mut().expect("contiguous"),
            reward: c.reward.bind(py).as_slice_mut().expect("contiguous"),
            terminated: c.terminated.bind(py).as_slice_mut().expect("contiguous"),
            truncated: c.truncated.bind(py).as_slice_mut().expect("contiguous"),
            image: c
                .image
                .as_ref()
                .map(|i| i.bind(py).as_slice_mut().expect("contiguous")),
        }
    }
}

impl Core {
    /// The observation to hand out: the arrays themselves or copies, a dict with an image.
    fn observation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let pick = |a: Bound<'py, PyAny>| -> PyResult<Bound<'py, PyAny>> {
            if self.copy {
                a.call_method0("copy")
            } else {
                Ok(a)
            }
        };
        let state = pick(self.arrays.obs.bind(py).clone().into_any())?;
        match &self.arrays.image {
            None => Ok(state),
            Some(img) => {
                let d = PyDict::new(py);
                d.set_item("state", state)?;
                d.set_item("image", pick(img.bind(py).clone().into_any())?)?;
                Ok(d.into_any())
            }
        }
    }

    /// Gymnasium's vector info for the episodes that ended: for each key, an array over the
    /// environments and a `_key` mask.
    fn end_info<'py>(&self, py: Python<'py>, ends: &[EpisodeEnd]) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        if ends.is_empty() {
            return Ok(d);
        }
        let n = self.env.num_envs();
        let mut mask = vec![false; n];
        let mut success = vec![false; n];
        let mut dist = vec![0f64; n];
        let mut steps = vec![0i64; n];
        let none = py.None();
        let mut outcome: Vec<Py<PyAny>> = (0..n).map(|_| none.clone_ref(py)).collect();
        for e in ends {
            mask[e.env] = true;
            success[e.env] = e.success;
            dist[e.env] = e.distance_to_goal as f64;
            steps[e.env] = e.steps as i64;
            outcome[e.env] = pyo3::types::PyString::new(py, e.outcome.label())
                .into_any()
                .unbind();
        }
        d.set_item("outcome", PyArray1::from_vec(py, outcome))?;
        d.set_item("_outcome", PyArray1::from_slice(py, &mask))?;
        d.set_item("success", PyArray1::from_vec(py, success))?;
        d.set_item("_success", PyArray1::from_slice(py, &mask))?;
        d.set_item("distance_to_goal", PyArray1::from_vec(py, dist))?;
        d.set_item("_distance_to_goal", PyArray1::from_slice(py, &mask))?;
        d.set_item("episode_steps", PyArray1::from_vec(py, steps))?;
        d.set_item("_episode_steps", PyArray1::from_slice(py, &mask))?;
        Ok(d)
    }

    /// The info of a step: the end info, or in `SameStep` mode `final_obs` / `final_info`.
    fn step_info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let ends = self.env.ends();
        if ends.is_empty() || self.env.options().autoreset != AutoReset::SameStep {
            return self.end_info(py, ends);
        }
        let n = self.env.num_envs();
        let d = PyDict::new(py);
        let none = py.None();
        let mut finals: Vec<Py<PyAny>> = (0..n).map(|_| none.clone_ref(py)).collect();
        let mut mask = vec![false; n];
        let fo = self.env.final_obs();
        for e in ends {
            let dim = self.env.obs_dim();
            let row = PyArray1::from_slice(py, &fo[e.env * dim..(e.env + 1) * dim]);
            finals[e.env] = match self.env.image_size() {
                None => row.into_any().unbind(),
                Some((w, h)) => {
                    let len = (w * h * 3) as usize;
                    let img = PyArray1::from_slice(
                        py,
                        &self.env.final_image()[e.env * len..(e.env + 1) * len],
                    )
                    .reshape([h as usize, w as usize, 3])?;
                    let od = PyDict::new(py);
                    od.set_item("state", row)?;
                    od.set_item("image", img)?;
                    od.into_any().unbind()
                }
            };
            mask[e.env] = true;
        }
        d.set_item("final_obs", PyArray1::from_vec(py, finals))?;
        d.set_item("_final_obs", PyArray1::from_slice(py, &mask))?;
        d.set_item("final_info", self.end_info(py, ends)?)?;
        d.set_item("_final_info", PyArray1::from_slice(py, &mask))?;
        Ok(d)
    }

    /// Steps with the actions in `self.actions`.
    fn do_step(&mut self, py: Python<'_>) -> PyResult<()> {
        // SAFETY: see `slices`.
        let bufs = unsafe { slices(py, &self.arrays) };
        self.env.step(&self.actions, bufs).map_err(value_error)
    }
}

/// Copies the actions of a step into `out`: a C-contiguous float32 array of `n` values (any
/// shape, e.g. `(n,)` or `(n, 1)`). Anything else is a `TypeError`, which the Python side
/// answers by converting once and calling again. The copy (n floats) means the array may even
/// be a view of the engine's own output buffers (`copy=False`): nothing the step writes can
/// alias what it reads.
fn read_actions(a: &Bound<'_, PyAny>, n: usize, out: &mut Vec<f32>) -> PyResult<()> {
    let arr = a
        .cast::<PyArrayDyn<f32>>()
        .map_err(|_| PyTypeError::new_err("actions must be a float32 numpy array"))?;
    let ro = arr.readonly();
    let s = ro
        .as_slice()
        .map_err(|_| PyTypeError::new_err("actions must be C-contiguous"))?;
    if s.len() != n {
        return Err(PyValueError::new_err(format!(
            "got {} actions (shape {:?}) for {n} environments",
            s.len(),
            arr.shape()
        )));
    }
    out.clear();
    out.extend_from_slice(s);
    Ok(())
}

#[pymethods]
impl Core {
    /// Builds `num_envs` environments from `scenario` (a RON file; `None`: the built-in
    /// `gym.ron`).
    #[new]
    #[pyo3(signature = (scenario=None, num_envs=1, seed=0, group=None, autoreset_mode="next_step",
        reward="sparse", max_episode_steps=None, camera=false, threads=1, copy=true, observation=1))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scenario: Option<&str>,
        num_envs: usize,
        seed: u64,
        group: Option<String>,
        autoreset_mode: &str,
        reward: &str,
        max_episode_steps: Option<u64>,
        camera: bool,
        threads: usize,
        copy: bool,
        observation: u32,
    ) -> PyResult<Self> {
        // The learned controllers' matrix kernels, as `engine` checks them.
        deadstick::learn::matmul_kernels_from_env().map_err(value_error)?;
        let version = ObsVersion::from_number(observation).ok_or_else(|| {
            value_error(format!(
                "observation = {observation}: the engine knows observation versions 1, 2 and 3"
            ))
        })?;
        let s = match scenario {
            Some(path) => Scenario::load(path),
            None => Scenario::from_str_named(DEFAULT_SCENARIO, Path::new("gym.ron")),
        }
        .map_err(value_error)?;
        let opts = EnvOptions {
            group,
            autoreset: AutoReset::parse(autoreset_mode).map_err(value_error)?,
            reward: Reward::parse(reward).map_err(value_error)?,
            max_steps: max_episode_steps,
            camera,
            threads,
            observation: version,
        };
        let env = py
            .detach(|| VecEnv::new(&s, num_envs, seed, opts))
            .map_err(value_error)?;
        let n = env.num_envs();
        let image = env.image_size().map(|(w, h)| {
            PyArray4::<u8>::zeros(py, [n, h as usize, w as usize, 3], false).unbind()
        });
        let mut core = Core {
            arrays: Arrays {
                obs: PyArray2::<f32>::zeros(py, [n, env.obs_dim()], false).unbind(),
                reward: PyArray1::<f64>::zeros(py, n, false).unbind(),
                terminated: PyArray1::<bool>::zeros(py, n, false).unbind(),
                truncated: PyArray1::<bool>::zeros(py, n, false).unbind(),
                image,
            },
            actions: Vec::with_capacity(n),
            copy,
            env,
        };
        // The observations of the starts.
        // SAFETY: see `slices`.
        let bufs = unsafe { slices(py, &core.arrays) };
        core.env
            .reset(None, None, Some(&vec![false; n]), bufs)
            .map_err(value_error)?;
        Ok(core)
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.env.num_envs()
    }

    /// Bank limit, rad: actions are clamped to ± this.
    #[getter]
    fn bank_limit(&self) -> f32 {
        self.env.bank_limit()
    }

    /// Episode step limit.
    #[getter]
    fn max_episode_steps(&self) -> u64 {
        self.env.max_steps()
    }

    /// The first environment's goal (x, y), m (every environment's with a fixed goal).
    #[getter]
    fn goal(&self) -> (f32, f32) {
        let g = self.env.goal(0);
        (g[0], g[1])
    }

    /// Every environment's current goal (x, y), m, as an `(n, 2)` array: with a
    /// `BestReachable` goal, the aim point of the site each episode chose at its start.
    #[getter]
    fn goals<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        let n = self.env.num_envs();
        let flat: Vec<f32> = (0..n).flat_map(|i| self.env.goal(i)).collect();
        PyArray1::from_vec(py, flat)
            .reshape([n, 2])
            .expect("n × 2 goals")
    }

    /// Every environment's landing site (a dict of `touchdown` (x, y), `course` (unit x, y),
    /// `length_m`, `field`, `kind`, `quality`, and with `BestReachable` `reachable` and
    /// `margin_m`: whether the chosen site could be reached from the start, and the height to
    /// spare), or None where the goal has no strip.
    #[getter]
    fn sites<'py>(&self, py: Python<'py>) -> PyResult<Vec<Option<Bound<'py, PyDict>>>> {
        (0..self.env.num_envs())
            .map(|i| {
                let Some(site) = self.env.site(i) else {
                    return Ok(None);
                };
                let d = PyDict::new(py);
                d.set_item("touchdown", (site.touchdown[0], site.touchdown[1]))?;
                d.set_item("course", (site.course[0], site.course[1]))?;
                d.set_item("length_m", site.length_m)?;
                d.set_item("field", site.field)?;
                d.set_item("kind", format!("{:?}", site.kind))?;
                d.set_item("quality", site.quality)?;
                if let Some(f) = self.env.feasibility(i) {
                    d.set_item("reachable", f.goal_reachable)?;
                    d.set_item("margin_m", f.margin_m)?;
                }
                Ok(Some(d))
            })
            .collect()
    }

    /// Side of the map, m.
    #[getter]
    fn extent(&self) -> f32 {
        self.env.extent()
    }

    /// Camera frame shape (height, width, 3), or None.
    #[getter]
    fn image_shape(&self) -> Option<(usize, usize, usize)> {
        self.env
            .image_size()
            .map(|(w, h)| (h as usize, w as usize, 3))
    }

    /// The names of the observation entries, in order (of this environment's version).
    #[getter]
    fn obs_layout(&self) -> Vec<String> {
        self.env.obs_layout()
    }

    /// Lower and upper bounds of the observation entries.
    #[getter]
    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        self.env.obs_bounds()
    }

    /// Gymnasium's name of the auto-reset mode.
    #[getter]
    fn autoreset_mode(&self) -> &'static str {
        match self.env.options().autoreset {
            AutoReset::NextStep => "NextStep",
            AutoReset::SameStep => "SameStep",
            AutoReset::Disabled => "Disabled",
        }
    }

    /// Starts new episodes (all environments, or those of `mask`); `seed` is an int
    /// (environment i gets seed + i) or one int per environment; `starts` is an
    /// `(num_envs, 4)` float32 array of (x, y, z, θ). Returns `(obs, info)`.
    #[pyo3(signature = (seed=None, starts=None, mask=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
        starts: Option<PyReadonlyArray2<'py, f32>>,
        mask: Option<Vec<bool>>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let seeds: Option<Vec<Option<u64>>> = match seed {
            None => None,
            Some(s) if s.is_none() => None,
            Some(s) => Some(match s.extract::<u64>() {
                Ok(v) => vec![Some(v)],
                Err(_) => s.extract::<Vec<Option<u64>>>().map_err(|_| {
                    PyTypeError::new_err(
                        "seed must be a non-negative int or a list of them (None: keep the stream)",
                    )
                })?,
            }),
        };
        let starts: Option<Vec<[f32; 4]>> = match &starts {
            None => None,
            Some(a) => {
                let v = a.as_array();
                if v.ncols() != 4 {
                    return Err(PyValueError::new_err(format!(
                        "starts must have 4 columns (x, y, z, theta), got shape {:?}",
                        v.shape()
                    )));
                }
                Some(
                    v.rows()
                        .into_iter()
                        .map(|r| [r[0], r[1], r[2], r[3]])
                        .collect(),
                )
            }
        };
        // SAFETY: see `slices`.
        let bufs = unsafe { slices(py, &self.arrays) };
        self.env
            .reset(seeds.as_deref(), starts.as_deref(), mask.as_deref(), bufs)
            .map_err(value_error)?;
        let obs = self.observation(py)?;
        PyTuple::new(py, [obs, PyDict::new(py).into_any()])
    }

    /// One step of every environment: `actions` is a float32 array of `num_envs` banks (rad).
    /// Returns `(obs, rewards, terminations, truncations, info)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let n = self.env.num_envs();
        read_actions(actions, n, &mut self.actions)?;
        self.do_step(py)?;
        let obs = self.observation(py)?;
        let copy = |a: Bound<'py, PyAny>| a.call_method0("copy");
        let reward = copy(self.arrays.reward.bind(py).clone().into_any())?;
        let term = copy(self.arrays.terminated.bind(py).clone().into_any())?;
        let trunc = copy(self.arrays.truncated.bind(py).clone().into_any())?;
        let info = self.step_info(py)?;
        PyTuple::new(py, [obs, reward, term, trunc, info.into_any()])
    }

    /// One step of a single environment (`num_envs == 1`): returns `(obs, reward, terminated,
    /// truncated, info)` with scalars and a plain info dict (outcome, success,
    /// distance_to_goal, episode_steps when the episode ended).
    fn step_single<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        read_actions(action, 1, &mut self.actions)?;
        self.do_step(py)?;
        let obs = self.observation(py)?;
        let obs = match &self.arrays.image {
            None => obs.get_item(0)?,
            Some(_) => {
                let d = PyDict::new(py);
                d.set_item("state", obs.get_item("state")?.get_item(0)?)?;
                d.set_item("image", obs.get_item("image")?.get_item(0)?)?;
                d.into_any()
            }
        };
        // SAFETY: see `slices`.
        let Buffers {
            reward,
            terminated,
            truncated,
            ..
        } = unsafe { slices(py, &self.arrays) };
        let info = PyDict::new(py);
        if let Some(e) = self.env.ends().first() {
            info.set_item("outcome", e.outcome.label())?;
            info.set_item("success", e.success)?;
            info.set_item("distance_to_goal", e.distance_to_goal as f64)?;
            info.set_item("episode_steps", e.steps as i64)?;
        }
        (obs, reward[0], terminated[0], truncated[0], info).into_pyobject(py)
    }

    /// Steps the environments `steps` times from Rust with the fixed `actions`, with no
    /// Python in between: the native speed of the same world, for benchmarks. Returns the
    /// seconds taken.
    fn run_native(
        &mut self,
        py: Python<'_>,
        actions: &Bound<'_, PyAny>,
        steps: usize,
    ) -> PyResult<f64> {
        let n = self.env.num_envs();
        read_actions(actions, n, &mut self.actions)?;
        let t = std::time::Instant::now();
        for _ in 0..steps {
            self.do_step(py)?;
        }
        Ok(t.elapsed().as_secs_f64())
    }
}

/// The extension module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Core>()?;
    m.add("OBS_DIM", OBS_DIM)?;
    m.add("OBS_LAYOUT", OBS_LAYOUT.to_vec())?;
    m.add("DEFAULT_SCENARIO", DEFAULT_SCENARIO)?;
    Ok(())
}
