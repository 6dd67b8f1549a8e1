//! The training loop: one method per phase of an update (collect, keep the roster, assemble,
//! update, broadcast, checkpoint and metrics, progress).

use core::time::Duration;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use quadgain_protocol::checkpoint::CheckpointError;
use quadgain_protocol::message::run_state;
use quadgain_protocol::run_dir::RunDir;
use quadgain_protocol::transport::wait_events;

use super::error::{LearnerError, io_err};
use super::metrics::MetricsLine;
use super::roster::Fragment;
use super::{LOG_TARGET, Learner};
use crate::assemble::{FragmentRef, OutcomeCounts, assemble};
use crate::ckpt_writer::Job;
use crate::ppo::UpdateStats;
use crate::rollout_buffer::RolloutBuffer;
use crate::run_config::LaggedSamples;

/// How the training loop ended.
pub(super) struct LoopEnd {
    /// Stopped by `stop` before the total.
    pub(super) interrupted: bool,
    /// The latest checkpoint's path.
    pub(super) latest_ckpt: PathBuf,
}

/// The loop's clocks between updates.
struct Clocks {
    /// When the roster's liveness and stalls were last checked.
    last_liveness: Instant,
    /// Since when no actor has been alive (for the idle log line).
    idle_since: Instant,
    /// When the learner began waiting for the current round.
    wait_start: Instant,
}

/// What a round's fragments say about their journey.
struct RoundTimes {
    /// The largest fragment latency, actor send to learner receipt, µs.
    ipc_latency_us_max: f64,
    /// The slowest actor's collection time, s.
    rollout_s: f64,
}

/// What an update did.
struct Trained {
    stats: UpdateStats,
    samples: usize,
    policy_lag_mean: f64,
    counts: OutcomeCounts,
    assemble_s: f64,
    update_s: f64,
}

impl Learner {
    /// Train until the run's total steps are consumed or `stop` is raised.
    pub(super) fn train(
        &mut self,
        stop: &AtomicBool,
        bar: &indicatif::ProgressBar,
    ) -> Result<LoopEnd, LearnerError> {
        let total = self.opts.config.ppo.total_timesteps;
        let mut clocks = Clocks {
            last_liveness: Instant::now(),
            idle_since: Instant::now(),
            wait_start: Instant::now(),
        };
        let mut latest_ckpt = RunDir::new(&self.opts.run_dir).latest_checkpoint();
        while self.env_steps < total {
            if stop.load(Ordering::Relaxed) {
                // Wind down like a finished run (checkpoints flushed, actors told, the ledger
                // and summary written), then report the interruption.
                bar.abandon();
                return Ok(LoopEnd {
                    interrupted: true,
                    latest_ckpt,
                });
            }
            self.collect()?;
            self.keep_roster(&mut clocks)?;
            if !self.ready() {
                continue;
            }
            let wait_s = clocks.wait_start.elapsed().as_secs_f64();
            self.times.wait_s += wait_s;
            let round = self.take_round();
            self.last_round.clear();
            self.last_round.extend(
                round
                    .iter()
                    .map(|f| (f.header.msg.sender, f.header.msg.seq)),
            );
            let times = self.account_round(&round);
            let trained = self.train_on(round);
            self.env_steps += trained.samples as u64;
            clocks.wait_start = self.broadcast()?;
            let t_io = Instant::now();
            // The monitoring window is taken before the checkpoint, so the checkpoint holds the
            // episode statistics as this update's metrics line leaves them (a resume continues
            // them exactly); the checkpoint is handed over before the line is written, so a
            // kill loses at most the one update whose checkpoint is in flight.
            let window = self.take_window_if_due();
            if !self.opts.config.run.bench_collect_only {
                latest_ckpt = self.write_checkpoints()?;
            }
            let update = self.write_metrics(&trained, &times, wait_s, t_io, window)?;
            self.show_progress(bar, update, &trained);
        }
        Ok(LoopEnd {
            interrupted: false,
            latest_ckpt,
        })
    }

