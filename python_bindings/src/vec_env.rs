//! `RawVecEnv`: the Rust [`VecEnv`] behind Python's gymnasium environments. Its output
//! buffers (observations, rewards, flags, final observations, reward terms) are exposed to
//! numpy as read-only arrays viewing the Rust memory, without copying; they are overwritten
//! by the next `reset` or `step`.

use crate::errors::{catch_panic, rl_error, runtime_error, value_error};
use crate::names::PlannerSpec;
use crate::render::render_episode;
use crate::state::state_to_dict;
use crate::suite::PySuite;
use gapsim_env::render::RenderOptions;
use gapsim_env::rl::{EnvConfig, EpisodeStats, RlError, StepView, VecEnv, VectorEnv};
use gapsim_env::rl::{REWARD_TERMS, REWARD_TERM_NAMES};
use numpy::ndarray::{ArrayView1, ArrayView2};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use numpy::{PyUntypedArrayMethods, ToPyArray};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::sync::{Mutex, MutexGuard, OnceLock};

/// Addresses of the env's output buffers (stable: the env allocates them once).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Buffers {
    obs: usize,
    final_obs: usize,
    reward: usize,
    terminated: usize,
    truncated: usize,
    terms: usize,
}

impl Buffers {
    fn of(view: &StepView<'_>) -> Self {
        Self {
            obs: view.obs.as_ptr() as usize,
            final_obs: view.final_obs.as_ptr() as usize,
            reward: view.reward.as_ptr() as usize,
            terminated: view.terminated.as_ptr() as usize,
            truncated: view.truncated.as_ptr() as usize,
            terms: 0,
        }
    }
}

/// The vectorized tracking environment (one `VecEnv`; see `docs/rl-env.md`).
#[pyclass(name = "RawVecEnv", module = "gapsim._gapsim", frozen)]
pub struct PyVecEnv {
    env: Mutex<VecEnv>,
    num_envs: usize,
    obs_size: usize,
    planner: String,
    config_json: String,
    buffers: OnceLock<Buffers>,
}

impl PyVecEnv {
    fn lock(&self) -> PyResult<MutexGuard<'_, VecEnv>> {
        self.env
            .lock()
            .map_err(|_| runtime_error("the environment is unusable after an internal error"))
    }

    fn check_env_index(&self, env: usize) -> PyResult<()> {
        if env < self.num_envs {
            Ok(())
        } else {
            Err(value_error(format!(
                "env index {env} out of range ({} envs)",
                self.num_envs
            )))
        }
    }

    /// Runs `f` on the env without the Python lock, records the buffers' addresses (failing
    /// if they moved, which the env never does) and returns the finished episodes.
    fn run<'py, F>(&self, py: Python<'py>, what: &str, f: F) -> PyResult<Bound<'py, PyList>>
    where
        F: FnOnce(&mut VecEnv) -> Result<StepView<'_>, RlError> + Send,
    {
        let (buffers, finished) = py.detach(|| {
            catch_panic(what, || {
                let mut env = self.lock()?;
                let (mut buffers, finished) = {
                    let view = f(&mut env).map_err(rl_error)?;
                    (Buffers::of(&view), view.finished.to_vec())
                };
                buffers.terms = env.reward_terms().map_or(0, |t| t.as_ptr() as usize);
                let named: Vec<(EpisodeStats, String)> = finished
                    .into_iter()
                    .map(|s| {
                        let name = env.scenarios()[s.scenario].name.clone();
                        (s, name)
                    })
                    .collect();
                Ok((buffers, named))
            })
        })?;
        let known = *self.buffers.get_or_init(|| buffers);
        if known != buffers {
            return Err(runtime_error(
                "internal error (please report): the env's output buffers moved",
            ));
        }
        let list = PyList::empty(py);
        for (s, name) in &finished {
            list.append(stats_to_dict(py, s, name)?)?;
        }
        Ok(list)
    }
}

/// A finished episode's statistics as a dict.
fn stats_to_dict<'py>(
    py: Python<'py>,
    s: &EpisodeStats,
    scenario_name: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("env", s.env)?;
    d.set_item("scenario", s.scenario)?;
    d.set_item("scenario_name", scenario_name)?;
    d.set_item("return", s.episode_return)?;
    d.set_item("length", s.length)?;
    d.set_item("reason", s.reason.name())?;
    d.set_item("terminated", s.reason.is_termination())?;
    d.set_item("error", s.error.as_deref())?;
    d.set_item("cls", s.cls)?;
    let terms = PyDict::new(py);
    for (name, v) in REWARD_TERM_NAMES.iter().zip(s.terms) {
        terms.set_item(*name, v)?;
    }
    d.set_item("terms", terms)?;
    Ok(d)
}

