//! `quadgain._core`: the Rust MDP as Python classes, one environment ([`env::Env`]) and a
//! batch stepped in one call on NumPy arrays ([`vec_env::VecEnv`]); the Gymnasium wrappers are
//! in `py/quadgain/`.

mod arrays;
mod config;
mod env;
mod evaluate;
mod policy;
mod vec_env;

use pyo3::prelude::*;

/// The native module: `Env`, `VecEnv`, `Policy`, the `evaluate_*` functions and the SPEC's
/// dimensions.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<env::Env>()?;
    m.add_class::<vec_env::VecEnv>()?;
    m.add_class::<policy::Policy>()?;
    m.add_function(wrap_pyfunction!(policy::layout, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate_baseline, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate_gains, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate_checkpoint, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate_callable, m)?)?;
    m.add("OBS_DIM", quadgain_mdp::OBS_DIM)?;
    m.add("ACT_DIM", quadgain_mdp::ACT_DIM)?;
    m.add("DT_S", quadgain_mdp::DT_S)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
