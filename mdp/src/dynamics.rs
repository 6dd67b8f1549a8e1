//! Planar quadrotor rigid-body dynamics (SPEC 1.1) and the RK4 step that advances them.

use crate::params::QuadParams;
use crate::state::State;
use serde::{Deserialize, Serialize};

/// Control period and integration step, s (SPEC 1.1: one RK4 step per control update).
pub const DT_S: f64 = 0.01;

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

/// Time derivative of the body with the air moving at `air_m_s` (the drag acts on the
/// air-relative velocity, `−Cdv·(v − w)`); `air_m_s = (0, 0)` is [`derivative`].
pub fn derivative_in_wind(
    params: &QuadParams,
    state: &State,
    thrusts: &Thrusts,
    air_m_s: (f64, f64),
) -> State {
    let total = thrusts.t1_n + thrusts.t2_n;
    let (sin_th, cos_th) = (state.theta.sin(), state.theta.cos());
    State {
        px: state.vx,
        py: state.vy,
        theta: state.omega,
        vx: (-total * sin_th - params.drag_linear * (state.vx - air_m_s.0)) / params.mass_kg,
        vy: (total * cos_th - params.drag_linear * (state.vy - air_m_s.1)) / params.mass_kg
            - params.gravity_m_s2,
        omega: ((thrusts.t2_n - thrusts.t1_n) * params.arm_m - params.drag_angular * state.omega)
            / params.inertia_kg_m2,
    }
}

/// Rate of the rotor thrusts of a first-order lag, `(cmd − T)/τ`, N/s.
fn lag_rate(rotors: &Thrusts, command: &Thrusts, tau_s: f64) -> Thrusts {
    Thrusts {
        t1_n: (command.t1_n - rotors.t1_n) / tau_s,
        t2_n: (command.t2_n - rotors.t2_n) / tau_s,
    }
}

/// `a + h·b`, rotor by rotor.
fn thrusts_add_scaled(a: &Thrusts, h: f64, b: &Thrusts) -> Thrusts {
    Thrusts {
        t1_n: a.t1_n + h * b.t1_n,
        t2_n: a.t2_n + h * b.t2_n,
    }
}

