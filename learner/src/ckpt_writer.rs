//! Checkpoints written by a background thread, so a slow fsync never stalls training; at most
//! one checkpoint is in flight. A failed write (disk full, directory unwritable) is reported to
//! the learner at its next submit and training goes on: each file is written atomically, so the
//! previous checkpoint stays the latest good one. Only a failure of the run's last checkpoint
//! is fatal ([`CheckpointWriter::finish`]).

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use quadgain_protocol::checkpoint::{Checkpoint, CheckpointError};

/// One checkpoint and the files it goes to (each written atomically, in order).
#[derive(Debug)]
pub struct Job {
    /// The checkpoint.
    pub checkpoint: Checkpoint,
    /// Where to write it.
    pub paths: Vec<PathBuf>,
}

/// What the writer thread reports back.
#[derive(Debug, Default)]
struct Outcomes {
    /// Failed writes not yet handed to the learner.
    failures: Vec<CheckpointError>,
    /// Whether the newest job failed (its checkpoint is not on disk).
    last_failed: bool,
}

/// The writer thread and its queue of one.
#[derive(Debug)]
pub struct CheckpointWriter {
    tx: Option<SyncSender<Job>>,
    handle: Option<JoinHandle<()>>,
    outcomes: Arc<Mutex<Outcomes>>,
}

fn run(rx: Receiver<Job>, outcomes: Arc<Mutex<Outcomes>>) {
    for job in rx {
        // Every file is tried: one that cannot be written does not keep the others stale.
        let mut failed = None;
        for path in &job.paths {
            if let Err(e) = job.checkpoint.save(path) {
                failed.get_or_insert(e);
            }
        }
        let mut o = outcomes.lock().unwrap_or_else(|p| p.into_inner());
        o.last_failed = failed.is_some();
        o.failures.extend(failed);
    }
}

