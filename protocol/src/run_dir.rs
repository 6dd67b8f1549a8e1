//! The layout of a run directory: the one definition of every file name the learner, the
//! launcher, the evaluation job, the report and the live follower write or read there.
//!
//! ```text
//! RUN/
//!   run.lock             held (flock) by the live run's processes; names their pids
//!   config.toml          the resolved configuration (launcher, learner)
//!   launches.jsonl       one line per start or resume by quadgain-run: its settings
//!   metrics.jsonl        one line per update (learner)
//!   summary.json         the learner's end-of-run counts and time breakdown
//!   checkpoints/         latest.ckpt after every update, update-NNNN.ckpt every N updates
//!   tb/                  TensorBoard event files (learner)
//!   logs/                learner.log, actor-<id>.log (launcher)
//!   eval.json  plots/    the evaluation job's table and figures (launcher → quadgain-eval)
//!   static.json          the tuned static gains the report compares with
//!   report/              the report's markdown and figures (quadgain-report)
//!   eval_curve.jsonl     the live follower's score of every policy version
//! ```

use std::path::{Path, PathBuf};

/// A run directory (a path; nothing is created or checked by making one).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir(PathBuf);

/// The resolved configuration's file name.
pub const CONFIG: &str = "config.toml";
/// The run directory's lock file name: held for the run's life by its launcher and learner
/// ([`crate::lock::ExclusiveLock`]), so one live run at a time uses the directory.
pub const RUN_LOCK: &str = "run.lock";
/// The launcher's record of every start and resume of the run (one JSON line each).
pub const LAUNCHES: &str = "launches.jsonl";
/// The per-update metrics' file name.
pub const METRICS: &str = "metrics.jsonl";
/// The learner's end-of-run summary's file name.
pub const SUMMARY: &str = "summary.json";
/// The checkpoint directory's name.
pub const CHECKPOINTS: &str = "checkpoints";
/// The newest checkpoint's file name (inside [`CHECKPOINTS`]).
pub const LATEST_CHECKPOINT: &str = "latest.ckpt";
/// The TensorBoard directory's name.
pub const TENSORBOARD: &str = "tb";
/// The process logs' directory name.
pub const LOGS: &str = "logs";
/// The evaluation job's JSON file name.
pub const EVAL_JSON: &str = "eval.json";
/// The evaluation job's figure directory name.
pub const PLOTS: &str = "plots";
/// The tuned static gains' file name.
pub const STATIC_GAINS: &str = "static.json";
/// The report's directory name.
pub const REPORT: &str = "report";
/// The report's index (inside [`REPORT`]), written last: its presence marks the evaluation of
/// the run finished.
pub const REPORT_MD: &str = "report.md";
/// The live follower's curve file name.
pub const EVAL_CURVE: &str = "eval_curve.jsonl";

/// File name of the numbered checkpoint of update `u`: `update-NNNN.ckpt`.
pub fn numbered_checkpoint_name(u: u64) -> String {
    format!("update-{u:04}.ckpt")
}