/// A read-only numpy view of `len` values at `addr`, kept alive by `owner`.
///
/// # Safety
/// `addr` must point to `shape` initialised values of `T` that live as long as `owner`.
unsafe fn view<'py, T: numpy::Element>(
    owner: &Bound<'py, PyVecEnv>,
    addr: usize,
    shape: (usize, usize),
) -> PyResult<Bound<'py, PyAny>> {
    let a = unsafe { ArrayView2::<T>::from_shape_ptr(shape, addr as *const T) };
    let arr = unsafe { PyArray2::borrow_from_array(&a, owner.clone().into_any()) };
    let kwargs = PyDict::new(owner.py());
    kwargs.set_item("write", false)?;
    arr.call_method("setflags", (), Some(&kwargs))?;
    Ok(arr.into_any())
}

/// Like [`view`] for a one-dimensional array.
///
/// # Safety
/// As for [`view`].
unsafe fn view1<'py, T: numpy::Element>(
    owner: &Bound<'py, PyVecEnv>,
    addr: usize,
    len: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let a = unsafe { ArrayView1::<T>::from_shape_ptr(len, addr as *const T) };
    let arr = unsafe { PyArray1::borrow_from_array(&a, owner.clone().into_any()) };
    let kwargs = PyDict::new(owner.py());
    kwargs.set_item("write", false)?;
    arr.call_method("setflags", (), Some(&kwargs))?;
    Ok(arr.into_any())
}

#[pymethods]
impl PyVecEnv {
    /// `num_envs` envs over `suite` with the frozen `planner` (`log-replay`, `idm`,
    /// `pdm-closed`), configured by `config_json` (an `EnvConfig` as JSON; missing fields
    /// take their defaults, unknown ones are a `ValueError`).
    #[new]
    #[pyo3(signature = (suite, planner = "log-replay", num_envs = 1, config_json = None))]
    fn new(
        py: Python<'_>,
        suite: &PySuite,
        planner: &str,
        num_envs: usize,
        config_json: Option<&str>,
    ) -> PyResult<Self> {
        let spec = PlannerSpec::parse(planner)?;
        let config: EnvConfig = match config_json {
            Some(j) => {
                serde_json::from_str(j).map_err(|e| value_error(format!("env config: {e}")))?
            }
            None => EnvConfig::default(),
        };
        let scenarios = suite.scenarios.clone();
        let env = py.detach(|| {
            catch_panic("RawVecEnv", || {
                VecEnv::new(scenarios, spec.env_planner(), num_envs, config).map_err(rl_error)
            })
        })?;
        let config_json = serde_json::to_string(env.config()).map_err(runtime_error)?;
        Ok(Self {
            num_envs: env.num_envs(),
            obs_size: env.observation_size(),
            env: Mutex::new(env),
            planner: planner.to_owned(),
            config_json,
            buffers: OnceLock::new(),
        })
    }

    /// Number of envs.
    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Length of one observation row.
    #[getter]
    fn observation_size(&self) -> usize {
        self.obs_size
    }

    /// Length of one action row (acceleration, steering rate; normalised to [-1, 1]).
    #[getter]
    fn action_size(&self) -> usize {
        2
    }

    /// The planner's name.
    #[getter]
    fn planner(&self) -> &str {
        &self.planner
    }

    /// The whole configuration, defaults included, as JSON.
    #[getter]
    fn config_json(&self) -> &str {
        &self.config_json
    }

