//! `quadgain._core.evaluate_*`: a controller scored as `quadgain-eval --json` scores it (the
//! paper's three trajectories against the baseline, and the safety envelope), returned as
//! that JSON text, so Python's dict has the same shape and the same numbers.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use numpy::{PyArray1, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use quadgain_evaluation::job::score;
use quadgain_evaluation::suite::{ControllerFactory, FlightOrder, SuiteSpec, run_suite_with};
use quadgain_evaluation::{Controller, ControllerChoice};
use quadgain_mdp::gains::Gains;
use quadgain_mdp::{ACT_DIM, GainRanges, OBS_DIM, QuadParams};
use quadgain_protocol::checkpoint::Checkpoint;

use crate::config::setting;

/// `doc` as JSON text.
fn json(doc: &impl serde::Serialize) -> PyResult<String> {
    serde_json::to_string(doc)
        .map_err(|e| PyValueError::new_err(format!("the report does not serialise: {e}")))
}

/// The suite of SPEC 5.4 (its default spec: trajectories × noise seeds, held-out steps, the
/// safety envelope × noise seeds) flown by the controllers `make` builds, labelled `label`,
/// on `plant`: one entry of `quadgain-eval --suite --json`'s `controllers`, as JSON. In
/// parallel, on rayon's threads with the GIL released; in order, on this thread with the GIL
/// held (a Python controller's flights one after another, and Ctrl-C seen at its next call).
fn suite_json(
    py: Python<'_>,
    label: &str,
    make: ControllerFactory<'_>,
    plant: &QuadParams,
    order: FlightOrder,
) -> PyResult<String> {
    let spec = SuiteSpec::default();
    let run = || run_suite_with(&spec, plant, label, make, order);
    let report = match order {
        FlightOrder::Parallel => py.detach(run),
        FlightOrder::InOrder => run(),
    }
    .map_err(|e| PyValueError::new_err(format!("suite: {e}")))?;
    json(&report)
}

/// The report of the controllers `make` builds, labelled `label`, on the plant of
/// `config_json` (the suite's with `suite`), as JSON: `quadgain-eval --json`'s, or an entry
/// of `quadgain-eval --suite --json`'s `controllers` (its flights in `order`).
fn report_json(
    py: Python<'_>,
    label: &str,
    make: ControllerFactory<'_>,
    config_json: &str,
    suite: bool,
    order: FlightOrder,
) -> PyResult<String> {
    let plant = setting(config_json, None)?.plant;
    if suite {
        return suite_json(py, label, make, &plant, order);
    }
    json(&score(make().as_mut(), label, &plant, false))
}

/// [`report_json`] of one of `quadgain-eval`'s controllers.
fn choice_json(
    py: Python<'_>,
    choice: &ControllerChoice,
    config_json: &str,
    suite: bool,
) -> PyResult<String> {
    let make = || choice.build();
    report_json(
        py,
        choice.label(),
        &make,
        config_json,
        suite,
        FlightOrder::Parallel,
    )
}

/// The baseline static gains (SPEC 1.3, `a = 0`).
#[pyfunction]
pub(crate) fn evaluate_baseline(
    py: Python<'_>,
    config_json: &str,
    suite: bool,
) -> PyResult<String> {
    choice_json(py, &ControllerChoice::Baseline, config_json, suite)
}

/// Six static gains `[Kpx, KpVx, Kpθ, Kpω, Kpy, KpVy]`, each within SPEC 1.3's range.
#[pyfunction]
pub(crate) fn evaluate_gains(
    py: Python<'_>,
    gains: [f64; 6],
    config_json: &str,
    suite: bool,
) -> PyResult<String> {
    let g = Gains::try_new(gains, &GainRanges::SPEC)
        .map_err(|e| PyValueError::new_err(format!("controller: {e}")))?;
    choice_json(py, &ControllerChoice::Static(g), config_json, suite)
}

