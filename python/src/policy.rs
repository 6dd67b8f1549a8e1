//! `quadgain._core.Policy`: a checkpoint's policy in Python, its parameters as NumPy and its
//! deterministic action, the same forward pass the evaluation flies.

use std::path::PathBuf;

use numpy::{Ix2, PyArray1, PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use quadgain_protocol::layout::LAYOUT;
use quadgain_protocol::mlp::clip_action;
use quadgain_protocol::mlp_lanes;
use quadgain_protocol::{ACT_DIM, OBS_DIM};

use crate::arrays::input;
use crate::evaluate::load;

/// A trained policy read from a checkpoint.
#[pyclass(module = "quadgain._core", name = "Policy")]
pub(crate) struct Policy {
    params: Vec<f32>,
    run_config: String,
    policy_version: u64,
}

#[pymethods]
impl Policy {
    /// The checkpoint at `path`, verified (magic, format, checksum, layout).
    #[new]
    fn new(path: PathBuf) -> PyResult<Self> {
        let c = load(&path)?;
        Ok(Self {
            params: c.params,
            run_config: c.header.run_config,
            policy_version: c.header.policy_version,
        })
    }

    /// The flat parameter vector (`float32`, `quadgain_protocol::layout`'s order), a copy.
    fn flat_params<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_slice(py, &self.params)
    }

    /// The run configuration the checkpoint was trained with (JSON text).
    #[getter]
    fn run_config(&self) -> &str {
        &self.run_config
    }

    /// Updates that made this policy.
    #[getter]
    fn policy_version(&self) -> u64 {
        self.policy_version
    }

    /// The deterministic actions of `obs` (`n × 6`, `float64`): the Gaussian's mean clipped
    /// to [-1, 1], computed in `f32` from the observation rounded to `f32`, the same bits as
    /// the evaluation's controller gives each (many observations at once in SIMD lanes,
    /// `quadgain_protocol::mlp_lanes`); `n × 6` `float64`, C order. A NaN observation gives
    /// NaN actions (the clip keeps NaN).
    fn predict<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let obs = input::<f64, Ix2>("obs", obs, &[None, Some(OBS_DIM)])?;
        let n = obs.shape()[0];
        let x = obs.as_slice()?;
        let obs32: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let mut means = vec![0.0f32; n * ACT_DIM];
        mlp_lanes::policy_means(&self.params, &obs32, &mut means);
        let out = PyArray2::<f64>::zeros(py, [n, ACT_DIM], false);
        {
            let mut w = out.readwrite();
            let dst = w.as_slice_mut()?;
            for (m, a) in means
                .chunks_exact(ACT_DIM)
                .zip(dst.chunks_exact_mut(ACT_DIM))
            {
                let mut m: [f32; ACT_DIM] = m.try_into().expect("chunks_exact yields ACT_DIM");
                clip_action(&mut m);
                for (d, v) in a.iter_mut().zip(m) {
                    *d = f64::from(v);
                }
            }
        }
        Ok(out)
    }
}

/// The parameter groups of the flat vector: `(name, offset, rows, cols)` each, weights
/// column-major (`rows × cols` = `out × in`).
#[pyfunction]
pub(crate) fn layout() -> Vec<(&'static str, usize, usize, usize)> {
    LAYOUT
        .groups()
        .iter()
        .map(|g| (g.name, g.offset, g.rows, g.cols))
        .collect()
}