impl CheckpointWriter {
    /// Start the writer thread.
    pub fn start() -> std::io::Result<Self> {
        // Capacity 0: `submit` hands the job over and returns once the writer has taken it, so
        // besides the one being written nothing waits — the newest update is at most one
        // checkpoint behind.
        let (tx, rx) = sync_channel::<Job>(0);
        let outcomes = Arc::new(Mutex::new(Outcomes::default()));
        let o = Arc::clone(&outcomes);
        let handle = std::thread::Builder::new()
            .name("checkpoints".into())
            .spawn(move || run(rx, o))?;
        Ok(Self {
            tx: Some(tx),
            handle: Some(handle),
            outcomes,
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Outcomes> {
        self.outcomes.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Queue a checkpoint; blocks while the previous one is still being written. Returns the
    /// errors of earlier writes that failed and were not reported yet (the caller logs them and
    /// goes on: the files that failed still hold their previous, complete checkpoint).
    pub fn submit(&self, job: Job) -> Vec<CheckpointError> {
        let failures = std::mem::take(&mut self.lock().failures);
        if let Some(tx) = &self.tx {
            // The receiver lives until `finish`; a send fails only if the thread died, which
            // `finish` reports.
            let _ = tx.send(job);
        }
        failures
    }

    /// Wait until every queued checkpoint is written.
    pub fn finish(mut self) -> Finished {
        drop(self.tx.take());
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
        let mut o = self.lock();
        let mut failures = std::mem::take(&mut o.failures);
        // The newest job's error, if it failed, is the last one recorded.
        let last = match (o.last_failed, failures.pop()) {
            (true, Some(e)) => Err(e),
            (_, e) => {
                failures.extend(e);
                Ok(())
            }
        };
        Finished {
            earlier_failures: failures,
            last,
        }
    }
}

/// What [`CheckpointWriter::finish`] found.
#[derive(Debug)]
pub struct Finished {
    /// Failed writes of earlier checkpoints not reported by `submit`.
    pub earlier_failures: Vec<CheckpointError>,
    /// Whether the newest checkpoint is on disk (`Err`: its write error).
    pub last: Result<(), CheckpointError>,
}

impl Drop for CheckpointWriter {
    fn drop(&mut self) {
        drop(self.tx.take());
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_protocol::checkpoint::{AdamState, CheckpointHeader, RngState};
    use quadgain_protocol::layout::N_PARAMS;

    fn ckpt(version: u64) -> Checkpoint {
        Checkpoint {
            header: CheckpointHeader {
                run_config: "{}".into(),
                policy_version: version,
                env_steps: 0,
                update_index: version,
            },
            params: vec![0.5; N_PARAMS],
            adam: AdamState::zeros(N_PARAMS),
            rng: RngState {
                seed: [1; 32],
                stream: 0,
                word_pos: 0,
            },
            resume: Default::default(),
        }
    }

    #[test]
    fn every_submitted_checkpoint_is_on_disk_after_finish() {
        let dir = std::env::temp_dir().join(format!("qg-ckw-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let w = CheckpointWriter::start().unwrap();
        for v in 1..=5 {
            let failed = w.submit(Job {
                checkpoint: ckpt(v),
                paths: vec![dir.join("latest.ckpt"), dir.join(format!("u{v}.ckpt"))],
            });
            assert!(failed.is_empty(), "{failed:?}");
        }
        let done = w.finish();
        assert!(
            done.earlier_failures.is_empty() && done.last.is_ok(),
            "{done:?}"
        );
        assert_eq!(
            Checkpoint::load(&dir.join("latest.ckpt"))
                .unwrap()
                .header
                .policy_version,
            5
        );
        for v in 1..=5 {
            assert!(Checkpoint::load(&dir.join(format!("u{v}.ckpt"))).is_ok());
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_failed_write_is_reported() {
        let w = CheckpointWriter::start().unwrap();
        let bad = PathBuf::from("/proc/definitely/not/writable/latest.ckpt");
        assert!(
            w.submit(Job {
                checkpoint: ckpt(1),
                paths: vec![bad.clone()],
            })
            .is_empty()
        );
        let err = w.finish().last.unwrap_err().to_string();
        assert!(err.contains("/proc/definitely"), "{err}");
    }

    /// A real full filesystem: a 200 KiB tmpfs holds one checkpoint (~120 kB) but not a second
    /// beside it. Needs root (mount); fails loudly, naming why, where it cannot mount.
    #[test]
    fn a_full_disk_fails_the_write_clearly_and_keeps_the_previous_checkpoint() {
        let dir = std::env::temp_dir().join(format!("qg-ckw-full-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let st = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=200k,mode=0700", "tmpfs"])
            .arg(&dir)
            .status();
        assert!(
            st.as_ref().is_ok_and(|s| s.success()),
            "this test fills a real filesystem: it needs `mount -t tmpfs` (root): {st:?}"
        );
        struct Unmount(PathBuf);
        impl Drop for Unmount {
            fn drop(&mut self) {
                let _ = std::process::Command::new("umount").arg(&self.0).status();
                let _ = std::fs::remove_dir(&self.0);
            }
        }
        let _guard = Unmount(dir.clone());
        let latest = dir.join("latest.ckpt");
        let w = CheckpointWriter::start().unwrap();
        let mut reported = Vec::new();
        for v in 1..=3 {
            reported.extend(w.submit(Job {
                checkpoint: ckpt(v),
                paths: vec![latest.clone()],
            }));
        }
        // Versions 2 and 3 do not fit beside version 1; 3's error comes from finish.
        let done = w.finish();
        reported.extend(done.earlier_failures);
        let last = done.last.unwrap_err().to_string();
        assert_eq!(reported.len(), 1, "{reported:?}");
        for e in reported.iter().map(|e| e.to_string()).chain([last]) {
            assert!(
                e.contains("latest.ckpt") && e.contains("No space left on device"),
                "a clear error naming the file and the cause: {e}"
            );
        }
        let kept = Checkpoint::load(&latest).expect("the previous checkpoint still loads");
        assert_eq!(kept.header.policy_version, 1);
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, vec!["latest.ckpt"], "no partial file is left behind");
    }
}
