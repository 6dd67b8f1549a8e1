//! `num_envs` environments stepped in one call (`quadgain._core.VecEnv`), with Stable-
//! Baselines3's same-step auto-reset, reading actions from and writing results into NumPy
//! arrays the caller owns: no Python loop over the environments, no allocation per step.

use numpy::{Ix1, Ix2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use quadgain_mdp::vec_env::{VecEnv as RustVecEnv, VecStep};
use quadgain_mdp::{ACT_DIM, OBS_DIM};

use crate::arrays::{input, output};
use crate::config::setting;

/// A batch of environments of one configuration.
#[pyclass(module = "quadgain._core", name = "VecEnv")]
pub(crate) struct VecEnv {
    envs: RustVecEnv,
    out: VecStep,
    /// The last call's actions (`num_envs × 6`), copied in while Python's arrays are borrowed
    /// under the GIL, so the step itself runs with the GIL released on memory no Python
    /// thread can change.
    actions: Vec<f64>,
    /// The last reset's seeds, copied in likewise.
    seeds: Vec<u64>,
}

#[pymethods]
impl VecEnv {
    /// `num_envs` (1..=65536) environments of the `[env]` table `config_json`, made with the
    /// GIL released.
    #[new]
    #[pyo3(signature = (num_envs, config_json))]
    fn new(py: Python<'_>, num_envs: i64, config_json: &str) -> PyResult<Self> {
        let n = usize::try_from(num_envs)
            .ok()
            .filter(|n| (1..=65_536).contains(n))
            .ok_or_else(|| {
                PyValueError::new_err(format!("num_envs: {num_envs} is out of range: 1..=65536"))
            })?;
        let s = setting(config_json, None)?;
        let envs = py.detach(|| RustVecEnv::with_setup(n, s.plant, s.task, s.setup));
        Ok(Self {
            envs,
            out: VecStep::new(n),
            actions: vec![0.0; n * ACT_DIM],
            seeds: vec![0; n],
        })
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.out.n_envs()
    }

    /// Resets env `i` with `seeds[i]` (`uint64`, its later auto-resets go on from there in
    /// steps of `num_envs`) and writes the first observations into `obs` (`num_envs × 6`
    /// `float64`, C order). The GIL is released while the envs reset.
    fn reset(
        &mut self,
        py: Python<'_>,
        seeds: &Bound<'_, PyAny>,
        obs: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let n = self.out.n_envs();
        self.seeds
            .copy_from_slice(input::<u64, Ix1>("seeds", seeds, &[Some(n)])?.as_slice()?);
        let mut obs = output::<f64, Ix2>("obs", obs, &[Some(n), Some(OBS_DIM)])?;
        let (envs, seeds, first) = (&mut self.envs, &self.seeds, &mut self.out.obs);
        py.detach(|| envs.reset_each(seeds, first));
        obs.as_slice_mut()?.copy_from_slice(&self.out.obs);
        Ok(())
    }

    /// Steps every env with its row of `actions` (`num_envs × 6`, clipped to [-1, 1]) and
    /// writes: `obs`, the next observations (a new episode's first where one ended);
    /// `final_obs`, the observations right after this step (before any reset); `reward`;
    /// `terminated`; `truncated`; `outcome` (0 none, 1 success, 2 deviation, 3 timeout).
    /// Every array is C-ordered, `float64` but `terminated` and `truncated` (`bool`) and
    /// `outcome` (`uint8`), each output an array of its own. The GIL is released while the
    /// envs step.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        py: Python<'_>,
        actions: &Bound<'_, PyAny>,
        obs: &Bound<'_, PyAny>,
        final_obs: &Bound<'_, PyAny>,
        reward: &Bound<'_, PyAny>,
        terminated: &Bound<'_, PyAny>,
        truncated: &Bound<'_, PyAny>,
        outcome: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let n = self.out.n_envs();
        let rows = [Some(n), Some(OBS_DIM)];
        // Every argument is checked and borrowed before anything is written: one that is
        // refused leaves the envs and the other arrays as they were.
        let a = input::<f64, Ix2>("actions", actions, &[Some(n), Some(ACT_DIM)])?;
        let mut obs = output::<f64, Ix2>("obs", obs, &rows)?;
        let mut final_obs = output::<f64, Ix2>("final_obs", final_obs, &rows)?;
        let mut reward = output::<f64, Ix1>("reward", reward, &[Some(n)])?;
        let mut terminated = output::<bool, Ix1>("terminated", terminated, &[Some(n)])?;
        let mut truncated = output::<bool, Ix1>("truncated", truncated, &[Some(n)])?;
        let mut outcome = output::<u8, Ix1>("outcome", outcome, &[Some(n)])?;
        self.actions.copy_from_slice(a.as_slice()?);
        let (envs, actions, out) = (&mut self.envs, &self.actions, &mut self.out);
        py.detach(|| envs.step(actions, out));
        obs.as_slice_mut()?.copy_from_slice(&self.out.obs);
        final_obs
            .as_slice_mut()?
            .copy_from_slice(&self.out.terminal_obs);
        reward.as_slice_mut()?.copy_from_slice(&self.out.reward);
        terminated
            .as_slice_mut()?
            .copy_from_slice(&self.out.terminated);
        truncated
            .as_slice_mut()?
            .copy_from_slice(&self.out.truncated);
        for (o, x) in outcome.as_slice_mut()?.iter_mut().zip(&self.out.outcome) {
            *o = x.code();
        }
        Ok(())
    }
}
