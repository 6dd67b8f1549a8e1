//! `quadgain._core.evaluate_*`: a controller scored as `quadgain-eval --json` scores it (the
//! paper's three trajectories against the baseline, and the safety envelope), returned as
//! that JSON text, so Python's dict has the same shape and the same numbers.

use std::path::PathBuf;

use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use quadgain_evaluation::job::score;
use quadgain_evaluation::{Controller, ControllerChoice};
use quadgain_mdp::gains::Gains;
use quadgain_mdp::{ACT_DIM, GainRanges, OBS_DIM};
use quadgain_protocol::checkpoint::Checkpoint;
use quadgain_protocol::layout::N_PARAMS;

use crate::config::setting;

/// The report of `choice` on the plant of `config_json`, as JSON.
fn report_json(choice: &ControllerChoice, config_json: &str) -> PyResult<String> {
    let plant = setting(config_json, None)?.plant;
    let mut ctrl = choice.build();
    let report = score(ctrl.as_mut(), choice.label(), &plant, false);
    serde_json::to_string(&report)
        .map_err(|e| PyValueError::new_err(format!("the report does not serialise: {e}")))
}

/// The baseline static gains (SPEC 1.3, `a = 0`).
#[pyfunction]
pub(crate) fn evaluate_baseline(config_json: &str) -> PyResult<String> {
    report_json(&ControllerChoice::Baseline, config_json)
}

/// Six static gains `[Kpx, KpVx, Kpθ, Kpω, Kpy, KpVy]`, each within SPEC 1.3's range.
#[pyfunction]
pub(crate) fn evaluate_gains(gains: [f64; 6], config_json: &str) -> PyResult<String> {
    let g = Gains::try_new(gains, &GainRanges::SPEC)
        .map_err(|e| PyValueError::new_err(format!("controller: {e}")))?;
    report_json(&ControllerChoice::Static(g), config_json)
}

/// The policy of a checkpoint file (verified on load).
#[pyfunction]
pub(crate) fn evaluate_checkpoint(path: PathBuf, config_json: &str) -> PyResult<String> {
    report_json(&ControllerChoice::Policy(load(&path)?.params), config_json)
}

/// The checkpoint at `path`, verified, its parameters checked against this build's layout.
pub(crate) fn load(path: &std::path::Path) -> PyResult<Checkpoint> {
    let ckpt = Checkpoint::load(path).map_err(|e| PyValueError::new_err(format!("{e}")))?;
    if ckpt.params.len() != N_PARAMS {
        return Err(PyValueError::new_err(format!(
            "{}: holds {} parameters, this build's layout has {N_PARAMS}",
            path.display(),
            ckpt.params.len()
        )));
    }
    Ok(ckpt)
}

/// A Python callable `obs -> action` (NumPy `float64` arrays of 6) as a controller; the
/// action is clipped to [-1, 1] and mapped to gains (SPEC 1.3). The first error the callable
/// raises (or a wrong action) is kept and raised after the flight; until then the baseline's
/// gains fly.
struct Callable<'py> {
    f: Bound<'py, PyAny>,
    error: Option<PyErr>,
}

impl Callable<'_> {
    fn action(&self, observation: &[f64; OBS_DIM]) -> PyResult<[f64; ACT_DIM]> {
        let obs = PyArray1::from_slice(self.f.py(), observation);
        let out = self.f.call1((obs,))?;
        let a: PyReadonlyArray1<'_, f64> = out.extract().map_err(|_| {
            PyValueError::new_err("controller: the callable must return 6 float64 values")
        })?;
        let a = a.as_slice()?;
        a.try_into().map_err(|_| {
            PyValueError::new_err(format!(
                "controller: the callable returned {} values, expected {ACT_DIM}",
                a.len()
            ))
        })
    }
}

impl Controller for Callable<'_> {
    fn gains(&mut self, observation: &[f64; OBS_DIM]) -> Gains {
        if self.error.is_none() {
            match self.action(observation) {
                Ok(a) => return Gains::from_action(&a),
                Err(e) => self.error = Some(e),
            }
        }
        Gains::from_action(&[0.0; ACT_DIM])
    }
}

/// A callable `obs -> action` (Python wraps the user's to return a `float64` array of 6),
/// labelled `label` in the report.
#[pyfunction]
pub(crate) fn evaluate_callable(
    f: &Bound<'_, PyAny>,
    label: &str,
    config_json: &str,
) -> PyResult<String> {
    let plant = setting(config_json, None)?.plant;
    let mut ctrl = Callable {
        f: f.clone(),
        error: None,
    };
    let report = score(&mut ctrl, label, &plant, false);
    if let Some(e) = ctrl.error {
        return Err(e);
    }
    serde_json::to_string(&report)
        .map_err(|e| PyValueError::new_err(format!("the report does not serialise: {e}")))
}
