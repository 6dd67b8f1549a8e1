//! Episode outcome counters (success / deviation / time-out) and returns per monitoring window.

use std::collections::VecDeque;

use quadgain_protocol::outcome::Outcome;
use serde::Serialize;

/// Episodes finished within one monitoring window (SPEC 2: 2 updates = 12 288 steps).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct WindowCounts {
    /// Episodes that ended at the goal.
    pub successes: u32,
    /// Episodes that ended more than 10 m off the reference.
    pub deviations: u32,
    /// Episodes that timed out.
    pub timeouts: u32,
    /// Episodes that ended some other way (truncations; none in SPEC's training task).
    pub other: u32,
    /// Sum of the finished episodes' returns.
    pub return_sum: f64,
    /// Sum of their lengths in steps.
    pub length_sum: u64,
}

impl WindowCounts {
    /// Episodes finished.
    pub fn episodes(&self) -> u32 {
        self.successes + self.deviations + self.timeouts + self.other
    }

    /// Mean episode return, `None` if no episode finished.
    pub fn mean_return(&self) -> Option<f64> {
        let n = self.episodes();
        (n > 0).then(|| self.return_sum / f64::from(n))
    }

    /// Mean episode length, `None` if no episode finished.
    pub fn mean_length(&self) -> Option<f64> {
        let n = self.episodes();
        (n > 0).then(|| self.length_sum as f64 / f64::from(n))
    }
}

/// Episode statistics: the open monitoring window, the totals, and the last 100 episodes
/// (SB3's `rollout/ep_rew_mean` and `ep_len_mean`).
/// Saved with every checkpoint (a resumed run's windows and means continue exactly).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct EpisodeStats {
    window: WindowCounts,
    total: WindowCounts,
    recent: VecDeque<(f64, u32)>,
}

/// Episodes kept for `ep_rew_mean` / `ep_len_mean`.
pub const RECENT_EPISODES: usize = 100;

impl Default for EpisodeStats {
    fn default() -> Self {
        Self::new()
    }
}

impl EpisodeStats {
    /// Empty counters.
    pub fn new() -> Self {
        Self {
            window: WindowCounts::default(),
            total: WindowCounts::default(),
            recent: VecDeque::with_capacity(RECENT_EPISODES),
        }
    }

    /// Records a finished episode; allocates nothing.
    pub fn record(&mut self, outcome: Outcome, episode_return: f64, length: u32) {
        for c in [&mut self.window, &mut self.total] {
            match outcome {
                Outcome::Success => c.successes += 1,
                Outcome::Deviation => c.deviations += 1,
                Outcome::Timeout => c.timeouts += 1,
                Outcome::None => c.other += 1,
            }
            c.return_sum += episode_return;
            c.length_sum += u64::from(length);
        }
        if self.recent.len() == RECENT_EPISODES {
            self.recent.pop_front();
        }
        self.recent.push_back((episode_return, length));
    }

    /// The open window's counts, without closing it.
    pub fn window(&self) -> &WindowCounts {
        &self.window
    }

    /// Closes the window: returns its counts and starts a new one.
    pub fn take_window(&mut self) -> WindowCounts {
        std::mem::take(&mut self.window)
    }

    /// Counts since the start.
    pub fn total(&self) -> &WindowCounts {
        &self.total
    }

    /// Mean return of the last 100 episodes, `None` before the first.
    pub fn ep_rew_mean(&self) -> Option<f64> {
        (!self.recent.is_empty())
            .then(|| self.recent.iter().map(|e| e.0).sum::<f64>() / self.recent.len() as f64)
    }

    /// Mean length of the last 100 episodes, `None` before the first.
    pub fn ep_len_mean(&self) -> Option<f64> {
        (!self.recent.is_empty()).then(|| {
            self.recent.iter().map(|e| f64::from(e.1)).sum::<f64>() / self.recent.len() as f64
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_totals_and_recent() {
        let mut s = EpisodeStats::new();
        s.record(Outcome::Success, 10.0, 300);
        s.record(Outcome::Deviation, -5.0, 100);
        s.record(Outcome::Timeout, -1.0, 600);
        let w = s.take_window();
        assert_eq!(
            (w.successes, w.deviations, w.timeouts, w.episodes()),
            (1, 1, 1, 3)
        );
        assert_eq!(w.mean_return(), Some(4.0 / 3.0));
        assert_eq!(w.mean_length(), Some(1000.0 / 3.0));
        assert_eq!(s.window().episodes(), 0);
        assert_eq!(s.window().mean_return(), None);
        for _ in 0..150 {
            s.record(Outcome::Success, 2.0, 10);
        }
        assert_eq!(s.total().episodes(), 153);
        assert_eq!(s.total().successes, 151);
        // Only the last 100 count: all (2.0, 10).
        assert_eq!(s.ep_rew_mean(), Some(2.0));
        assert_eq!(s.ep_len_mean(), Some(10.0));
    }
}
