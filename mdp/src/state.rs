//! The plant state vector `[px, py, θ, vx, vy, ω]` (SPEC 1.1) that the dynamics, the sensors
//! and the controller share.

use serde::{Deserialize, Serialize};

/// Plant state `s = [px, py, θ, vx, vy, ω]`, SI units. Also used for its time derivative
/// (each field then in its unit per second).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct State {
    /// Horizontal position, m.
    pub px: f64,
    /// Vertical position (up), m.
    pub py: f64,
    /// Tilt angle, rad (positive tilts the thrust towards −x).
    pub theta: f64,
    /// Horizontal velocity, m/s.
    pub vx: f64,
    /// Vertical velocity, m/s.
    pub vy: f64,
    /// Angular rate, rad/s.
    pub omega: f64,
}

impl State {
    /// At rest, level, at `(x, y)` m.
    pub fn hover_at(x: f64, y: f64) -> State {
        State {
            px: x,
            py: y,
            ..State::default()
        }
    }

    /// `[px, py, θ, vx, vy, ω]`.
    pub fn to_array(&self) -> [f64; 6] {
        [self.px, self.py, self.theta, self.vx, self.vy, self.omega]
    }

    /// From `[px, py, θ, vx, vy, ω]`.
    pub fn from_array(s: [f64; 6]) -> State {
        State {
            px: s[0],
            py: s[1],
            theta: s[2],
            vx: s[3],
            vy: s[4],
            omega: s[5],
        }
    }

    /// `self + h·rate`, field by field.
    pub(crate) fn add_scaled(&self, h: f64, rate: &State) -> State {
        State {
            px: self.px + h * rate.px,
            py: self.py + h * rate.py,
            theta: self.theta + h * rate.theta,
            vx: self.vx + h * rate.vx,
            vy: self.vy + h * rate.vy,
            omega: self.omega + h * rate.omega,
        }
    }
}
