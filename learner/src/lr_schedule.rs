//! Learning-rate schedules of `ppo.lr_schedule`: constant (the paper's) or linear decay to 0.

use serde::{Deserialize, Serialize};

/// How the Adam learning rate moves over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    /// `learning_rate` throughout (the paper's, SB3's default).
    #[default]
    Constant,
    /// SB3's `linear_schedule`: update `k` (0-based) of `n` uses
    /// `learning_rate · (1 − k/n)`, from the full rate down to `learning_rate/n` at the last.
    Linear,
}

impl LrSchedule {
    /// The learning rate of update `update` (0-based) of `n_updates`, starting at `base`.
    /// `Constant` returns `base` bit for bit; `Linear` never reaches 0 within the run and
    /// holds `base / n_updates` after it (a resumed run with a larger budget).
    pub fn rate(self, base: f64, update: u64, n_updates: u64) -> f64 {
        match self {
            LrSchedule::Constant => base,
            LrSchedule::Linear => {
                let n = n_updates.max(1);
                let k = update.min(n - 1);
                base * (1.0 - k as f64 / n as f64)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_is_the_base_rate_exactly() {
        for k in [0, 1, 39, 1000] {
            assert_eq!(
                LrSchedule::Constant.rate(3e-4, k, 40).to_bits(),
                3e-4f64.to_bits()
            );
        }
    }

    #[test]
    fn linear_falls_from_the_base_rate_by_one_nth_per_update() {
        // 4 updates: 1, 3/4, 1/2, 1/4 of the base rate (hand-derived), then held.
        let r: Vec<f64> = (0..6).map(|k| LrSchedule::Linear.rate(1.0, k, 4)).collect();
        assert_eq!(r, [1.0, 0.75, 0.5, 0.25, 0.25, 0.25]);
        assert_eq!(
            LrSchedule::Linear.rate(2.0, 0, 0),
            2.0,
            "n = 0 is treated as 1"
        );
    }

    #[test]
    fn parses_from_toml_names() {
        #[derive(Deserialize)]
        struct T {
            s: LrSchedule,
        }
        let t: T = toml::from_str("s = \"linear\"").expect("linear parses");
        assert_eq!(t.s, LrSchedule::Linear);
        assert!(toml::from_str::<T>("s = \"cosine\"").is_err());
    }
}