    /// Phase: wait for an event, then take in membership messages and fragments.
    fn collect(&mut self) -> Result<(), LearnerError> {
        wait_events(&self.ports.wake, Duration::from_millis(250))?;
        self.drain_members()?;
        // States before fragments: each is sent before its fragment, so it is here by now.
        self.drain_states()?;
        self.drain_fragments()
    }

    /// Phase: every 500 ms drop the members that died or stalled (and say so when none is
    /// left); tell the actors the roster whenever it changed.
    fn keep_roster(&mut self, clocks: &mut Clocks) -> Result<(), LearnerError> {
        if clocks.last_liveness.elapsed() >= Duration::from_millis(500) {
            clocks.last_liveness = Instant::now();
            // The listing first, then the drain: a fragment an actor sent just before it died
            // is taken in before the actor is forgotten, so that it counts as delivered (see
            // `forget`) however the death, the listing and the drain interleave.
            let alive = self.alive_actor_ids()?;
            self.drain_states()?;
            self.drain_fragments()?;
            self.forget_dead(&alive, false);
            self.check_stalls();
            // A subscriber that came without joining (a restarted bridge's, a live evaluator)
            // gets the newest weights and control within half a second, not at the next
            // join: an idle learner may publish nothing else.
            self.ports.update_broadcast_connections()?;
            if !self.roster.is_empty() {
                clocks.idle_since = Instant::now();
            } else if clocks.idle_since.elapsed()
                >= Duration::from_secs(self.opts.config.run.idle_log_s)
            {
                tracing::info!(target: LOG_TARGET,
                    "no actor alive; waiting (start one with quadgain-actor --run-id {})",
                    self.opts.run_id
                );
                clocks.idle_since = Instant::now();
            }
        }
        if !self.roster_published {
            // Tell the actors who is a member (a dropped one joins again).
            self.publish_control(run_state::RUNNING)?;
        }
        Ok(())
    }

    /// Phase: record the round's latencies and collection time in the breakdown.
    fn account_round(&mut self, round: &[Fragment]) -> RoundTimes {
        let mut ipc_latency_us_max: f64 = 0.0;
        let mut rollout_s: f64 = 0.0;
        for f in round {
            let us = f.received_ns.saturating_sub(f.header.msg.sent_at_ns) as f64 / 1e3;
            ipc_latency_us_max = ipc_latency_us_max.max(us);
            self.times.fragment_latency_us.record(us);
            if f.header.weights_latency_ns > 0 {
                self.times
                    .weights_latency_us
                    .record(f.header.weights_latency_ns as f64 / 1e3);
            }
            rollout_s = rollout_s.max(f.header.collect_ns as f64 / 1e9);
        }
        self.times.rollout_s += rollout_s;
        RoundTimes {
            ipc_latency_us_max,
            rollout_s,
        }
    }

    /// Phases assemble and update: one PPO update on the round (or, benchmarking collection
    /// only, none); the round's records go back to the pool.
    fn train_on(&mut self, round: Vec<Fragment>) -> Trained {
        let (assemble_before, update_before) = (self.times.assemble_s, self.times.update_s);
        let t_assemble = Instant::now();
        let n_steps = self.opts.config.ppo.n_steps;
        let n_envs: usize = round.iter().map(|f| f.header.n_envs as usize).sum();
        let n_fragments = round.len().max(1);
        let current = self.ppo.policy_version();
        let lag_sum: f64 = round
            .iter()
            .map(|f| (current - f.header.msg.policy_version) as f64)
            .sum();
        let policy_lag_mean = lag_sum / n_fragments as f64;
        let (stats, samples, counts) = if self.opts.config.run.bench_collect_only {
            // Benchmark only: the fragments were received and validated; nothing is trained.
            let samples = round.iter().map(|f| f.records.len()).sum();
            self.ppo.skip_update_for_bench();
            for f in round {
                self.pool.push(f.records);
            }
            self.times.assemble_s += t_assemble.elapsed().as_secs_f64();
            (UpdateStats::skipped(), samples, OutcomeCounts::default())
        } else {
            // The last round's buffer, reused when the round has its shape (no allocation and
            // no page faults per update).
            let mut buffer = match self.buffer.take() {
                Some(b) if b.n_envs() == n_envs && b.n_steps() == n_steps => b,
                _ => RolloutBuffer::new(n_envs, n_steps),
            };
            let counts = self.assemble_round(&mut buffer, &round);
            self.times.assemble_s += t_assemble.elapsed().as_secs_f64();
            let stats = self.update_policy(&buffer);
            let samples = buffer.len();
            self.buffer = Some(buffer);
            for f in round {
                self.pool.push(f.records);
            }
            (stats, samples, counts)
        };
        Trained {
            stats,
            samples,
            policy_lag_mean,
            counts,
            assemble_s: self.times.assemble_s - assemble_before,
            update_s: self.times.update_s - update_before,
        }
    }

