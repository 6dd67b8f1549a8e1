//! The cascaded P controller of SPEC 1.2: rotor thrusts and the observation vector it exposes.

use crate::dynamics::Thrusts;
use crate::gains::Gains;
use crate::params::QuadParams;
use crate::state::State;
use crate::task::Reference;

/// Largest tilt the outer loop may command, rad.
pub const MAX_TILT_CMD_RAD: f64 = 0.6;

/// Smallest `cos θ` used by the tilt compensation of the collective thrust.
pub const MIN_TILT_COMPENSATION_COS: f64 = 0.5;

/// The six loop errors `[e_x, e_vx, e_θ, e_ω, e_y, e_vy]` — the observation of SPEC 1.3
/// (m, m/s, rad, rad/s, m, m/s).
pub fn observation(state: &State, reference: &Reference, gains: &Gains) -> [f64; 6] {
    let e_x = reference.x_m - state.px;
    let e_y = reference.y_m - state.py;
    let e_vx = gains.kpx * e_x + reference.vx_m_s - state.vx;
    let e_vy = gains.kpy * e_y + reference.vy_m_s - state.vy;
    let theta_cmd = (gains.kpvx * e_vx).clamp(-MAX_TILT_CMD_RAD, MAX_TILT_CMD_RAD);
    let e_theta = theta_cmd - state.theta;
    let e_omega = gains.kpth * e_theta - state.omega;
    [e_x, e_vx, e_theta, e_omega, e_y, e_vy]
}

/// Rotor thrusts from the loop errors `errors` (as returned by [`observation`]) and the
/// current tilt: `T = (m·g + KpVy·e_vy)/max(cos θ, 0.5)`, `T2 − T1 = Kpω·e_ω`, each rotor
/// clamped to `[0, rotor_max_factor·m·g]` N.
pub fn thrusts_from_errors(
    params: &QuadParams,
    theta_rad: f64,
    errors: &[f64; 6],
    gains: &Gains,
) -> Thrusts {
    let (e_omega, e_vy) = (errors[3], errors[5]);
    let diff = gains.kpw * e_omega;
    let total = (params.hover_thrust_n() + gains.kpvy * e_vy)
        / theta_rad.cos().max(MIN_TILT_COMPENSATION_COS);
    let max = params.rotor_max_n();
    Thrusts {
        t1_n: ((total - diff) / 2.0).clamp(0.0, max),
        t2_n: ((total + diff) / 2.0).clamp(0.0, max),
    }
}

/// Rotor thrusts, N, of the cascaded controller at `state` tracking `reference` with `gains`.
pub fn thrusts(
    params: &QuadParams,
    state: &State,
    reference: &Reference,
    gains: &Gains,
) -> Thrusts {
    let errors = observation(state, reference, gains);
    thrusts_from_errors(params, state.theta, &errors, gains)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_the_reference_it_hovers() {
        let p = QuadParams::default();
        let s = State::hover_at(1.0, 2.0);
        let r = Reference {
            x_m: 1.0,
            y_m: 2.0,
            vx_m_s: 0.0,
            vy_m_s: 0.0,
        };
        let g = Gains::baseline();
        assert_eq!(observation(&s, &r, &g), [0.0; 6]);
        let t = thrusts(&p, &s, &r, &g);
        assert_eq!(
            (t.t1_n, t.t2_n),
            (p.hover_thrust_n() / 2.0, p.hover_thrust_n() / 2.0)
        );
    }

    #[test]
    fn hand_derived_unit_step() {
        // Step of (1, 1) m from hover, baseline gains:
        // e_vx = 1.25, θ_cmd = −0.375, e_θ = −0.375, e_ω = −2.8125, e_vy = 1.75;
        // T = 24.5175 + 17.5 = 42.0175, T2 − T1 = 13·(−2.8125) = −36.5625
        // ⇒ T1 = 39.29 → clamped to m·g = 24.5175, T2 = 2.7275.
        let p = QuadParams::default();
        let s = State::default();
        let r = Reference {
            x_m: 1.0,
            y_m: 1.0,
            vx_m_s: 0.0,
            vy_m_s: 0.0,
        };
        let g = Gains::baseline();
        assert_eq!(
            observation(&s, &r, &g),
            [1.0, 1.25, -0.375, -2.8125, 1.0, 1.75]
        );
        let t = thrusts(&p, &s, &r, &g);
        assert_eq!(t.t1_n, p.hover_thrust_n()); // 2.5·9.807 in f64
        assert!((t.t2_n - 2.7275).abs() < 1e-12, "{}", t.t2_n);
    }

    #[test]
    fn tilt_command_saturates_and_compensation_floors() {
        let p = QuadParams::default();
        let s = State {
            theta: 1.2,
            ..State::default()
        }; // cos 1.2 ≈ 0.362 < 0.5
        let r = Reference {
            x_m: -100.0,
            y_m: 0.0,
            vx_m_s: 0.0,
            vy_m_s: 0.0,
        };
        let g = Gains::baseline();
        let o = observation(&s, &r, &g);
        assert_eq!(o[2], 0.6 - 1.2); // θ_cmd = +0.6 (clamped) minus θ
        // Pure collective part: with e_ω forced to 0, T = m·g/0.5 split evenly.
        let t = thrusts_from_errors(&p, s.theta, &[0.0; 6], &g);
        assert_eq!(t.t1_n, p.hover_thrust_n());
        assert_eq!(t.t2_n, p.hover_thrust_n());
    }

    #[test]
    fn thrust_limit_clamps_each_rotor() {
        // The hand-derived unit step above with rotor_max 0.8: T1 = 39.29 N is clamped to
        // 0.8·m·g = 19.614 N, T2 = 2.7275 N is inside; a large negative command clamps at 0.
        let p = QuadParams {
            rotor_max_factor: 0.8,
            ..QuadParams::default()
        };
        let r = Reference {
            x_m: 1.0,
            y_m: 1.0,
            vx_m_s: 0.0,
            vy_m_s: 0.0,
        };
        let t = thrusts(&p, &State::default(), &r, &Gains::baseline());
        assert_eq!(t.t1_n, 0.8 * 2.5 * 9.807);
        assert!((t.t2_n - 2.7275).abs() < 1e-12, "{}", t.t2_n);
        let down = Reference {
            y_m: -100.0,
            ..Reference::default()
        };
        let t = thrusts(&p, &State::default(), &down, &Gains::baseline());
        assert_eq!((t.t1_n, t.t2_n), (0.0, 0.0));
    }
}
