//! How an episode ended, and its one-byte wire form in [`crate::message::StepRecord::outcome`].

use serde::{Deserialize, Serialize};

/// How a step ended the episode, if it did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum Outcome {
    /// The episode goes on (wire code 0).
    #[default]
    None = 0,
    /// At the goal, slow enough, after the task's duration (wire code 1).
    Success = 1,
    /// More than 10 m from the reference (wire code 2).
    Deviation = 2,
    /// Past 1.2 × the expected time (wire code 3).
    Timeout = 3,
}

impl Outcome {
    /// `none`, `success`, `deviation` or `timeout`.
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::None => "none",
            Outcome::Success => "success",
            Outcome::Deviation => "deviation",
            Outcome::Timeout => "timeout",
        }
    }

    /// The wire code of this outcome.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The outcome of a wire code; `None` for a code no outcome has (a receiver rejects such
    /// a record as a bad field).
    pub const fn from_code(code: u8) -> Option<Outcome> {
        match code {
            0 => Some(Outcome::None),
            1 => Some(Outcome::Success),
            2 => Some(Outcome::Deviation),
            3 => Some(Outcome::Timeout),
            _ => None,
        }
    }

    /// Whether the outcome ends an episode (any but [`Outcome::None`]).
    pub const fn ends_episode(self) -> bool {
        !matches!(self, Outcome::None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_unknown_codes_are_none() {
        for o in [
            Outcome::None,
            Outcome::Success,
            Outcome::Deviation,
            Outcome::Timeout,
        ] {
            assert_eq!(Outcome::from_code(o.code()), Some(o));
        }
        assert_eq!(
            [
                Outcome::None,
                Outcome::Success,
                Outcome::Deviation,
                Outcome::Timeout
            ]
            .map(Outcome::code),
            [0, 1, 2, 3]
        );
        assert_eq!(Outcome::from_code(4), None);
        assert_eq!(Outcome::from_code(255), None);
    }
}
