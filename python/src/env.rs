//! The simulator cores behind `wdrq.Env` and `wdrq.VectorEnv`: `wdrq eval`'s episodes, one
//! step per call.
//!
//! Episode `k` of seed `s` draws its scene, start and every noise sample from
//! `episode_rng(s, k)`, exactly as the evaluator does, so a policy run greedily through
//! `reset(seed=s)` and `k` further resets meets the evaluator's episodes `0..=k` of seed `s`.

use numpy::{PyArray1, PyReadonlyArray1};
use policy_core::network::INPUTS;
use policy_core::scene::Region;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use trainer::env::{episode_rng, Env, SimRng};

use crate::arrays::rows_out;
use crate::cli::json_to_py;
use crate::errors::{to_py, wdrq_error};
use crate::settings::Simulation;

/// One running episode: its environment, its random stream and its index.
#[derive(Debug, Clone)]
struct Episode {
    env: Env,
    rng: SimRng,
    index: u64,
}

/// What one step did.
#[derive(Debug, Clone, Copy)]
struct Stepped {
    state: [f32; INPUTS],
    reward: f32,
    terminated: bool,
    truncated: bool,
}

impl Episode {
    /// Episode `index` of `seed`, sampled as the evaluator samples it.
    fn start(sim: &Simulation, template: &Env, seed: u64, index: u64) -> PyResult<Self> {
        let mut rng = episode_rng(seed, index);
        let (scene, start) = sim.generator.sample(&mut rng, sim.lambda).map_err(to_py)?;
        let mut env = template.clone();
        env.reset(scene, start).map_err(to_py)?;
        Ok(Self { env, rng, index })
    }

    /// One step with `action` and the next noise draw of this episode.
    fn step(&mut self, sim: &Simulation, action: i64) -> PyResult<Stepped> {
        let action = usize::try_from(action)
            .ok()
            .filter(|&a| a < policy_core::actions::ACTION_COUNT)
            .ok_or_else(|| {
                wdrq_error(format!(
                    "action {action}: must be 0..{} (8 is the null action)",
                    policy_core::actions::ACTION_COUNT
                ))
            })?;
        if self.env.is_done() {
            return Err(wdrq_error(
                "step after the episode ended (terminated or truncated): call reset()",
            ));
        }
        let w = sim.noise.sample(&mut self.rng);
        let t = self.env.step(action, w).map_err(to_py)?;
        Ok(Stepped {
            state: t.next_state,
            reward: t.reward,
            terminated: t.terminal,
            truncated: t.done && !t.terminal,
        })
    }

    /// The per-step `info` dict: region, position, step count and episode index.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let info = PyDict::new(py);
        info.set_item("region", region_name(self.env.region()))?;
        let p = self.env.position();
        info.set_item("position", (p.x, p.y))?;
        info.set_item("steps", self.env.steps())?;
        info.set_item("episode_index", self.index)?;
        Ok(info)
    }
}

/// The name Python sees for a region.
fn region_name(r: Region) -> &'static str {
    match r {
        Region::Goal => "goal",
        Region::Collision => "collision",
        Region::Free => "free",
    }
}

/// Where episodes come from: the simulation, and the seed and index of the next episode.
struct EpisodeSource {
    sim: Simulation,
    template: Env,
    seed: Option<u64>,
    next_index: u64,
}

impl EpisodeSource {
    fn new(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let sim = Simulation::from_kwargs(kwargs, &[])?;
        let template = sim.template()?;
        Ok(Self {
            sim,
            template,
            seed: None,
            next_index: 0,
        })
    }

    /// A reset: with a seed, numbering starts again at episode 0 of it.
    fn reseed(&mut self, seed: Option<u64>) -> PyResult<()> {
        if let Some(s) = seed {
            self.seed = Some(s);
            self.next_index = 0;
        }
        match self.seed {
            Some(_) => Ok(()),
            None => Err(wdrq_error("the first reset needs a seed")),
        }
    }

    /// The next episode.
    fn next(&mut self) -> PyResult<Episode> {
        let seed = self.seed.ok_or_else(|| wdrq_error("step before reset"))?;
        let episode = Episode::start(&self.sim, &self.template, seed, self.next_index)?;
        self.next_index += 1;
        Ok(episode)
    }

    /// The map box `((x_lo, y_lo), (x_hi, y_hi))` every scene lies in.
    fn map_bounds(&self) -> ((f32, f32), (f32, f32)) {
        let b = self.sim.generator.header_scene().bounds;
        ((b.lo.x, b.lo.y), (b.hi.x, b.hi.y))
    }
}

/// One environment: `reset` and `step` as Gymnasium calls them (see `wdrq.Env`).
#[pyclass(module = "wdrq._wdrq")]
pub struct EnvCore {
    source: EpisodeSource,
    episode: Option<Episode>,
}

#[pymethods]
impl EnvCore {
    /// A simulator with `wdrq eval`'s settings, changed by the simulation keywords.
    #[new]
    #[pyo3(signature = (**kwargs))]
    fn new(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Ok(Self {
            source: EpisodeSource::new(kwargs)?,
            episode: None,
        })
    }

