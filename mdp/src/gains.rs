//! The six controller gains, the action → gain map and validated construction.

pub use quadgain_protocol::action_map::GAIN_NAMES;
use quadgain_protocol::action_map::{GainRange, GainRanges, gains_of_action};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Gains of the cascaded P controller (SPEC 1.2), in the action order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// `Kpx`: velocity command per position error in x, 1/s.
    pub kpx: f64,
    /// `KpVx`: tilt command per velocity error in x, rad·s/m.
    pub kpvx: f64,
    /// `Kpθ`: rate command per attitude error, 1/s.
    pub kpth: f64,
    /// `Kpω`: thrust difference `T2 − T1` per rate error, N·s/rad.
    pub kpw: f64,
    /// `Kpy`: velocity command per position error in y, 1/s.
    pub kpy: f64,
    /// `KpVy`: collective thrust per velocity error in y, N·s/m.
    pub kpvy: f64,
}

/// Why a gain vector was rejected.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GainError {
    /// The list does not have exactly six entries.
    #[error(
        "expected 6 comma-separated gains KPX,KPVX,KPTH,KPW,KPY,KPVY, got {got} \
         (allowed ranges: {})",
        describe_ranges(&GainRanges::SPEC)
    )]
    WrongCount {
        /// Number of entries found.
        got: usize,
    },
    /// An entry does not parse as a number.
    #[error("gain {gain}: {text:?} is not a number (allowed range [{lo}, {hi}])")]
    NotANumber {
        /// Gain name, e.g. `kpvx`.
        gain: &'static str,
        /// The offending text.
        text: String,
        /// Lower end of the allowed range.
        lo: f64,
        /// Upper end of the allowed range.
        hi: f64,
    },
    /// An entry is NaN or infinite.
    #[error("gain {gain}: {value} is not finite (allowed range [{lo}, {hi}])")]
    NotFinite {
        /// Gain name.
        gain: &'static str,
        /// The offending value.
        value: f64,
        /// Lower end of the allowed range.
        lo: f64,
        /// Upper end of the allowed range.
        hi: f64,
    },
    /// An entry lies outside its range.
    #[error("gain {gain}: {value} is outside the allowed range [{lo}, {hi}]")]
    OutOfRange {
        /// Gain name.
        gain: &'static str,
        /// The offending value.
        value: f64,
        /// Lower end of the allowed range.
        lo: f64,
        /// Upper end of the allowed range.
        hi: f64,
    },
}

fn describe_ranges(ranges: &GainRanges) -> String {
    GAIN_NAMES
        .iter()
        .zip(ranges.to_array())
        .map(|(n, r)| format!("{n} [{}, {}]", r.lo, r.hi))
        .collect::<Vec<_>>()
        .join(", ")
}

impl Gains {
    /// Baseline controller: the gains of action 0 under the SPEC ranges,
    /// `[1.25, −0.3, 7.5, 13.0, 1.75, 10.0]`.
    pub fn baseline() -> Gains {
        Gains::from_action(&[0.0; 6])
    }

    /// Map an action (any real numbers) to gains with the SPEC ranges: clip each component to
    /// `[-1, 1]` (NaN → 0), then `gain = lo + (a + 1)/2 · (hi − lo)`.
    pub fn from_action(action: &[f64; 6]) -> Gains {
        Gains::from_action_in(action, &GainRanges::SPEC)
    }

    /// [`Gains::from_action`] with explicit ranges.
    pub fn from_action_in(action: &[f64; 6], ranges: &GainRanges) -> Gains {
        Gains::from_array(gains_of_action(action, ranges))
    }

    /// Validated construction: every value must be finite and inside its range of `ranges`.
    pub fn try_new(values: [f64; 6], ranges: &GainRanges) -> Result<Gains, GainError> {
        for ((&value, gain), GainRange { lo, hi }) in
            values.iter().zip(GAIN_NAMES).zip(ranges.to_array())
        {
            if !value.is_finite() {
                return Err(GainError::NotFinite {
                    gain,
                    value,
                    lo,
                    hi,
                });
            }
            if !(GainRange { lo, hi }).contains(value) {
                return Err(GainError::OutOfRange {
                    gain,
                    value,
                    lo,
                    hi,
                });
            }
        }
        Ok(Gains::from_array(values))
    }

    /// Parse `"KPX,KPVX,KPTH,KPW,KPY,KPVY"` (whitespace around entries allowed) and validate
    /// it with [`Gains::try_new`].
    pub fn parse_list(text: &str, ranges: &GainRanges) -> Result<Gains, GainError> {
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        if parts.len() != 6 {
            return Err(GainError::WrongCount { got: parts.len() });
        }
        let r = ranges.to_array();
        let mut values = [0.0; 6];
        for i in 0..6 {
            values[i] = parts[i].parse::<f64>().map_err(|_| GainError::NotANumber {
                gain: GAIN_NAMES[i],
                text: parts[i].to_string(),
                lo: r[i].lo,
                hi: r[i].hi,
            })?;
        }
        Gains::try_new(values, ranges)
    }

