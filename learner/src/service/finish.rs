//! The end of a run: flush the checkpoints and metrics, tell the actors to stop, write and log
//! the summary, and remove the run's services.

use core::time::Duration;
use std::time::Instant;

use quadgain_protocol::message::run_state;
use quadgain_protocol::run_dir::RunDir;
use quadgain_protocol::transport::wait_events;

use super::error::{LearnerError, io_err};
use super::ledger::{Fate, Ledger};
use super::summary::LearnerSummary;
use super::training::LoopEnd;
use super::{LOG_TARGET, Learner};

impl Learner {
    /// Wind the run down after the training loop and write its summary; an interrupted run
    /// ends in `Err(Interrupted)`.
    pub(super) fn finish(mut self, end: LoopEnd) -> Result<LearnerSummary, LearnerError> {
        self.flush_checkpoints()?;
        let metrics_path = RunDir::new(&self.opts.run_dir).metrics();
        self.metrics.sync_all().map_err(io_err(&metrics_path))?;
        self.tb.finish();
        self.shut_down_actors()?;
        self.book_unused();
        let summary = self.summarize(&end);
        self.write_summary(&summary)?;
        self.log_summary(&summary, end.interrupted);
        self.tear_down(end.interrupted)?;
        Ok(summary)
    }

    /// Every checkpoint on disk (fsynced) before the run reports success; the final one must
    /// be there (it is the run's result), earlier failures were warnings.
    fn flush_checkpoints(&mut self) -> Result<(), LearnerError> {
        if let Some(w) = self.ckpt_writer.take() {
            let done = w.finish();
            for e in &done.earlier_failures {
                self.checkpoint_failed(e);
            }
            match done.last {
                Ok(()) => {}
                Err(e) => {
                    self.checkpoints_failed += 1;
                    let _ = self.publish_control(run_state::SHUTDOWN);
                    tracing::error!(target: LOG_TARGET,
                        failed = self.checkpoints_failed,
                        "the final checkpoint was not written; resume from the previous one \
                         with --resume once the directory is writable"
                    );
                    return Err(e.into());
                }
            }
        }
        Ok(())
    }

    /// Order the actors to stop and give them a moment to read it and leave before the
    /// services go away, counting the fragments they made meanwhile.
    fn shut_down_actors(&mut self) -> Result<(), LearnerError> {
        self.publish_control(run_state::SHUTDOWN)?;
        let t0 = Instant::now();
        while !self.roster.is_empty() && t0.elapsed() < Duration::from_secs(3) {
            wait_events(&self.ports.wake, Duration::from_millis(200))?;
            self.drain_members()?;
            // Fragments made after the last update are read and counted too, so every
            // delivered fragment is in the ledger (listed first, as in `keep_roster`).
            let alive = self.alive_actor_ids()?;
            self.drain_late_fragments()?;
            self.forget_dead(&alive, true);
        }
        self.drain_late_fragments()
    }

    /// Book the fragments still waiting (members' and orphans') as unused in the ledger.
    fn book_unused(&mut self) {
        let waiting = self
            .roster
            .iter()
            .flat_map(|(&id, m)| m.pending.iter().map(move |f| (id, f.incarnation)))
            .chain(self.orphans.iter().map(|(&id, f)| (id, f.incarnation)));
        for (id, incarnation) in waiting.collect::<Vec<_>>() {
            self.ledger.fate(id, incarnation, Fate::Unused);
        }
    }