/// The policy of a checkpoint file (verified on load).
#[pyfunction]
pub(crate) fn evaluate_checkpoint(
    py: Python<'_>,
    path: PathBuf,
    config_json: &str,
    suite: bool,
) -> PyResult<String> {
    let choice = ControllerChoice::Policy(load(&path)?.params);
    choice_json(py, &choice, config_json, suite)
}

/// The checkpoint at `path`, verified on load (magic, format, checksum, shapes against this
/// build's layout, finiteness), its error naming the file.
pub(crate) fn load(path: &std::path::Path) -> PyResult<Checkpoint> {
    Checkpoint::load(path).map_err(|e| PyValueError::new_err(format!("{e}")))
}

/// A callable `obs -> action` (Python wraps the user's to return a `float64` array of 6),
/// labelled `label` in the report (the suite's with `suite`), and `reset`, called with no
/// argument before each flight. The flights are flown one after another on this thread, so
/// a controller with state sees one flight at a time. The first error any call raises
/// (Ctrl-C's `KeyboardInterrupt` too) is raised after the evaluation.
#[pyfunction]
#[pyo3(signature = (f, label, config_json, suite, reset=None))]
pub(crate) fn evaluate_callable(
    py: Python<'_>,
    f: &Bound<'_, PyAny>,
    label: &str,
    config_json: &str,
    suite: bool,
    reset: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let first_error: Arc<Mutex<Option<PyErr>>> = Arc::default();
    let f: Py<PyAny> = f.clone().unbind();
    let reset: Option<Py<PyAny>> = reset.map(|r| r.clone().unbind());
    let make = || -> Box<dyn Controller> {
        Python::attach(|py| {
            Box::new(PyController {
                f: f.clone_ref(py),
                reset: reset.as_ref().map(|r| r.clone_ref(py)),
                first_error: Arc::clone(&first_error),
            })
        })
    };
    let text = report_json(py, label, &make, config_json, suite, FlightOrder::InOrder)?;
    match first_error.lock().map_or(None, |mut slot| slot.take()) {
        Some(e) => Err(e),
        None => Ok(text),
    }
}

/// A Python callable `obs -> action` (NumPy `float64` arrays of 6) as a controller; the
/// action is clipped to [-1, 1] and mapped to gains (SPEC 1.3, a NaN counting as 0), and
/// `reset` is called before each flight. The first error of any call (the callable's, a
/// wrong action, `reset`'s, or a signal's such as Ctrl-C's) goes to `first_error`; from then
/// on every flight flies the baseline's gains at once.
struct PyController {
    f: Py<PyAny>,
    reset: Option<Py<PyAny>>,
    first_error: Arc<Mutex<Option<PyErr>>>,
}

impl PyController {
    /// Whether an earlier call failed (a poisoned lock counts: a flight panicked).
    fn failed(&self) -> bool {
        self.first_error.lock().map_or(true, |e| e.is_some())
    }

    /// Keep `e` unless an earlier error is kept already.
    fn keep(&self, e: PyErr) {
        if let Ok(mut slot) = self.first_error.lock() {
            slot.get_or_insert(e);
        }
    }

    fn action(&self, observation: &[f64; OBS_DIM]) -> PyResult<[f64; ACT_DIM]> {
        Python::attach(|py| {
            // Signal handlers run here, between two decisions (on the main thread).
            py.check_signals()?;
            let obs = PyArray1::from_slice(py, observation);
            let out = self.f.bind(py).call1((obs,))?;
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
        })
    }
}

impl Controller for PyController {
    fn gains(&mut self, observation: &[f64; OBS_DIM]) -> Gains {
        if !self.failed() {
            match self.action(observation) {
                Ok(a) => return Gains::from_action(&a),
                Err(e) => self.keep(e),
            }
        }
        Gains::from_action(&[0.0; ACT_DIM])
    }

    fn reset(&mut self) {
        let Some(reset) = &self.reset else { return };
        if !self.failed()
            && let Err(e) = Python::attach(|py| reset.bind(py).call0().map(drop))
        {
            self.keep(e);
        }
    }
}
