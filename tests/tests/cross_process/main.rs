//! Cross-process tests: the real `quadgain-learner`, `quadgain-actor`, `quadgain-eval` and
//! `run-local.sh` binaries talking over real iceoryx2 services, and the seed-study binary's
//! files checked by the eval job. Every child is killed when its test ends, and every wait has
//! a watchdog: a test fails, it never hangs.

mod contract;
mod deploy_hosts;
mod exclusive;
mod faults;
mod hosts_faults;
mod hosts_run;
mod hosts_scale;
mod isolation;
mod live;
mod ownership;
mod paper;
mod resume;
mod runs;
mod study;
mod validation;

use std::path::{Path, PathBuf};

/// Write a small TOML config into `dir` and return its path: `n_steps` per env and fragment,
/// `n_envs` environments per update, `updates` updates in all.
pub fn small_config(
    dir: &Path,
    n_steps: usize,
    n_envs: usize,
    updates: usize,
    mode: &str,
) -> PathBuf {
    let p = dir.join("test.toml");
    let text = format!(
        "[run]\nmode = \"{mode}\"\njoin_grace_s = 1.0\n\n[ppo]\nn_steps = {n_steps}\nn_envs = {n_envs}\ntotal_timesteps = {}\nn_epochs = 2\n",
        n_steps * n_envs * updates
    );
    std::fs::write(&p, text).expect("temp dir is writable");
    p
}