    /// Phase assemble: the round's records into `buffer` (values and log-probabilities by the
    /// current policy), then returns and advantages.
    fn assemble_round(&mut self, buffer: &mut RolloutBuffer, round: &[Fragment]) -> OutcomeCounts {
        let current = self.ppo.policy_version();
        let decoupled = self.opts.config.run.lagged_samples == LaggedSamples::Decoupled;
        let (params, two_core) = self.ppo.params_and_two_core();
        let fragments = round.iter().map(|f| FragmentRef {
            n_envs: f.header.n_envs as usize,
            records: &f.records,
            bootstrap: &f.header.bootstrap_obs,
            lagged: decoupled && f.header.msg.policy_version < current,
        });
        let counts = assemble(
            buffer,
            fragments,
            params,
            &mut self.scratch,
            &mut self.stats,
            two_core,
        );
        let c = &self.opts.config.ppo;
        buffer.compute_returns_and_advantages(c.gamma, c.gae_lambda);
        counts
    }

    /// Phase update: one PPO update on the assembled buffer.
    fn update_policy(&mut self, buffer: &RolloutBuffer) -> UpdateStats {
        let t_update = Instant::now();
        let stats = self.ppo.update(buffer);
        self.times.update_s += t_update.elapsed().as_secs_f64();
        stats
    }

    /// Phase broadcast: the new weights to the actors; every member owes its next fragment
    /// from now on. Returns when the wait for the next round began.
    fn broadcast(&mut self) -> Result<Instant, LearnerError> {
        let t_publish = Instant::now();
        self.publish_weights()?;
        self.times.publish_s += t_publish.elapsed().as_secs_f64();
        let wait_start = Instant::now();
        for m in self.roster.values_mut() {
            m.waiting_since = wait_start;
        }
        Ok(wait_start)
    }

    /// Hand this update's checkpoint to the writer thread (latest, and numbered every
    /// `run.checkpoint_every`), with the run's resume state: the episode statistics and the
    /// state each actor sent with its fragment of this update. An earlier write that failed is
    /// logged and counted, and training goes on: the file that failed still holds its
    /// previous, complete checkpoint.
    fn write_checkpoints(&mut self) -> Result<PathBuf, LearnerError> {
        let mut checkpoint = self.ppo.checkpoint(self.env_steps);
        self.drain_states()?;
        checkpoint.resume = quadgain_protocol::checkpoint::ResumeState {
            learner: super::states::encode_stats(&self.stats),
            actors: self.actor_states.of_round(&self.last_round),
        };
        let latest = RunDir::new(&self.opts.run_dir).latest_checkpoint();
        // The numbered file first: a kill between the two leaves `latest` one update behind
        // (that update is redone and its numbered file rewritten alike), never a `latest` whose
        // numbered copy is missing for good.
        let mut files = Vec::with_capacity(2);
        let u = self.ppo.policy_version();
        if u.is_multiple_of(self.opts.config.run.checkpoint_every) {
            files.push(RunDir::new(&self.opts.run_dir).numbered_checkpoint(u));
        }
        files.push(latest.clone());
        let failures = self
            .ckpt_writer
            .as_ref()
            .expect("the checkpoint writer lives until the run's last update")
            .submit(Job {
                checkpoint,
                paths: files,
            });
        for e in failures {
            self.checkpoint_failed(&e);
        }
        Ok(latest)
    }

