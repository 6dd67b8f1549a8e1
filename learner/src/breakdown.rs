//! Where a run's wall time goes — start-up, waiting for rollouts, values and GAE, PPO updates,
//! weight broadcasts, checkpoint and metrics I/O — and the IPC latencies, for the end-of-run
//! report and `metrics.jsonl`.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Latency samples in µs, in bounded memory whatever the run's length: an HDR histogram with
/// 3 significant digits (values below 2048 µs are exact, larger ones within 0.1 %), from 1 µs to
/// one hour (longer ones are clamped there).
#[derive(Debug, Clone)]
pub struct Latencies(Histogram<u64>);

impl Default for Latencies {
    fn default() -> Self {
        Self(
            Histogram::new_with_bounds(1, 3_600_000_000, 3)
                .expect("1 ≤ low, high ≥ 2·low and 3 significant digits are valid bounds"),
        )
    }
}

impl Latencies {
    /// Record one latency, µs (rounded to whole µs; below 1 µs counts as 1 µs).
    pub fn record(&mut self, us: f64) {
        let v = if us.is_finite() {
            us.round() as u64
        } else {
            u64::MAX
        };
        self.0.saturating_record(v.max(1));
    }

    /// Number of samples.
    pub fn len(&self) -> u64 {
        self.0.len()
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The `p`-th percentile (0..=100, nearest rank), µs; NaN when empty.
    pub fn percentile(&self, p: f64) -> f64 {
        if self.0.is_empty() {
            return f64::NAN;
        }
        self.0.value_at_quantile(p / 100.0) as f64
    }
}

/// Accumulated seconds per phase of the learner's loop, and IPC latency samples.
#[derive(Debug, Clone, Default)]
pub struct Breakdown {
    /// Process start to ready (services created, first weights out).
    pub startup_s: f64,
    /// Waiting for fragments (actors collecting, plus anything else they wait on).
    pub wait_s: f64,
    /// Of the waiting: the slowest actor's collection time per update (the critical path).
    pub rollout_s: f64,
    /// Values, bootstrap values and GAE.
    pub assemble_s: f64,
    /// PPO epochs.
    pub update_s: f64,
    /// Weight broadcasts.
    pub publish_s: f64,
    /// Checkpoints and metrics lines.
    pub io_s: f64,
    /// Fragment latencies (actor send → learner receipt), µs.
    pub fragment_latency_us: Latencies,
    /// Weight latencies (learner send → actor pickup), µs, as reported by actors.
    pub weights_latency_us: Latencies,
}

/// The `p`-th percentile (0..=100, nearest rank) of `xs`; NaN when empty.
pub fn percentile(xs: &[f64], p: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}

/// The breakdown as written into the learner's summary (and read back from it to print).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BreakdownSummary {
    /// Wall time of the learner process, s.
    pub wall_s: f64,
    /// See [`Breakdown`].
    pub startup_s: f64,
    /// See [`Breakdown`].
    pub wait_s: f64,
    /// See [`Breakdown`].
    pub rollout_s: f64,
    /// See [`Breakdown`].
    pub assemble_s: f64,
    /// See [`Breakdown`].
    pub update_s: f64,
    /// See [`Breakdown`].
    pub publish_s: f64,
    /// See [`Breakdown`].
    pub io_s: f64,
    /// Wall time in none of the phases (shutdown, housekeeping), s.
    pub other_s: f64,
    /// Fragment latency p50, µs.
    pub fragment_latency_p50_us: f64,
    /// Fragment latency p99, µs.
    pub fragment_latency_p99_us: f64,
    /// Weights latency p50, µs.
    pub weights_latency_p50_us: f64,
    /// Weights latency p99, µs.
    pub weights_latency_p99_us: f64,
    /// Share of the wall time spent in IPC on the critical path, %: one fragment and one
    /// weights latency (p50) per update, but never more than the learner waited for fragments
    /// (an async fragment in transit, or queued, while the learner updates costs it nothing;
    /// its latency is mostly that queueing).
    pub ipc_share_pct: f64,
}

impl Breakdown {
    /// Totals for a run of `wall_s` seconds; `updates` weight broadcasts were on the critical
    /// path once each, and so was one fragment latency per update, within the time the learner
    /// waited for fragments (see [`BreakdownSummary::ipc_share_pct`]).
    pub fn summary(&self, wall_s: f64, updates: u64) -> BreakdownSummary {
        let phases = self.startup_s
            + self.wait_s
            + self.assemble_s
            + self.update_s
            + self.publish_s
            + self.io_s;
        let per = |xs: &Latencies| xs.percentile(50.0);
        let ipc_s = ((per(&self.fragment_latency_us).max(0.0)
            + per(&self.weights_latency_us).max(0.0))
            * 1e-6
            * updates as f64)
            .min(self.wait_s);
        BreakdownSummary {
            wall_s,
            startup_s: self.startup_s,
            wait_s: self.wait_s,
            rollout_s: self.rollout_s,
            assemble_s: self.assemble_s,
            update_s: self.update_s,
            publish_s: self.publish_s,
            io_s: self.io_s,
            other_s: (wall_s - phases).max(0.0),
            fragment_latency_p50_us: self.fragment_latency_us.percentile(50.0),
            fragment_latency_p99_us: self.fragment_latency_us.percentile(99.0),
            weights_latency_p50_us: self.weights_latency_us.percentile(50.0),
            weights_latency_p99_us: self.weights_latency_us.percentile(99.0),
            ipc_share_pct: if wall_s > 0.0 {
                100.0 * ipc_s / wall_s
            } else {
                0.0
            },
        }
    }
}