    /// gymnasium's name of the autoreset mode (`NextStep` or `SameStep`).
    #[getter]
    fn autoreset_mode(&self) -> PyResult<&'static str> {
        Ok(self.lock()?.autoreset_mode().name())
    }

    /// The exact observation layout (version + configuration).
    #[getter]
    fn observation_layout(&self) -> PyResult<String> {
        Ok(self.lock()?.observation_layout())
    }

    /// Names of the reward terms (columns of `reward_terms`).
    #[getter]
    fn reward_term_names(&self) -> Vec<&'static str> {
        REWARD_TERM_NAMES.to_vec()
    }

    /// Resets the envs of `mask` (all when None); with a seed, env i's generator restarts
    /// from (seed, i). Returns the episodes that ended (none).
    #[pyo3(signature = (seed = None, mask = None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<u64>,
        mask: Option<PyReadonlyArray1<'py, bool>>,
    ) -> PyResult<Bound<'py, PyList>> {
        let mask = match &mask {
            Some(m) => Some(
                m.as_slice()
                    .map_err(|_| value_error("reset_mask must be a contiguous bool array"))?,
            ),
            None => None,
        };
        self.run(py, "reset", |env| env.reset_envs(seed, mask))
    }

    /// One step with `actions` (`num_envs x 2` float32, C-contiguous, normalised to
    /// [-1, 1]). Returns the episodes that ended at this step, as dicts.
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyList>> {
        let shape = actions.shape().to_vec();
        if shape != [self.num_envs, 2] {
            return Err(value_error(format!(
                "actions: expected shape ({}, 2), got {shape:?}",
                self.num_envs
            )));
        }
        let a = actions
            .as_slice()
            .map_err(|_| value_error("actions must be a C-contiguous float32 array"))?;
        self.run(py, "step", |env| env.step(a))
    }

    /// The output buffers as read-only numpy views of the Rust memory (no copy), valid
    /// after the first `reset` and overwritten by every `reset` and `step`: a dict of `obs`
    /// (N x D float32), `final_obs` (N x D), `reward` (N float32), `terminated`,
    /// `truncated` (N bool) and `reward_terms` (N x 8 float32).
    fn buffers<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyDict>> {
        let this = slf.get();
        let b = *this
            .buffers
            .get()
            .ok_or_else(|| runtime_error("buffers: call reset first"))?;
        let (n, d) = (this.num_envs, this.obs_size);
        let out = PyDict::new(slf.py());
        // SAFETY: the addresses are the env's output buffers of these lengths, allocated
        // once by `VecEnv::new`, owned by `slf`'s env, which each array keeps alive.
        unsafe {
            out.set_item("obs", view::<f32>(slf, b.obs, (n, d))?)?;
            out.set_item("final_obs", view::<f32>(slf, b.final_obs, (n, d))?)?;
            out.set_item("reward", view1::<f32>(slf, b.reward, n)?)?;
            out.set_item("terminated", view1::<bool>(slf, b.terminated, n)?)?;
            out.set_item("truncated", view1::<bool>(slf, b.truncated, n)?)?;
            if b.terms != 0 {
                out.set_item(
                    "reward_terms",
                    view::<f32>(slf, b.terms, (n, REWARD_TERMS))?,
                )?;
            }
        }
        Ok(out)
    }

    /// A top-down picture of env `env`'s current state: `height x width x 3` uint8 RGB.
    #[pyo3(signature = (env = 0, width = 400, height = 400, pixels_per_meter = 6.0))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        env: usize,
        width: u32,
        height: u32,
        pixels_per_meter: f64,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        self.check_env_index(env)?;
        if self.buffers.get().is_none() {
            return Err(runtime_error("render: call reset first"));
        }
        let options = RenderOptions {
            width,
            height,
            pixels_per_meter,
            ..RenderOptions::default()
        };
        let rgb = py.detach(|| {
            catch_panic("render", || {
                let e = self.lock()?;
                let scenario = &e.scenarios()[e.scenario_index(env)];
                let image =
                    render_episode(scenario, e.episode(env), &options).map_err(value_error)?;
                Ok(image.to_rgb())
            })
        })?;
        rgb.to_pyarray(py)
            .reshape([height as usize, width as usize, 3])
    }

    /// Index (in the suite) of the scenario env `env` is running.
    fn scenario_index(&self, env: usize) -> PyResult<usize> {
        self.check_env_index(env)?;
        Ok(self.lock()?.scenario_index(env))
    }

    /// Name of the scenario env `env` is running.
    fn scenario_name(&self, env: usize) -> PyResult<String> {
        self.check_env_index(env)?;
        let e = self.lock()?;
        Ok(e.scenarios()[e.scenario_index(env)].name.clone())
    }

    /// The current iteration of env `env`'s episode.
    fn iteration(&self, env: usize) -> PyResult<usize> {
        self.check_env_index(env)?;
        Ok(self.lock()?.episode(env).iteration())
    }

    /// Env `env`'s current ego state (a dict of `STATE_FIELDS`).
    fn ego_state<'py>(&self, py: Python<'py>, env: usize) -> PyResult<Bound<'py, PyDict>> {
        self.check_env_index(env)?;
        let ego = *self.lock()?.episode(env).ego();
        state_to_dict(py, &ego)
    }

    fn __repr__(&self) -> String {
        format!(
            "RawVecEnv(num_envs={}, planner={:?}, observation_size={})",
            self.num_envs, self.planner, self.obs_size
        )
    }
}