    fn summarize(&self, end: &LoopEnd) -> LearnerSummary {
        let ledger = self.ledger.rows();
        let fragments_unused: u64 = self
            .roster
            .values()
            .map(|m| m.pending.len() as u64)
            .sum::<u64>()
            + self.orphans.len() as u64;
        LearnerSummary {
            interrupted: end.interrupted,
            updates: self.ppo.policy_version(),
            env_steps: self.env_steps,
            wall_s: self.start.elapsed().as_secs_f64(),
            fragments_accepted: self.fragments_accepted,
            fragments_rejected: self.fragments_rejected,
            fragments_trained: self.fragments_trained,
            fragments_dropped: self.fragments_dropped,
            fragments_unused,
            fragments_after_end: self.fragments_after_end,
            fragments_duplicate: self.fragments_duplicate,
            checkpoints_failed: self.checkpoints_failed,
            updates_lost_at_resume: self.updates_lost_at_resume,
            messages_rejected: self.rejected.total(),
            rejected_by_reason: self
                .rejected
                .nonzero()
                .map(|(k, v)| (k.to_owned(), v))
                .collect(),
            sequence_gaps: self.sequence_gaps,
            actors_stalled: self.actors_stalled,
            fragments_stale: self.fragments_stale,
            final_checkpoint: end.latest_ckpt.display().to_string(),
            breakdown: Some(self.times.summary(
                self.opts.started.elapsed().as_secs_f64(),
                self.ppo.policy_version(),
            )),
            peak_rss_kib: quadgain_protocol::message::peak_rss_kib(),
            ledger_total: Ledger::total(&ledger),
            ledger,
            fragments_foreign: self.ledger.foreign_count(),
        }
    }

    /// The summary into `summary.json` (the learner binary prints its time breakdown from
    /// there, interrupted or not).
    fn write_summary(&self, summary: &LearnerSummary) -> Result<(), LearnerError> {
        let summary_path = RunDir::new(&self.opts.run_dir).summary();
        let json = serde_json::to_string_pretty(summary).expect("the summary is plain data");
        quadgain_protocol::checkpoint::write_atomically(&summary_path, json.as_bytes())?;
        Ok(())
    }

    fn log_summary(&self, summary: &LearnerSummary, interrupted: bool) {
        tracing::info!(target: LOG_TARGET,
            updates = summary.updates,
            env_steps = summary.env_steps,
            wall_s = format!("{:.1}", summary.wall_s),
            rejected = summary.messages_rejected,
            peak_rss_mib = format!("{:.1}", summary.peak_rss_kib as f64 / 1024.0),
            "training {}",
            if interrupted { "interrupted" } else { "done" }
        );
        for (name, n) in self.rejected.nonzero() {
            tracing::info!(target: LOG_TARGET, reason = name, count = n, "rejected messages");
        }
        tracing::info!(target: LOG_TARGET,
            accepted = summary.fragments_accepted,
            rejected = summary.fragments_rejected,
            trained = summary.fragments_trained,
            dropped = summary.fragments_dropped,
            unused = summary.fragments_unused,
            after_end = summary.fragments_after_end,
            "fragment ledger"
        );
        let rows = summary
            .ledger
            .iter()
            .map(|r| (format!("actor {} (pid {})", r.actor_id, r.pid), r));
        for (who, r) in rows.chain([("total".to_owned(), &summary.ledger_total)]) {
            tracing::info!(target: LOG_TARGET,
                produced = r.produced,
                trained = r.trained,
                stale = r.stale,
                rejected = r.rejected,
                unused = r.unused,
                after_end = r.after_end,
                lost = r.lost,
                "ledger {who}: produced {} = trained {} + stale {} + rejected {} + unused {} + \
                 after the end {} + lost {}",
                r.produced, r.trained, r.stale, r.rejected, r.unused, r.after_end, r.lost
            );
        }
        if summary.fragments_foreign > 0 {
            tracing::info!(target: LOG_TARGET,
                foreign = summary.fragments_foreign,
                "fragments of no actor of this run (another run or session), in no row"
            );
        }
    }

    /// The run is over: drop this process's ports and node, then remove what iceoryx2 leaves
    /// behind (its node counter in /dev/shm, the empty root directories) and the session
    /// token — unless an actor is still there; the last actor out does it then.
    fn tear_down(self, interrupted: bool) -> Result<(), LearnerError> {
        let domain = self.domain.clone();
        let (updates, env_steps) = (self.ppo.policy_version(), self.env_steps);
        drop(self);
        // An interrupted run keeps its token and the actors' sampler positions for --resume.
        domain.remove_if_unused(!interrupted);
        if interrupted {
            return Err(LearnerError::Interrupted { updates, env_steps });
        }
        Ok(())
    }
}