/// The update of a numbered checkpoint's file name (`update-0012.ckpt` → 12), if it is one.
pub fn parse_numbered_checkpoint(name: &str) -> Option<u64> {
    let digits = name.strip_prefix("update-")?.strip_suffix(".ckpt")?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

impl RunDir {
    /// The run directory at `path`.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        RunDir(path.into())
    }

    /// The directory itself.
    pub fn path(&self) -> &Path {
        &self.0
    }

    /// `config.toml`.
    pub fn config(&self) -> PathBuf {
        self.0.join(CONFIG)
    }

    /// `run.lock`.
    pub fn run_lock(&self) -> PathBuf {
        self.0.join(RUN_LOCK)
    }

    /// `launches.jsonl`.
    pub fn launches(&self) -> PathBuf {
        self.0.join(LAUNCHES)
    }

    /// The first file found that shows the directory already holds a run (started, whether
    /// or not it reached its first checkpoint): `config.toml`, `metrics.jsonl`, `summary.json`
    /// or `checkpoints/latest.ckpt`; `None` for a directory a new run may use.
    pub fn existing_run_file(&self) -> Option<PathBuf> {
        [
            self.config(),
            self.metrics(),
            self.summary(),
            self.latest_checkpoint(),
        ]
        .into_iter()
        .find(|p| p.symlink_metadata().is_ok())
    }

    /// `metrics.jsonl`.
    pub fn metrics(&self) -> PathBuf {
        self.0.join(METRICS)
    }

    /// `summary.json`.
    pub fn summary(&self) -> PathBuf {
        self.0.join(SUMMARY)
    }

    /// `checkpoints/`.
    pub fn checkpoints(&self) -> PathBuf {
        self.0.join(CHECKPOINTS)
    }

    /// `checkpoints/latest.ckpt`.
    pub fn latest_checkpoint(&self) -> PathBuf {
        self.checkpoints().join(LATEST_CHECKPOINT)
    }

    /// `checkpoints/update-NNNN.ckpt`.
    pub fn numbered_checkpoint(&self, u: u64) -> PathBuf {
        self.checkpoints().join(numbered_checkpoint_name(u))
    }

    /// `tb/`.
    pub fn tensorboard(&self) -> PathBuf {
        self.0.join(TENSORBOARD)
    }

    /// `logs/`.
    pub fn logs(&self) -> PathBuf {
        self.0.join(LOGS)
    }

    /// `logs/learner.log`.
    pub fn learner_log(&self) -> PathBuf {
        self.logs().join("learner.log")
    }

    /// `logs/follower.log`.
    pub fn follower_log(&self) -> PathBuf {
        self.logs().join("follower.log")
    }

    /// `logs/actor-<id>.log`.
    pub fn actor_log(&self, id: u32) -> PathBuf {
        self.logs().join(format!("actor-{id}.log"))
    }

    /// `eval.json`.
    pub fn eval_json(&self) -> PathBuf {
        self.0.join(EVAL_JSON)
    }

    /// `plots/`.
    pub fn plots(&self) -> PathBuf {
        self.0.join(PLOTS)
    }

    /// `static.json`.
    pub fn static_gains(&self) -> PathBuf {
        self.0.join(STATIC_GAINS)
    }

    /// `report/`.
    pub fn report(&self) -> PathBuf {
        self.0.join(REPORT)
    }

    /// `report/report.md`.
    pub fn report_md(&self) -> PathBuf {
        self.report().join(REPORT_MD)
    }

    /// Whether the evaluation finished: its three steps (`eval.json`, `static.json`, the
    /// report) each left their output, the report's index last.
    pub fn evaluation_complete(&self) -> bool {
        self.eval_json().is_file() && self.static_gains().is_file() && self.report_md().is_file()
    }

    /// How many updates the run's files other than `latest.ckpt` record: the lines of
    /// `metrics.jsonl` or the newest numbered checkpoint's update, whichever is more (0 if
    /// neither exists). The first update's checkpoint may still be in flight when its metrics
    /// line (or, with `checkpoint_every = 1`, its numbered copy) is written, so a run killed
    /// then records 1 without a `latest.ckpt` and rightly starts again; 2 or more without one
    /// mean `latest.ckpt` was lost.
    pub fn updates_on_record(&self) -> u64 {
        let lines = std::fs::read_to_string(self.metrics()).map_or(0, |t| {
            t.lines().filter(|l| !l.trim().is_empty()).count() as u64
        });
        let numbered = std::fs::read_dir(self.checkpoints())
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| parse_numbered_checkpoint(&e.file_name().to_string_lossy()))
            .max()
            .unwrap_or(0);
        lines.max(numbered)
    }

    /// The updates the run records ([`Self::updates_on_record`]) if its `latest.ckpt` is
    /// missing although they are 2 or more: the checkpoint was lost, and a resume from update 0
    /// would overwrite them. `None` while `latest.ckpt` exists (nothing else is read then) or
    /// the run never got past its first update.
    pub fn lost_checkpoint(&self) -> Option<u64> {
        if self.latest_checkpoint().exists() {
            return None;
        }
        Some(self.updates_on_record()).filter(|&u| u >= 2)
    }

    /// `eval_curve.jsonl`.
    pub fn eval_curve(&self) -> PathBuf {
        self.0.join(EVAL_CURVE)
    }
}

