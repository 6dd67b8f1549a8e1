//! `metrics.jsonl`: one line per update, and trimming it on resume.

use std::fs;
use std::path::Path;

use serde::Serialize;

use super::error::LearnerError;

/// One line of `metrics.jsonl`.
#[derive(Debug, Serialize)]
pub(super) struct MetricsLine {
    pub(super) update: u64,
    pub(super) policy_version: u64,
    pub(super) env_steps: u64,
    pub(super) wall_s: f64,
    pub(super) env_steps_per_s: f64,
    pub(super) samples: usize,
    pub(super) successes: u32,
    pub(super) deviations: u32,
    pub(super) timeouts: u32,
    pub(super) window_successes: Option<u32>,
    pub(super) window_deviations: Option<u32>,
    pub(super) window_timeouts: Option<u32>,
    pub(super) mean_episode_reward: Option<f64>,
    pub(super) mean_episode_length: Option<f64>,
    pub(super) entropy_loss: f64,
    pub(super) explained_variance: f64,
    pub(super) value_loss: f64,
    pub(super) policy_loss: f64,
    pub(super) approx_kl: f64,
    pub(super) clip_fraction: f64,
    pub(super) learning_rate: f64,
    pub(super) std: f64,
    pub(super) grad_norm: f64,
    pub(super) actors_alive: usize,
    pub(super) fragments_rejected: u64,
    pub(super) fragments_stale: u64,
    pub(super) sequence_gaps: u64,
    pub(super) actors_stalled: u64,
    pub(super) policy_lag_mean: f64,
    pub(super) ipc_latency_us_max: f64,
    pub(super) wait_s: f64,
    pub(super) rollout_s: f64,
    pub(super) assemble_s: f64,
    pub(super) update_s: f64,
    pub(super) io_s: f64,
}

/// Keep the lines of `metrics.jsonl` up to update `keep` (a resume redoes the later ones; a
/// line torn by a crash goes too), rewritten atomically. Returns the last update the file
/// recorded before (0 if none).
pub(super) fn truncate_metrics(path: &Path, keep: u64) -> Result<u64, LearnerError> {
    let Ok(text) = fs::read_to_string(path) else {
        return Ok(0);
    };
    let mut last = 0;
    let mut kept = String::new();
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        let Some(u) = v.get("update").and_then(|u| u.as_u64()) else {
            continue;
        };
        last = last.max(u);
        if u <= keep {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    quadgain_protocol::checkpoint::write_atomically(path, kept.as_bytes())?;
    Ok(last)
}