    pub(super) fn checkpoint_failed(&mut self, e: &CheckpointError) {
        self.checkpoints_failed += 1;
        tracing::warn!(target: LOG_TARGET,
            failed = self.checkpoints_failed,
            "checkpoint not written: {e}; training goes on and the previous checkpoint stays \
             the latest good one (free space or fix the directory to resume from a newer one)"
        );
    }

    /// The episode outcomes of the monitoring window that ends with this update, if one does
    /// (every `ppo.monitor_window_updates` updates); the window restarts.
    fn take_window_if_due(&mut self) -> Option<crate::stats::WindowCounts> {
        self.ppo
            .policy_version()
            .is_multiple_of(self.opts.config.ppo.monitor_window_updates as u64)
            .then(|| self.stats.take_window())
    }

    /// Phase metrics: this update's line of `metrics.jsonl` (with the monitoring `window` that
    /// ended with it, if any) and its TensorBoard scalars (the I/O time counted from `t_io`,
    /// which the checkpoint hand-over began). Returns the update.
    fn write_metrics(
        &mut self,
        trained: &Trained,
        times: &RoundTimes,
        wait_s: f64,
        t_io: Instant,
        window: Option<crate::stats::WindowCounts>,
    ) -> Result<u64, LearnerError> {
        let train = &trained.stats;
        let counts = &trained.counts;
        let update = self.ppo.policy_version();
        let wall_s = self.start.elapsed().as_secs_f64();
        let line = MetricsLine {
            update,
            policy_version: update,
            env_steps: self.env_steps,
            wall_s,
            env_steps_per_s: self.env_steps as f64 / wall_s,
            samples: trained.samples,
            successes: counts.successes,
            deviations: counts.deviations,
            timeouts: counts.timeouts,
            window_successes: window.as_ref().map(|w| w.successes),
            window_deviations: window.as_ref().map(|w| w.deviations),
            window_timeouts: window.as_ref().map(|w| w.timeouts),
            mean_episode_reward: self.stats.ep_rew_mean(),
            mean_episode_length: self.stats.ep_len_mean(),
            entropy_loss: train.entropy_loss,
            explained_variance: train.explained_variance,
            value_loss: train.value_loss,
            policy_loss: train.policy_gradient_loss,
            approx_kl: train.approx_kl,
            clip_fraction: train.clip_fraction,
            learning_rate: train.learning_rate,
            std: train.std,
            grad_norm: train.grad_norm,
            actors_alive: self.roster.len(),
            fragments_rejected: self.rejected.total(),
            fragments_stale: self.fragments_stale,
            sequence_gaps: self.sequence_gaps,
            actors_stalled: self.actors_stalled,
            policy_lag_mean: trained.policy_lag_mean,
            ipc_latency_us_max: times.ipc_latency_us_max,
            wait_s,
            rollout_s: times.rollout_s,
            assemble_s: trained.assemble_s,
            update_s: trained.update_s,
            io_s: t_io.elapsed().as_secs_f64(),
        };
        let json = serde_json::to_string(&line).expect("metrics are plain numbers");
        let metrics_path = RunDir::new(&self.opts.run_dir).metrics();
        writeln!(self.metrics, "{json}").map_err(io_err(&metrics_path))?;
        self.tb
            .metrics(&serde_json::to_value(&line).expect("metrics are plain numbers"));
        self.times.io_s += t_io.elapsed().as_secs_f64();
        Ok(update)
    }

    /// Phase progress: the live line, or without one a log line per update.
    fn show_progress(&self, bar: &indicatif::ProgressBar, update: u64, trained: &Trained) {
        let train = &trained.stats;
        bar.set_position(self.env_steps);
        bar.set_message(format!(
            "update {update}, EV {:.2}",
            train.explained_variance
        ));
        // Under a live progress line the line says it all; without one, log every update.
        if self.opts.progress.is_none() {
            tracing::info!(target: LOG_TARGET,
                update,
                env_steps = self.env_steps,
                actors = self.roster.len(),
                ev = format!("{:.3}", train.explained_variance),
                update_s = format!("{:.2}", trained.update_s),
                "update done"
            );
        } else {
            tracing::debug!(target: LOG_TARGET, update, env_steps = self.env_steps, "update done");
        }
    }
}
