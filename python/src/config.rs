//! The environment's settings as Python passes them (`plant`, `task`, `reward` and the
//! `env_config` overrides, as JSON of the run configuration's `[env]` table), checked into
//! what the MDP takes; every refusal names the argument.

use pyo3::PyResult;
use pyo3::exceptions::PyValueError;
use quadgain_mdp::env::EpisodeSetup;
use quadgain_mdp::task::Task;
use quadgain_mdp::{EnvConfig, QuadParams, TaskFamily};
use serde::Deserialize;

/// What one environment of a configuration is made of.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Setting {
    /// The plant, the preset with its overrides.
    pub(crate) plant: QuadParams,
    /// The task of a fixed-task episode (the paper's unit step, or `goal`'s).
    pub(crate) task: Task,
    /// Task family and reward.
    pub(crate) setup: EpisodeSetup,
}

/// `config_json`: a JSON object with the `[env]` table's keys (`plant`, `task`, `reward` and
/// the plant options of `EnvConfig`); `goal`: the unit step's goal, m, for `task = "paper"`.
pub(crate) fn setting(config_json: &str, goal: Option<(f64, f64)>) -> PyResult<Setting> {
    let env = env_table(config_json)?;
    env.validate()
        .map_err(|e| PyValueError::new_err(format!("env_config: {e}")))?;
    let setup = env
        .setup()
        .map_err(|e| PyValueError::new_err(format!("env_config: {e}")))?;
    let plant = QuadParams::from_env(&env)
        .map_err(|e| PyValueError::new_err(format!("env_config: {e}")))?;
    let task = match goal {
        None => Task::training(),
        Some(_) if env.task != TaskFamily::Fixed => {
            return Err(PyValueError::new_err(
                "goal: only with task=\"paper\" (the \"mix\" tasks draw their own tracks)",
            ));
        }
        Some((x, y)) if x.is_finite() && y.is_finite() && x.abs() <= 100.0 && y.abs() <= 100.0 => {
            Task::step_to(x, y)
        }
        Some((x, y)) => {
            return Err(PyValueError::new_err(format!(
                "goal: ({x}, {y}) m is out of range: finite, each within ±100 m"
            )));
        }
    };
    Ok(Setting { plant, task, setup })
}

/// The `[env]` table of `config_json`. serde names an unknown key but not the key of a value
/// of the wrong type, so on a refusal the first key refused on its own is named.
fn env_table(config_json: &str) -> PyResult<EnvConfig> {
    let value: serde_json::Value = serde_json::from_str(config_json)
        .map_err(|e| PyValueError::new_err(format!("env_config: {e}")))?;
    EnvConfig::deserialize(&value).map_err(|e| {
        let culprit = value.as_object().and_then(|table| {
            table.iter().find(|(key, v)| {
                let alone = serde_json::json!({ key.as_str(): v });
                EnvConfig::deserialize(&alone).is_err()
            })
        });
        match culprit {
            Some((key, _)) if !e.to_string().contains(key.as_str()) => {
                PyValueError::new_err(format!("env_config: {key}: {e}"))
            }
            _ => PyValueError::new_err(format!("env_config: {e}")),
        }
    })
}
