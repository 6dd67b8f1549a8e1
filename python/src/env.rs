//! One environment (`quadgain._core.Env`): reset and step as SPEC 1 defines them, the
//! observation, state and action as NumPy `float64` arrays.

use numpy::{Ix1, PyArray1};
use pyo3::prelude::*;
use quadgain_mdp::{ACT_DIM, QuadEnv};

use crate::arrays::input;
use crate::config::setting;

/// A quadrotor flying one task: `reset(seed)`, then `step(action)` until it ends.
#[pyclass(module = "quadgain._core", name = "Env")]
pub(crate) struct Env {
    env: QuadEnv,
}

#[pymethods]
impl Env {
    /// `config_json`: the `[env]` table as JSON; `goal`: the unit step's goal (m) instead of
    /// the paper's (1, 1), with `task = "paper"` only.
    #[new]
    #[pyo3(signature = (config_json, goal=None))]
    fn new(config_json: &str, goal: Option<(f64, f64)>) -> PyResult<Self> {
        let s = setting(config_json, goal)?;
        Ok(Self {
            env: QuadEnv::with_setup(s.plant, s.task, s.setup),
        })
    }

    /// Starts an episode (the seed draws the realistic plant's noise and gusts and the "mix"
    /// task); returns the first observation `[e_x, e_vx, e_θ, e_ω, e_y, e_vy]`.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.env.reset(seed))
    }

    /// One control step with `action` (6 reals, clipped to [-1, 1]): `(observation, reward,
    /// terminated, truncated, outcome)`, the outcome `none`, `success`, `deviation` or
    /// `timeout`. `action` is a `float64` array of 6; a NaN in it counts as 0 (that gain's
    /// baseline value, SPEC 1.3's map).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, f64, bool, bool, &'static str)> {
        let action = input::<f64, Ix1>("action", action, &[Some(ACT_DIM)])?;
        let a: [f64; ACT_DIM] = action
            .as_slice()?
            .try_into()
            .expect("the shape was checked: ACT_DIM values");
        let r = self.env.step(&a);
        Ok((
            PyArray1::from_slice(py, &r.observation),
            r.reward,
            r.terminated,
            r.truncated,
            r.outcome.as_str(),
        ))
    }

    /// The true state `[p_x, p_y, θ, v_x, v_y, ω]` (m, rad, m/s, rad/s).
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.env.state().to_array())
    }

    /// Time since the reset, s.
    #[getter]
    fn time_s(&self) -> f64 {
        self.env.time_s()
    }

    /// Steps since the reset.
    #[getter]
    fn steps(&self) -> u32 {
        self.env.steps()
    }
}
