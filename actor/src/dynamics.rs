//! Planar quadrotor rigid-body dynamics (SPEC 1.1) and the RK4 step that advances them.

use crate::params::QuadParams;
use serde::{Deserialize, Serialize};

/// Control period and integration step, s (SPEC 1.1: one RK4 step per control update).
pub const DT_S: f64 = 0.01;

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
    fn add_scaled(&self, h: f64, rate: &State) -> State {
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

/// Rotor thrusts, N, already clamped to the rotor limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Thrusts {
    /// Rotor 1 (at −l along the body axis), N.
    pub t1_n: f64,
    /// Rotor 2 (at +l), N.
    pub t2_n: f64,
}

/// Time derivative of `state` under constant `thrusts` (SPEC 1.1, drag opposing motion,
/// `ω̇` divided by the inertia).
pub fn derivative(params: &QuadParams, state: &State, thrusts: &Thrusts) -> State {
    let total = thrusts.t1_n + thrusts.t2_n;
    let (sin_th, cos_th) = (state.theta.sin(), state.theta.cos());
    State {
        px: state.vx,
        py: state.vy,
        theta: state.omega,
        vx: (-total * sin_th - params.drag_linear * state.vx) / params.mass_kg,
        vy: (total * cos_th - params.drag_linear * state.vy) / params.mass_kg - params.gravity_m_s2,
        omega: ((thrusts.t2_n - thrusts.t1_n) * params.arm_m - params.drag_angular * state.omega)
            / params.inertia_kg_m2,
    }
}

/// One classic fourth-order Runge–Kutta step of `dt_s` seconds with `thrusts` held.
pub fn rk4_step(params: &QuadParams, state: &State, thrusts: &Thrusts, dt_s: f64) -> State {
    let k1 = derivative(params, state, thrusts);
    let k2 = derivative(params, &state.add_scaled(dt_s / 2.0, &k1), thrusts);
    let k3 = derivative(params, &state.add_scaled(dt_s / 2.0, &k2), thrusts);
    let k4 = derivative(params, &state.add_scaled(dt_s, &k3), thrusts);
    let combine = |a: f64, b: f64, c: f64, d: f64| a + 2.0 * b + 2.0 * c + d;
    let slope = State {
        px: combine(k1.px, k2.px, k3.px, k4.px),
        py: combine(k1.py, k2.py, k3.py, k4.py),
        theta: combine(k1.theta, k2.theta, k3.theta, k4.theta),
        vx: combine(k1.vx, k2.vx, k3.vx, k4.vx),
        vy: combine(k1.vy, k2.vy, k3.vy, k4.vy),
        omega: combine(k1.omega, k2.omega, k3.omega, k4.omega),
    };
    state.add_scaled(dt_s / 6.0, &slope)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hover_thrusts(p: &QuadParams) -> Thrusts {
        let half = p.hover_thrust_n() / 2.0;
        Thrusts {
            t1_n: half,
            t2_n: half,
        }
    }

    #[test]
    fn hover_is_an_equilibrium() {
        let p = QuadParams::default();
        let s = State::hover_at(0.3, -2.0);
        let d = derivative(&p, &s, &hover_thrusts(&p));
        assert_eq!(d.to_array(), [0.0; 6]);
        assert_eq!(rk4_step(&p, &s, &hover_thrusts(&p), DT_S), s);
    }

    #[test]
    fn free_fall_is_exact() {
        // No thrust and no drag: y(t) = −g t²/2 and RK4 integrates a quadratic exactly.
        let p = QuadParams {
            drag_linear: 0.0,
            ..QuadParams::default()
        };
        let zero = Thrusts {
            t1_n: 0.0,
            t2_n: 0.0,
        };
        let s = rk4_step(&p, &State::default(), &zero, 0.1);
        assert!((s.py + 9.807 * 0.01 / 2.0).abs() < 1e-15);
        assert!((s.vy + 0.9807).abs() < 1e-15);
    }

    #[test]
    fn drag_decays_velocity_like_an_exponential() {
        // Level, hover thrust, vx0 = 1: vx(t) = exp(−Cdv t / m); RK4 error is O(h⁵) per step.
        let p = QuadParams::default();
        let mut s = State {
            vx: 1.0,
            ..State::default()
        };
        for _ in 0..100 {
            s = rk4_step(&p, &s, &hover_thrusts(&p), DT_S);
        }
        let exact = (-0.25_f64 * 1.0 / 2.5).exp();
        assert!((s.vx - exact).abs() < 1e-12, "{} vs {exact}", s.vx);
    }

    #[test]
    fn differential_thrust_spins_up() {
        let p = QuadParams::default();
        let t = Thrusts {
            t1_n: 10.0,
            t2_n: 12.0,
        };
        let d = derivative(&p, &State::default(), &t);
        assert_eq!(d.omega, 2.0); // (12 − 10)·1 m / 1 kg·m²
    }
}