impl BreakdownSummary {
    /// A table for people, one phase per line with its share of the wall time.
    pub fn table(&self) -> String {
        let pct = |s: f64| 100.0 * s / self.wall_s.max(1e-9);
        let mut out = format!("where the learner's {:.2} s went:\n", self.wall_s);
        for (name, s) in [
            ("process start-up", self.startup_s),
            ("waiting for fragments", self.wait_s),
            ("  of which rollout (slowest actor)", self.rollout_s),
            ("values + GAE", self.assemble_s),
            ("PPO update", self.update_s),
            ("weight broadcast", self.publish_s),
            ("checkpoints + metrics I/O", self.io_s),
            ("other (shutdown, housekeeping)", self.other_s),
        ] {
            out += &format!("  {name:<36} {s:>8.3} s {:>6.1} %\n", pct(s));
        }
        out += &format!(
            "  IPC latency: fragments p50 {:.0} µs, p99 {:.0} µs; weights p50 {:.0} µs, p99 {:.0} µs; {:.3} % of the run\n",
            self.fragment_latency_p50_us,
            self.fragment_latency_p99_us,
            self.weights_latency_p50_us,
            self.weights_latency_p99_us,
            self.ipc_share_pct
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_percentiles_match_the_nearest_rank_in_bounded_memory() {
        let mut l = Latencies::default();
        assert!(l.percentile(50.0).is_nan() && l.is_empty());
        for x in 1..=100 {
            l.record(f64::from(x));
        }
        assert_eq!(l.percentile(50.0), 50.0);
        assert_eq!(l.percentile(99.0), 99.0);
        assert_eq!(l.percentile(100.0), 100.0);
        // Large values within the histogram's 3 significant digits.
        let mut big = Latencies::default();
        big.record(123_456.0);
        let got = big.percentile(50.0);
        assert!((got - 123_456.0).abs() / 123_456.0 < 1e-3, "{got}");
        // A million samples take no more memory than one: the counts array is fixed.
        let before = std::mem::size_of_val(&l) + l.0.distinct_values() * 8;
        for i in 0..1_000_000u32 {
            l.record(f64::from(i % 5000));
        }
        assert_eq!(l.len(), 1_000_100);
        assert_eq!(
            std::mem::size_of_val(&l) + l.0.distinct_values() * 8,
            before
        );
        // Non-finite or sub-µs samples do not panic.
        l.record(f64::NAN);
        l.record(-3.0);
        l.record(1e30);
        assert_eq!(l.len(), 1_000_103);
    }

    #[test]
    fn percentiles_use_the_nearest_rank() {
        let xs: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&xs, 50.0), 50.0);
        assert_eq!(percentile(&xs, 99.0), 99.0);
        assert_eq!(percentile(&xs, 100.0), 100.0);
        assert_eq!(percentile(&[3.0, 1.0, 2.0], 50.0), 2.0);
        assert!(percentile(&[], 50.0).is_nan());
    }

    #[test]
    fn phases_and_other_add_up_to_the_wall_time() {
        let b = Breakdown {
            startup_s: 0.1,
            wait_s: 1.0,
            rollout_s: 0.8,
            assemble_s: 0.2,
            update_s: 3.0,
            publish_s: 0.01,
            io_s: 0.09,
            fragment_latency_us: Latencies::default(),
            weights_latency_us: Latencies::default(),
        };
        let mut b = b;
        b.fragment_latency_us.record(20.0);
        b.fragment_latency_us.record(30.0);
        b.weights_latency_us.record(40.0);
        let s = b.summary(5.0, 40);
        let sum = s.startup_s + s.wait_s + s.assemble_s + s.update_s + s.publish_s + s.io_s;
        assert!((sum + s.other_s - 5.0).abs() < 1e-12);
        // IPC on the critical path: (20 + 40) µs × 40 updates = 2.4 ms of 5 s.
        assert!(
            (s.ipc_share_pct - 0.048).abs() < 1e-9,
            "{}",
            s.ipc_share_pct
        );
        assert!(s.table().contains("PPO update"));
        // Async: fragments queue ~50 ms while the learner updates, which waited 0.04 s in all:
        // the IPC on its critical path is at most those 0.04 s (0.8 % of 5 s), not 40 × 50 ms.
        let mut queued = Breakdown { wait_s: 0.04, ..b };
        queued.fragment_latency_us = Latencies::default();
        queued.fragment_latency_us.record(50_000.0);
        let s = queued.summary(5.0, 40);
        assert!((s.ipc_share_pct - 0.8).abs() < 1e-9, "{}", s.ipc_share_pct);
    }
}
