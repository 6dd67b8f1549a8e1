//! The action ↔ gain map of SPEC 1.3: the six gains' names and ranges, the clip of an action
//! component, the linear map onto a range and its inverse. The MDP's `Gains`, the tuner's
//! normalised points and the learner's warm start all use these.

use serde::{Deserialize, Serialize};

/// Names of the gains in the action order, as used in messages and on the command line.
pub const GAIN_NAMES: [&str; 6] = ["kpx", "kpvx", "kpth", "kpw", "kpy", "kpvy"];

/// Closed interval `[lo, hi]` of one gain; `lo` is reached at action −1, `hi` at +1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GainRange {
    /// Gain at action −1, in the gain's unit.
    pub lo: f64,
    /// Gain at action +1, in the gain's unit.
    pub hi: f64,
}

impl GainRange {
    /// Whether `value` lies in `[lo, hi]` (false for NaN).
    pub fn contains(&self, value: f64) -> bool {
        self.lo <= value && value <= self.hi
    }

    /// Linear map of an action component: `lo + (a + 1)/2 · (hi − lo)`; `a` is not clipped here.
    pub fn map(&self, a: f64) -> f64 {
        self.lo + (a + 1.0) / 2.0 * (self.hi - self.lo)
    }

    /// The inverse of [`GainRange::map`]: the action component of gain `g`,
    /// `2·(g − lo)/(hi − lo) − 1` (not clipped; inside the range it lies in `[−1, 1]`).
    pub fn unmap(&self, g: f64) -> f64 {
        2.0 * (g - self.lo) / (self.hi - self.lo) - 1.0
    }
}

/// Range of each of the six gains the action maps onto (SPEC 1.3).
///
/// `Default` is the SPEC table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GainRanges {
    /// Position gain `Kpx`, 1/s. Default: [0.5, 2.0].
    pub kpx: GainRange,
    /// Horizontal velocity gain `KpVx`, rad·s/m (negative: a positive tilt θ accelerates towards −x). Default: [−0.5, −0.1].
    pub kpvx: GainRange,
    /// Attitude gain `Kpθ`, 1/s. Default: [5.0, 10.0].
    pub kpth: GainRange,
    /// Rate gain `Kpω`, N·s/rad (thrust difference per rate error). Default: [10.0, 16.0].
    pub kpw: GainRange,
    /// Vertical position gain `Kpy`, 1/s. Default: [0.5, 3.0].
    pub kpy: GainRange,
    /// Vertical velocity gain `KpVy`, N·s/m (collective thrust per velocity error). Default: [5.0, 15.0].
    pub kpvy: GainRange,
}

impl GainRanges {
    /// The SPEC 1.3 table.
    pub const SPEC: GainRanges = GainRanges {
        kpx: GainRange { lo: 0.5, hi: 2.0 },
        kpvx: GainRange { lo: -0.5, hi: -0.1 },
        kpth: GainRange { lo: 5.0, hi: 10.0 },
        kpw: GainRange { lo: 10.0, hi: 16.0 },
        kpy: GainRange { lo: 0.5, hi: 3.0 },
        kpvy: GainRange { lo: 5.0, hi: 15.0 },
    };

    /// The six ranges in the action order `[Kpx, KpVx, Kpθ, Kpω, Kpy, KpVy]`.
    pub fn to_array(&self) -> [GainRange; 6] {
        [
            self.kpx, self.kpvx, self.kpth, self.kpw, self.kpy, self.kpvy,
        ]
    }
}

impl Default for GainRanges {
    fn default() -> Self {
        Self::SPEC
    }
}

/// Clip one action component to `[-1, 1]`; NaN becomes 0 (the baseline), so a faulty
/// policy output cannot poison the plant state.
pub fn clip_action(a: f64) -> f64 {
    if a.is_nan() { 0.0 } else { a.clamp(-1.0, 1.0) }
}

/// The action of `gains` (action order) under `ranges`: [`GainRange::unmap`] per component.
pub fn action_of_gains(gains: &[f64; 6], ranges: &GainRanges) -> [f64; 6] {
    let r = ranges.to_array();
    std::array::from_fn(|i| r[i].unmap(gains[i]))
}

/// The gains (action order) of `action` under `ranges`: each component clipped with
/// [`clip_action`], then [`GainRange::map`].
pub fn gains_of_action(action: &[f64; 6], ranges: &GainRanges) -> [f64; 6] {
    let r = ranges.to_array();
    std::array::from_fn(|i| r[i].map(clip_action(action[i])))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_map_and_contains() {
        let r = GainRange { lo: 10.0, hi: 16.0 };
        assert_eq!(r.map(-1.0), 10.0);
        assert_eq!(r.map(0.0), 13.0);
        assert_eq!(r.map(1.0), 16.0);
        assert_eq!(
            (r.unmap(10.0), r.unmap(13.0), r.unmap(16.0)),
            (-1.0, 0.0, 1.0)
        );
        assert!(r.contains(10.0) && r.contains(16.0));
        assert!(!r.contains(16.000001) && !r.contains(f64::NAN));
    }

    #[test]
    fn the_map_clips_and_inverts() {
        let s = GainRanges::SPEC;
        assert_eq!(
            gains_of_action(&[0.0; 6], &s),
            [1.25, -0.3, 7.5, 13.0, 1.75, 10.0]
        );
        assert_eq!(
            gains_of_action(&[9.0, -9.0, f64::NAN, 1.0, -1.0, f64::INFINITY], &s),
            [2.0, -0.5, 7.5, 16.0, 0.5, 15.0]
        );
        let corner = [2.0, -0.5, 10.0, 10.0, 3.0, 15.0];
        assert_eq!(
            action_of_gains(&corner, &s),
            [1.0, -1.0, 1.0, -1.0, 1.0, 1.0]
        );
        assert_eq!(gains_of_action(&action_of_gains(&corner, &s), &s), corner);
    }
}
