//! `num_envs` environments stepped in one call (`quadgain._core.VecEnv`), with Stable-
//! Baselines3's same-step auto-reset, reading actions from and writing results into NumPy
//! arrays the caller owns: no Python loop over the environments, no allocation per step.

use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArray1, PyReadwriteArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use quadgain_mdp::vec_env::{VecEnv as RustVecEnv, VecStep};
use quadgain_mdp::{ACT_DIM, OBS_DIM};

use crate::config::setting;

/// A batch of environments of one configuration.
#[pyclass(module = "quadgain._core", name = "VecEnv")]
pub(crate) struct VecEnv {
    envs: RustVecEnv,
    out: VecStep,
}

/// `name`'s array as a slice of `len` values, or an error naming it.
fn exact<'a, T>(
    name: &str,
    data: Result<&'a mut [T], numpy::NotContiguousError>,
    len: usize,
) -> PyResult<&'a mut [T]> {
    let s = data.map_err(|_| PyValueError::new_err(format!("{name}: not a contiguous array")))?;
    if s.len() != len {
        return Err(PyValueError::new_err(format!(
            "{name}: {} values, expected {len}",
            s.len()
        )));
    }
    Ok(s)
}

#[pymethods]
impl VecEnv {
    /// `num_envs` (1..=65536) environments of the `[env]` table `config_json`.
    #[new]
    #[pyo3(signature = (num_envs, config_json))]
    fn new(num_envs: usize, config_json: &str) -> PyResult<Self> {
        if !(1..=65_536).contains(&num_envs) {
            return Err(PyValueError::new_err(format!(
                "num_envs: {num_envs} is out of range: 1..=65536"
            )));
        }
        let s = setting(config_json, None)?;
        Ok(Self {
            envs: RustVecEnv::with_setup(num_envs, s.plant, s.task, s.setup),
            out: VecStep::new(num_envs),
        })
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.out.n_envs()
    }

    /// Resets env `i` with `seeds[i]` (its later auto-resets go on from there in steps of
    /// `num_envs`) and writes the first observations into `obs` (`num_envs × 6`).
    fn reset(
        &mut self,
        seeds: PyReadonlyArray1<'_, u64>,
        mut obs: PyReadwriteArray2<'_, f64>,
    ) -> PyResult<()> {
        let n = self.out.n_envs();
        let seeds = seeds.as_slice()?;
        if seeds.len() != n {
            return Err(PyValueError::new_err(format!(
                "seeds: {} values, expected {n}",
                seeds.len()
            )));
        }
        let obs = exact("obs", obs.as_slice_mut(), n * OBS_DIM)?;
        self.envs.reset_each(seeds, obs);
        Ok(())
    }

    /// Steps every env with its row of `actions` (`num_envs × 6`, clipped to [-1, 1]) and
    /// writes: `obs`, the next observations (a new episode's first where one ended);
    /// `final_obs`, the observations right after this step (before any reset); `reward`;
    /// `terminated`; `truncated`; `outcome` (0 none, 1 success, 2 deviation, 3 timeout).
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        actions: PyReadonlyArray2<'_, f64>,
        mut obs: PyReadwriteArray2<'_, f64>,
        mut final_obs: PyReadwriteArray2<'_, f64>,
        mut reward: PyReadwriteArray1<'_, f64>,
        mut terminated: PyReadwriteArray1<'_, bool>,
        mut truncated: PyReadwriteArray1<'_, bool>,
        mut outcome: PyReadwriteArray1<'_, u8>,
    ) -> PyResult<()> {
        let n = self.out.n_envs();
        let a = actions.as_slice()?;
        if a.len() != n * ACT_DIM {
            return Err(PyValueError::new_err(format!(
                "actions: {} values, expected {n} × {ACT_DIM}",
                a.len()
            )));
        }
        let obs = exact("obs", obs.as_slice_mut(), n * OBS_DIM)?;
        let final_obs = exact("final_obs", final_obs.as_slice_mut(), n * OBS_DIM)?;
        let reward = exact("reward", reward.as_slice_mut(), n)?;
        let terminated = exact("terminated", terminated.as_slice_mut(), n)?;
        let truncated = exact("truncated", truncated.as_slice_mut(), n)?;
        let outcome = exact("outcome", outcome.as_slice_mut(), n)?;
        self.envs.step(a, &mut self.out);
        obs.copy_from_slice(&self.out.obs);
        final_obs.copy_from_slice(&self.out.terminal_obs);
        reward.copy_from_slice(&self.out.reward);
        terminated.copy_from_slice(&self.out.terminated);
        truncated.copy_from_slice(&self.out.truncated);
        for (o, x) in outcome.iter_mut().zip(&self.out.outcome) {
            *o = x.code();
        }
        Ok(())
    }
}