/// One classic RK4 step of `dt_s` of the realistic plant (SPEC 5.2): the body in air moving at
/// `air_m_s`, and, when `rotor_tau_s > 0`, the two rotor thrusts as two more states following
/// `command` through `Ṫi = (Ti_cmd − Ti)/τ` (8 states; `command` and the air held over the
/// step). Returns the new body state and rotor thrusts. With `rotor_tau_s = 0` the rotors give
/// the command at once (`rotors` is ignored and the command is returned).
pub fn rk4_step_plant(
    params: &QuadParams,
    state: &State,
    rotors: &Thrusts,
    command: &Thrusts,
    rotor_tau_s: f64,
    air_m_s: (f64, f64),
    dt_s: f64,
) -> (State, Thrusts) {
    let combine = |a: f64, b: f64, c: f64, d: f64| a + 2.0 * b + 2.0 * c + d;
    if rotor_tau_s <= 0.0 {
        let f = |s: &State| derivative_in_wind(params, s, command, air_m_s);
        let k1 = f(state);
        let k2 = f(&state.add_scaled(dt_s / 2.0, &k1));
        let k3 = f(&state.add_scaled(dt_s / 2.0, &k2));
        let k4 = f(&state.add_scaled(dt_s, &k3));
        let slope = State {
            px: combine(k1.px, k2.px, k3.px, k4.px),
            py: combine(k1.py, k2.py, k3.py, k4.py),
            theta: combine(k1.theta, k2.theta, k3.theta, k4.theta),
            vx: combine(k1.vx, k2.vx, k3.vx, k4.vx),
            vy: combine(k1.vy, k2.vy, k3.vy, k4.vy),
            omega: combine(k1.omega, k2.omega, k3.omega, k4.omega),
        };
        return (state.add_scaled(dt_s / 6.0, &slope), *command);
    }
    let f = |s: &State, r: &Thrusts| {
        (
            derivative_in_wind(params, s, r, air_m_s),
            lag_rate(r, command, rotor_tau_s),
        )
    };
    let (k1, l1) = f(state, rotors);
    let (k2, l2) = f(
        &state.add_scaled(dt_s / 2.0, &k1),
        &thrusts_add_scaled(rotors, dt_s / 2.0, &l1),
    );
    let (k3, l3) = f(
        &state.add_scaled(dt_s / 2.0, &k2),
        &thrusts_add_scaled(rotors, dt_s / 2.0, &l2),
    );
    let (k4, l4) = f(
        &state.add_scaled(dt_s, &k3),
        &thrusts_add_scaled(rotors, dt_s, &l3),
    );
    let slope = State {
        px: combine(k1.px, k2.px, k3.px, k4.px),
        py: combine(k1.py, k2.py, k3.py, k4.py),
        theta: combine(k1.theta, k2.theta, k3.theta, k4.theta),
        vx: combine(k1.vx, k2.vx, k3.vx, k4.vx),
        vy: combine(k1.vy, k2.vy, k3.vy, k4.vy),
        omega: combine(k1.omega, k2.omega, k3.omega, k4.omega),
    };
    let rotor_slope = Thrusts {
        t1_n: combine(l1.t1_n, l2.t1_n, l3.t1_n, l4.t1_n),
        t2_n: combine(l1.t2_n, l2.t2_n, l3.t2_n, l4.t2_n),
    };
    (
        state.add_scaled(dt_s / 6.0, &slope),
        thrusts_add_scaled(rotors, dt_s / 6.0, &rotor_slope),
    )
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

    #[test]
    fn plant_step_without_lag_or_wind_is_the_spec_step() {
        let p = QuadParams::default();
        let s = State {
            px: 0.3,
            py: -0.2,
            theta: 0.1,
            vx: 0.5,
            vy: -0.4,
            omega: 0.7,
        };
        let cmd = Thrusts {
            t1_n: 11.0,
            t2_n: 13.5,
        };
        let (s1, r1) = rk4_step_plant(&p, &s, &hover_thrusts(&p), &cmd, 0.0, (0.0, 0.0), DT_S);
        assert_eq!(s1, rk4_step(&p, &s, &cmd, DT_S));
        assert_eq!(r1, cmd);
    }

    #[test]
    fn rotor_lag_step_response() {
        // Rotors at 0, command c held: T(t) = c·(1 − e^(−t/τ)). RK4 on this linear ODE gives
        // T_n = c·(1 − R^n) with R = 1 − z + z²/2 − z³/6 + z⁴/24, z = dt/τ (to rounding), and
        // |R^n − e^(−nz)| ≤ n·|R − e^(−z)| ≤ n·z⁵/120 against the analytic response.
        let p = QuadParams::default();
        let tau = 0.04;
        let z: f64 = DT_S / tau;
        let r = 1.0 - z + z * z / 2.0 - z.powi(3) / 6.0 + z.powi(4) / 24.0;
        let cmd = Thrusts {
            t1_n: 10.0,
            t2_n: 16.0,
        };
        let mut s = State::default();
        let mut rotors = Thrusts {
            t1_n: 0.0,
            t2_n: 0.0,
        };
        let mut max_err: f64 = 0.0;
        for n in 1..=40 {
            (s, rotors) = rk4_step_plant(&p, &s, &rotors, &cmd, tau, (0.0, 0.0), DT_S);
            let t = n as f64 * DT_S;
            for (got, c) in [(rotors.t1_n, cmd.t1_n), (rotors.t2_n, cmd.t2_n)] {
                let rk4 = c * (1.0 - r.powi(n));
                assert!((got - rk4).abs() < 1e-12, "n={n}: {got} vs RK4 {rk4}");
                let exact = c * (1.0 - (-t / tau).exp());
                let bound = c * n as f64 * z.powi(5) / 120.0;
                assert!((got - exact).abs() <= bound, "n={n}: {got} vs {exact}");
                max_err = max_err.max((got - exact).abs());
            }
        }
        assert!(max_err > 1e-7, "RK4 is not exact here: the bound is tight");
        // After 10 τ the rotors are at the command.
        assert!((rotors.t2_n - 16.0).abs() < 16.0 * 1e-4);
    }

    #[test]
    fn lagged_thrust_drives_the_body() {
        // From hover thrust, a larger command lifts the body more slowly than without lag.
        let p = QuadParams::default();
        let hover = hover_thrusts(&p);
        let up = Thrusts {
            t1_n: hover.t1_n + 2.0,
            t2_n: hover.t2_n + 2.0,
        };
        let (lag, rot) = rk4_step_plant(&p, &State::default(), &hover, &up, 0.04, (0.0, 0.0), DT_S);
        let direct = rk4_step(&p, &State::default(), &up, DT_S);
        assert!(
            lag.vy > 0.0 && lag.vy < direct.vy,
            "{} vs {}",
            lag.vy,
            direct.vy
        );
        assert!(rot.t1_n > hover.t1_n && rot.t1_n < up.t1_n);
    }

    #[test]
    fn wind_pushes_through_the_drag() {
        // At rest in air moving at (4, −2) m/s: v̇ = Cdv·w/m on top of the hover balance.
        let p = QuadParams::default();
        let d = derivative_in_wind(&p, &State::default(), &hover_thrusts(&p), (4.0, -2.0));
        assert_eq!(d.vx, 0.25 * 4.0 / 2.5);
        assert!((d.vy - 0.25 * -2.0 / 2.5).abs() < 1e-15);
        assert_eq!(d.omega, 0.0);
        // Moving with the air: no drag at all.
        let s = State {
            vx: 4.0,
            ..State::default()
        };
        let d = derivative_in_wind(&p, &s, &hover_thrusts(&p), (4.0, 0.0));
        assert_eq!(d.vx, 0.0);
    }
}