impl AsRef<Path> for RunDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_is_the_documented_one() {
        let d = RunDir::new("/r");
        assert_eq!(
            d.latest_checkpoint(),
            Path::new("/r/checkpoints/latest.ckpt")
        );
        assert_eq!(
            d.numbered_checkpoint(12),
            Path::new("/r/checkpoints/update-0012.ckpt")
        );
        assert_eq!(
            d.numbered_checkpoint(12345),
            Path::new("/r/checkpoints/update-12345.ckpt")
        );
        assert_eq!(d.actor_log(3), Path::new("/r/logs/actor-3.log"));
        assert_eq!(d.config(), Path::new("/r/config.toml"));
        assert_eq!(d.eval_curve(), Path::new("/r/eval_curve.jsonl"));
        assert_eq!(d.run_lock(), Path::new("/r/run.lock"));
        assert_eq!(d.launches(), Path::new("/r/launches.jsonl"));
    }

    #[test]
    fn a_run_without_a_checkpoint_is_a_run() {
        let dir = std::env::temp_dir().join(format!("qg-rundir-{}", std::process::id()));
        let d = RunDir::new(&dir);
        std::fs::create_dir_all(d.logs()).unwrap();
        std::fs::write(d.run_lock(), "1\n").unwrap();
        assert_eq!(d.existing_run_file(), None, "a lock and logs are no run");
        std::fs::write(d.metrics(), "").unwrap();
        assert_eq!(d.existing_run_file(), Some(d.metrics()));
        std::fs::write(d.config(), "").unwrap();
        assert_eq!(d.existing_run_file(), Some(d.config()));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_updates_on_record_are_the_metrics_lines_or_the_newest_numbered_checkpoint() {
        let dir = std::env::temp_dir().join(format!("qg-record-{}", std::process::id()));
        let d = RunDir::new(&dir);
        std::fs::create_dir_all(d.checkpoints()).unwrap();
        assert_eq!(d.updates_on_record(), 0, "nothing yet");
        std::fs::write(d.metrics(), "{}\n{}\n\n{}\n").unwrap();
        assert_eq!(d.updates_on_record(), 3, "blank lines are no updates");
        for name in [
            "update-0008.ckpt",
            "update-0004.ckpt",
            "update-0012.ckpt.tmp",
        ] {
            std::fs::write(d.checkpoints().join(name), "").unwrap();
        }
        assert_eq!(d.updates_on_record(), 8, "the newest numbered checkpoint");
        assert_eq!(
            d.lost_checkpoint(),
            Some(8),
            "no latest.ckpt beside 8 updates"
        );
        std::fs::write(d.latest_checkpoint(), "").unwrap();
        assert_eq!(d.lost_checkpoint(), None, "latest.ckpt is there");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn numbered_names_parse_back() {
        assert_eq!(parse_numbered_checkpoint("update-12.ckpt"), Some(12));
        for u in [0, 4, 12, 9999, 12345] {
            assert_eq!(
                parse_numbered_checkpoint(&numbered_checkpoint_name(u)),
                Some(u)
            );
        }
        for bad in [
            "latest.ckpt",
            "update-.ckpt",
            "update-+12.ckpt",
            "update-00x2.ckpt",
            "update-0012.ckpt.tmp",
        ] {
            assert_eq!(parse_numbered_checkpoint(bad), None, "{bad}");
        }
    }
}
