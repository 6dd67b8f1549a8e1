//! Checkpoints written by a background thread, so a slow fsync never stalls training; at most
//! one checkpoint is in flight, and a write error stops the run at the next update.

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

/// The writer thread and its queue of one.
#[derive(Debug)]
pub struct CheckpointWriter {
    tx: Option<SyncSender<Job>>,
    handle: Option<JoinHandle<()>>,
    error: Arc<Mutex<Option<CheckpointError>>>,
}

fn run(rx: Receiver<Job>, error: Arc<Mutex<Option<CheckpointError>>>) {
    for job in rx {
        for path in &job.paths {
            if let Err(e) = job.checkpoint.save(path) {
                let mut slot = error.lock().unwrap_or_else(|p| p.into_inner());
                slot.get_or_insert(e);
                break;
            }
        }
    }
}

impl CheckpointWriter {
    /// Start the writer thread.
    pub fn start() -> std::io::Result<Self> {
        // Capacity 0: `submit` hands the job over and returns once the writer has taken it, so
        // besides the one being written nothing waits — the newest update is at most one
        // checkpoint behind.
        let (tx, rx) = sync_channel::<Job>(0);
        let error = Arc::new(Mutex::new(None));
        let e = Arc::clone(&error);
        let handle = std::thread::Builder::new()
            .name("checkpoints".into())
            .spawn(move || run(rx, e))?;
        Ok(Self {
            tx: Some(tx),
            handle: Some(handle),
            error,
        })
    }

    fn take_error(&self) -> Result<(), CheckpointError> {
        match self.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Queue a checkpoint; blocks while the previous one is still being written. Returns the
    /// error of an earlier write, if one failed.
    pub fn submit(&self, job: Job) -> Result<(), CheckpointError> {
        self.take_error()?;
        if let Some(tx) = &self.tx {
            // The receiver lives until `finish`; a send fails only if the thread died, which
            // `finish` reports.
            let _ = tx.send(job);
        }
        Ok(())
    }

    /// Wait until every queued checkpoint is on disk; returns the first write error.
    pub fn finish(mut self) -> Result<(), CheckpointError> {
        drop(self.tx.take());
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
        self.take_error()
    }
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
        }
    }

    #[test]
    fn every_submitted_checkpoint_is_on_disk_after_finish() {
        let dir = std::env::temp_dir().join(format!("qg-ckw-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let w = CheckpointWriter::start().unwrap();
        for v in 1..=5 {
            w.submit(Job {
                checkpoint: ckpt(v),
                paths: vec![dir.join("latest.ckpt"), dir.join(format!("u{v}.ckpt"))],
            })
            .unwrap();
        }
        w.finish().unwrap();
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
        w.submit(Job {
            checkpoint: ckpt(1),
            paths: vec![bad.clone()],
        })
        .unwrap();
        let err = w.finish().unwrap_err().to_string();
        assert!(err.contains("/proc/definitely"), "{err}");
    }
}