    /// Starts the next episode (episode 0 of `seed` when a seed is given) and returns
    /// `(state, info)`.
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        self.source.reseed(seed)?;
        let episode = self.source.next()?;
        let state = rows_out(py, episode.env.state().to_vec(), INPUTS, true)?;
        let info = episode.info(py)?;
        self.episode = Some(episode);
        Ok((state, info))
    }

    /// Applies `action` and returns `(state, reward, terminated, truncated, info)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: i64,
    ) -> PyResult<(Bound<'py, PyAny>, f64, bool, bool, Bound<'py, PyDict>)> {
        let episode = self
            .episode
            .as_mut()
            .ok_or_else(|| wdrq_error("step before reset"))?;
        let s = episode.step(&self.source.sim, action)?;
        let state = rows_out(py, s.state.to_vec(), INPUTS, true)?;
        Ok((
            state,
            f64::from(s.reward),
            s.terminated,
            s.truncated,
            episode.info(py)?,
        ))
    }

    /// The current episode's scene (bounds, goal, obstacles) as a dict.
    fn scene<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let episode = self
            .episode
            .as_ref()
            .ok_or_else(|| wdrq_error("no episode yet: call reset()"))?;
        json_to_py(
            py,
            &serde_json::to_value(episode.env.scene().to_spec()).map_err(to_py)?,
        )
    }

    /// The map box `((x_lo, y_lo), (x_hi, y_hi))` every scene of this simulator lies in.
    fn map_bounds(&self) -> ((f32, f32), (f32, f32)) {
        self.source.map_bounds()
    }

    /// The step limit of an episode.
    #[getter]
    fn max_steps(&self) -> usize {
        self.source.sim.max_steps
    }
}

/// `n` environments stepped in one call, each reset in the same step it ends.
#[pyclass(module = "wdrq._wdrq")]
pub struct VectorEnvCore {
    source: EpisodeSource,
    episodes: Vec<Episode>,
    n: usize,
}

/// Most environments one vector holds.
const MAX_ENVS: usize = 1 << 20;

#[pymethods]
impl VectorEnvCore {
    /// `num_envs` simulators with `wdrq eval`'s settings, changed by the simulation keywords.
    #[new]
    #[pyo3(signature = (num_envs, **kwargs))]
    fn new(num_envs: usize, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        if num_envs == 0 || num_envs > MAX_ENVS {
            return Err(wdrq_error(format!(
                "num_envs: need 1 to {MAX_ENVS}, got {num_envs}"
            )));
        }
        Ok(Self {
            source: EpisodeSource::new(kwargs)?,
            episodes: Vec::new(),
            n: num_envs,
        })
    }

    /// Starts episodes `0..n` of `seed` (or the next `n` episodes) and returns the `(n, 8)`
    /// states and the `(n,)` episode indices.
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        self.source.reseed(seed)?;
        self.episodes = (0..self.n)
            .map(|_| self.source.next())
            .collect::<PyResult<_>>()?;
        Ok((self.states(py)?, self.indices(py)))
    }

    /// Steps every environment with its action from an `(n,)` integer array. Returns the
    /// `(n, 8)` states (of the next episode where one ended), rewards, terminated and
    /// truncated flags, the `(n, 8)` final states of the episodes that ended (others repeat
    /// the state) and the `(n,)` episode indices after the step. Episodes that end are
    /// replaced by the next episode indices in environment order.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<(
        Bound<'py, PyAny>,
        Bound<'py, PyArray1<f32>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
    )> {
        if self.episodes.is_empty() {
            return Err(wdrq_error("step before reset"));
        }
        let actions = actions.as_slice().map_err(to_py)?;
        if actions.len() != self.n {
            return Err(wdrq_error(format!(
                "actions: expected {} actions, got {}",
                self.n,
                actions.len()
            )));
        }
        let mut rewards = Vec::with_capacity(self.n);
        let mut terminated = Vec::with_capacity(self.n);
        let mut truncated = Vec::with_capacity(self.n);
        let mut finals = Vec::with_capacity(self.n * INPUTS);
        for (e, &a) in actions.iter().enumerate() {
            let s = self.episodes[e].step(&self.source.sim, a)?;
            rewards.push(s.reward);
            terminated.push(s.terminated);
            truncated.push(s.truncated);
            finals.extend_from_slice(&s.state);
            if s.terminated || s.truncated {
                self.episodes[e] = self.source.next()?;
            }
        }
        Ok((
            self.states(py)?,
            PyArray1::from_vec(py, rewards),
            PyArray1::from_vec(py, terminated),
            PyArray1::from_vec(py, truncated),
            rows_out(py, finals, INPUTS, false)?,
            self.indices(py),
        ))
    }

    /// The number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.n
    }

    /// The map box `((x_lo, y_lo), (x_hi, y_hi))` every scene of this simulator lies in.
    fn map_bounds(&self) -> ((f32, f32), (f32, f32)) {
        self.source.map_bounds()
    }
}

impl VectorEnvCore {
    fn states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let flat: Vec<f32> = self.episodes.iter().flat_map(|e| e.env.state()).collect();
        rows_out(py, flat, INPUTS, false)
    }

    fn indices<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let idx: Vec<u64> = self.episodes.iter().map(|e| e.index).collect();
        PyArray1::from_vec(py, idx).into_any()
    }
}