    /// Unchecked construction from the action-ordered array.
    pub fn from_array(g: [f64; 6]) -> Gains {
        Gains {
            kpx: g[0],
            kpvx: g[1],
            kpth: g[2],
            kpw: g[3],
            kpy: g[4],
            kpvy: g[5],
        }
    }

    /// The gains in the action order `[Kpx, KpVx, Kpθ, Kpω, Kpy, KpVy]`.
    pub fn to_array(&self) -> [f64; 6] {
        [
            self.kpx, self.kpvx, self.kpth, self.kpw, self.kpy, self.kpvy,
        ]
    }
}

impl Default for Gains {
    fn default() -> Self {
        Gains::baseline()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn baseline_is_spec() {
        assert_eq!(
            Gains::baseline().to_array(),
            [1.25, -0.3, 7.5, 13.0, 1.75, 10.0]
        );
    }

    #[test]
    fn action_endpoints_and_clipping() {
        let close = |got: [f64; 6], want: [f64; 6]| {
            for (g, w) in got.iter().zip(want) {
                assert!((g - w).abs() < 1e-15, "{got:?} vs {want:?}");
            }
        };
        // a = −1 gives lo exactly; a = +1 gives hi up to rounding of lo + (hi − lo).
        assert_eq!(
            Gains::from_action(&[-1.0; 6]).to_array(),
            [0.5, -0.5, 5.0, 10.0, 0.5, 5.0]
        );
        close(
            Gains::from_action(&[1.0; 6]).to_array(),
            [2.0, -0.1, 10.0, 16.0, 3.0, 15.0],
        );
        assert_eq!(
            Gains::from_action(&[-7.0; 6]),
            Gains::from_action(&[-1.0; 6])
        );
        assert_eq!(Gains::from_action(&[3.5; 6]), Gains::from_action(&[1.0; 6]));
        // lo + 0.75·(hi − lo) and lo + 0.25·(hi − lo), by hand.
        close(
            Gains::from_action(&[0.5, -0.5, 0.5, -0.5, 0.5, -0.5]).to_array(),
            [1.625, -0.4, 8.75, 11.5, 2.375, 7.5],
        );
        assert_eq!(Gains::from_action(&[f64::NAN; 6]), Gains::baseline());
        let inf = Gains::from_action(&[f64::INFINITY, f64::NEG_INFINITY, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!((inf.kpx, inf.kpvx), (2.0, -0.5));
    }

    #[test]
    fn try_new_accepts_range_ends() {
        let corner = [2.0, -0.5, 10.0, 10.0, 3.0, 15.0];
        assert_eq!(
            Gains::try_new(corner, &GainRanges::SPEC)
                .unwrap()
                .to_array(),
            corner
        );
    }

    #[test]
    fn try_new_rejects_with_name_value_range() {
        let mut v = Gains::baseline().to_array();
        v[1] = 0.2;
        let e = Gains::try_new(v, &GainRanges::SPEC).unwrap_err();
        assert_eq!(
            e,
            GainError::OutOfRange {
                gain: "kpvx",
                value: 0.2,
                lo: -0.5,
                hi: -0.1
            }
        );
        assert_eq!(
            e.to_string(),
            "gain kpvx: 0.2 is outside the allowed range [-0.5, -0.1]"
        );

        v = Gains::baseline().to_array();
        v[3] = f64::NAN;
        let e = Gains::try_new(v, &GainRanges::SPEC).unwrap_err();
        assert_eq!(
            e.to_string(),
            "gain kpw: NaN is not finite (allowed range [10, 16])"
        );
        v[3] = f64::INFINITY;
        assert!(matches!(
            Gains::try_new(v, &GainRanges::SPEC),
            Err(GainError::NotFinite { gain: "kpw", .. })
        ));
    }

    #[test]
    fn parse_list_errors() {
        let r = GainRanges::SPEC;
        assert_eq!(
            Gains::parse_list("1.25, -0.3,7.5,13,1.75,10", &r).unwrap(),
            Gains::baseline()
        );
        assert_eq!(
            Gains::parse_list("1,2,3", &r).unwrap_err(),
            GainError::WrongCount { got: 3 }
        );
        let e = Gains::parse_list("1.25,-0.3,abc,13,1.75,10", &r).unwrap_err();
        assert_eq!(
            e.to_string(),
            "gain kpth: \"abc\" is not a number (allowed range [5, 10])"
        );
        let e = Gains::parse_list("1.25,-0.3,7.5,13,1.75,inf", &r).unwrap_err();
        assert!(matches!(e, GainError::NotFinite { gain: "kpvy", .. }));
    }
}
