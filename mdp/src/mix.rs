//! SPEC 5.3's training distribution "mix": every episode a freshly drawn step, waypoint track
//! or Lissajous curve from the origin, with a time-limit horizon of duration + 2 s.

use crate::dynamics::DT_S;
use crate::noise::{Stream, stream_rng};
use crate::task::{Profile, Task};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI};

/// Largest reference speed a drawn track may have, m/s.
pub const MAX_SPEED_M_S: f64 = 3.0;
/// Largest reference acceleration a drawn track may have, m/s².
pub const MAX_ACCEL_M_S2: f64 = 3.0;
/// Time the horizon extends past a track's duration, s.
pub const HORIZON_EXTRA_S: f64 = 2.0;
/// Duration given to a step: it is held `STEP_DURATION_S + HORIZON_EXTRA_S` = 5 s in all.
pub const STEP_DURATION_S: f64 = 3.0;
/// Redraws before giving up on the limits (a safe fallback track is used then; with the SPEC
/// ranges a valid track comes within a few draws).
const MAX_DRAWS: usize = 10_000;

/// Peak speed of a rest-to-rest minimum-jerk segment of length `l` m in `t` s: `1.875·l/t`.
fn min_jerk_peak_speed(l: f64, t: f64) -> f64 {
    1.875 * l / t
}

/// Peak acceleration of the same: `(10/√3)·l/t²`.
fn min_jerk_peak_accel(l: f64, t: f64) -> f64 {
    10.0 / 3f64.sqrt() * l / (t * t)
}

/// The mix task of the episode seeded `seed` (its own RNG stream of the seed, so the plant's
/// noise and gust draws do not depend on it).
pub fn mix_task(seed: u64) -> Task {
    draw(&mut stream_rng(seed, Stream::Task))
}

/// One draw of the mix distribution from `rng`.
pub fn draw(rng: &mut ChaCha8Rng) -> Task {
    match rng.random_range(0..3u32) {
        0 => step(rng),
        1 => waypoints(rng),
        _ => lissajous(rng),
    }
}

fn task(name: &'static str, profile: Profile, duration_s: f64) -> Task {
    Task {
        name,
        start: (0.0, 0.0),
        profile,
        duration_s,
        expected_time_s: f64::INFINITY,
        time_limit_s: Some(duration_s + HORIZON_EXTRA_S),
    }
}

/// A step of 0.3–2.5 m in a uniform direction, held 5 s (no speed limit: it is a step).
fn step(rng: &mut ChaCha8Rng) -> Task {
    let r = rng.random_range(0.3..=2.5);
    let a = rng.random_range(0.0..2.0 * PI);
    let profile = Profile::Step {
        x_m: r * a.cos(),
        y_m: r * a.sin(),
    };
    task("mix_step", profile, STEP_DURATION_S)
}

/// 2–4 minimum-jerk segments of 0.5–2.5 m in uniform directions, 2–5 s each; redrawn until
/// every segment's peak speed and acceleration are inside the limits.
fn waypoints(rng: &mut ChaCha8Rng) -> Task {
    for _ in 0..MAX_DRAWS {
        let n = rng.random_range(2..=4usize);
        let mut points = [(0.0, 0.0); 5];
        let mut durations_s = [0.0; 4];
        let mut ok = true;
        for i in 0..n {
            let l: f64 = rng.random_range(0.5..=2.5);
            let a: f64 = rng.random_range(0.0..2.0 * PI);
            let t: f64 = rng.random_range(2.0..=5.0);
            points[i + 1] = (points[i].0 + l * a.cos(), points[i].1 + l * a.sin());
            durations_s[i] = t;
            ok &= min_jerk_peak_speed(l, t) <= MAX_SPEED_M_S
                && min_jerk_peak_accel(l, t) <= MAX_ACCEL_M_S2;
        }
        if ok {
            let total = durations_s.iter().sum();
            let profile = Profile::Segments {
                points,
                durations_s,
                n,
            };
            return task("mix_waypoints", profile, total);
        }
    }
    // Unreachable in practice (a 0.5 m / 5 s segment always passes); a gentle valid track.
    let profile = Profile::Segments {
        points: [(0.0, 0.0), (0.5, 0.0), (0.5, 0.5), (0.0, 0.0), (0.0, 0.0)],
        durations_s: [5.0; 4],
        n: 2,
    };
    task("mix_waypoints", profile, 10.0)
}

/// Peak speed and acceleration of `profile` over `[0, duration_s]`, sampled every step
/// (acceleration by central differences of the analytic velocity).
pub fn peaks(profile: &Profile, duration_s: f64) -> (f64, f64) {
    let n = (duration_s / DT_S).ceil() as usize;
    let h = 1e-5;
    let (mut v_max, mut a_max) = (0.0f64, 0.0f64);
    for k in 0..=n {
        let t = k as f64 * DT_S;
        let r = profile.at(t);
        v_max = v_max.max(r.vx_m_s.hypot(r.vy_m_s));
        let (lo, hi) = (profile.at((t - h).max(0.0)), profile.at(t + h));
        let dt = t + h - (t - h).max(0.0);
        let (ax, ay) = ((hi.vx_m_s - lo.vx_m_s) / dt, (hi.vy_m_s - lo.vy_m_s) / dt);
        a_max = a_max.max(ax.hypot(ay));
    }
    (v_max, a_max)
}

/// Step of the limit check of a Lissajous curve, s (a curve of T ≥ 8 s is smooth on it).
const CHECK_STEP_S: f64 = 0.02;

/// Whether a [`Profile::Lissajous`] keeps speed ≤ 3 m/s and acceleration ≤ 3 m/s², checked
/// every 20 ms with the analytic derivatives (stops at the first excess). With
/// `ψ = f·φ + φ0`: `ẋ = A·f·cos ψ·φ̇`, `ẍ = −A·f²·sin ψ·φ̇² + A·f·cos ψ·φ̈`,
/// `φ̇ = 2π·σ'(u)/T`, `φ̈ = 2π·σ''(u)/T²`, `σ''(u) = 60u − 180u² + 120u³`.
pub fn lissajous_within_limits(profile: &Profile) -> bool {
    let Profile::Lissajous {
        x_amp_m,
        y_amp_m,
        fx,
        fy,
        x_phase_rad,
        y_phase_rad,
        period_s,
        ..
    } = *profile
    else {
        return false;
    };
    let n = (period_s / CHECK_STEP_S).ceil() as usize;
    for k in 0..=n {
        let u = (k as f64 * CHECK_STEP_S / period_s).min(1.0);
        let (s, ds) = crate::task::min_jerk(u);
        let dds = 60.0 * u - 180.0 * u * u + 120.0 * u * u * u;
        let phi = 2.0 * PI * s;
        let phi_dot = 2.0 * PI * ds / period_s;
        let phi_ddot = 2.0 * PI * dds / (period_s * period_s);
        let axis = |amp: f64, f: f64, phase: f64| {
            let (sin_p, cos_p) = (f * phi + phase).sin_cos();
            let v = amp * f * cos_p * phi_dot;
            let a = -amp * f * f * sin_p * phi_dot * phi_dot + amp * f * cos_p * phi_ddot;
            (v, a)
        };
        let (vx, ax) = axis(x_amp_m, fx, x_phase_rad);
        let (vy, ay) = axis(y_amp_m, fy, y_phase_rad);
        if vx.hypot(vy) > MAX_SPEED_M_S || ax.hypot(ay) > MAX_ACCEL_M_S2 {
            return false;
        }
    }
    true
}

/// A minimum-jerk Lissajous curve (SPEC 5.3), redrawn until inside the limits.
fn lissajous(rng: &mut ChaCha8Rng) -> Task {
    const PHASES: [f64; 3] = [0.0, FRAC_PI_2, -FRAC_PI_2];
    for _ in 0..MAX_DRAWS {
        let period_s = rng.random_range(8.0..=16.0);
        let profile = Profile::Lissajous {
            x_amp_m: rng.random_range(0.5..=2.0),
            y_amp_m: rng.random_range(0.5..=2.0),
            fx: f64::from(rng.random_range(1..=2u8)),
            fy: f64::from(rng.random_range(1..=2u8)),
            x_phase_rad: PHASES[rng.random_range(0..3usize)],
            y_phase_rad: PHASES[rng.random_range(0..3usize)],
            x_sign: if rng.random_bool(0.5) { -1.0 } else { 1.0 },
            period_s,
        };
        if lissajous_within_limits(&profile) {
            return task("mix_lissajous", profile, period_s);
        }
    }
    let profile = Profile::Lissajous {
        x_amp_m: 0.5,
        y_amp_m: 0.5,
        fx: 1.0,
        fy: 1.0,
        x_phase_rad: 0.0,
        y_phase_rad: FRAC_PI_2,
        x_sign: 1.0,
        period_s: 16.0,
    };
    task("mix_lissajous", profile, 16.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_and_varied() {
        assert_eq!(mix_task(17), mix_task(17));
        let tasks: Vec<Task> = (0..600).map(mix_task).collect();
        let count = |name: &str| tasks.iter().filter(|t| t.name == name).count();
        // Equal probability: each kind 200 ± 5·√(600·(1/3)(2/3)) ≈ 200 ± 58.
        for name in ["mix_step", "mix_waypoints", "mix_lissajous"] {
            let c = count(name);
            assert!((142..=258).contains(&c), "{name}: {c} of 600");
        }
        assert_ne!(mix_task(1), mix_task(2));
    }

    #[test]
    fn tracks_respect_the_spec_ranges_and_limits() {
        for seed in 0..300 {
            let t = mix_task(seed);
            assert_eq!(t.start, (0.0, 0.0));
            assert_eq!(t.time_limit_s, Some(t.duration_s + 2.0), "{t:?}");
            assert_eq!(
                t.reference(0.0).x_m.abs() + t.reference(0.0).y_m.abs() > 0.0,
                t.name == "mix_step"
            );
            match t.profile {
                Profile::Step { x_m, y_m } => {
                    let r = x_m.hypot(y_m);
                    assert!((0.3 - 1e-12..=2.5 + 1e-12).contains(&r), "{r}");
                    assert_eq!(t.duration_s + 2.0, 5.0);
                }
                Profile::Segments {
                    points,
                    durations_s,
                    n,
                } => {
                    assert!((2..=4).contains(&n));
                    for i in 0..n {
                        let l =
                            (points[i + 1].0 - points[i].0).hypot(points[i + 1].1 - points[i].1);
                        assert!((0.5 - 1e-9..=2.5 + 1e-9).contains(&l), "{l}");
                        assert!((2.0..=5.0).contains(&durations_s[i]));
                    }
                    let (v, a) = peaks(&t.profile, t.duration_s);
                    assert!(v <= 3.0 + 1e-9 && a <= 3.0 + 1e-3, "{v} {a}");
                    assert_eq!(t.goal(), points[n]);
                    assert_eq!(t.reference(t.duration_s + 1.0).x_m, points[n].0);
                }
                Profile::Lissajous { period_s, .. } => {
                    assert!((8.0..=16.0).contains(&period_s));
                    // The 10 ms numeric peaks agree with the 20 ms analytic check.
                    let (v, a) = peaks(&t.profile, period_s);
                    assert!(v <= 3.0 + 1e-3 && a <= 3.0 + 1e-3, "{v} {a}");
                    let (gx, gy) = t.goal();
                    assert!(gx.abs() < 1e-12 && gy.abs() < 1e-12, "ends at the origin");
                }
                other => panic!("unexpected profile {other:?}"),
            }
        }
    }

    #[test]
    fn min_jerk_peaks_are_the_closed_forms() {
        // One 2 m segment in 4 s: v_max = 1.875·2/4, a_max = (10/√3)·2/16.
        let p = Profile::Segments {
            points: [(0.0, 0.0), (2.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)],
            durations_s: [4.0, 1.0, 1.0, 1.0],
            n: 1,
        };
        let (v, a) = peaks(&p, 4.0);
        assert!((v - min_jerk_peak_speed(2.0, 4.0)).abs() < 1e-12, "{v}");
        assert!((a - min_jerk_peak_accel(2.0, 4.0)).abs() < 1e-3, "{a}");
    }

    #[test]
    fn the_analytic_check_agrees_with_numeric_peaks() {
        // Over many random curves, accepted or not: the analytic check says "inside" exactly
        // when the numeric 10 ms peaks are inside, except within 1 % of the limits.
        let mut rng = stream_rng(99, Stream::Task);
        let mut checked = 0;
        for _ in 0..300 {
            let profile = Profile::Lissajous {
                x_amp_m: rng.random_range(0.5..=2.0),
                y_amp_m: rng.random_range(0.5..=2.0),
                fx: f64::from(rng.random_range(1..=2u8)),
                fy: f64::from(rng.random_range(1..=2u8)),
                x_phase_rad: [0.0, FRAC_PI_2, -FRAC_PI_2][rng.random_range(0..3usize)],
                y_phase_rad: [0.0, FRAC_PI_2, -FRAC_PI_2][rng.random_range(0..3usize)],
                x_sign: 1.0,
                period_s: rng.random_range(8.0..=16.0),
            };
            let Profile::Lissajous { period_s, .. } = profile else {
                unreachable!()
            };
            let (v, a) = peaks(&profile, period_s);
            let margin = (v / 3.0 - 1.0).abs().min((a / 3.0 - 1.0).abs());
            if margin > 0.01 {
                assert_eq!(
                    lissajous_within_limits(&profile),
                    v <= 3.0 && a <= 3.0,
                    "{v} {a}"
                );
                checked += 1;
            }
        }
        assert!(checked > 250);
    }

    #[test]
    fn segment_velocities_are_derivatives() {
        for seed in 0..60 {
            let t = mix_task(seed);
            for k in 1..100 {
                let time = k as f64 * t.duration_s / 100.0 + 0.0013;
                let h = 1e-6;
                let (a, b, r) = (
                    t.reference(time - h),
                    t.reference(time + h),
                    t.reference(time),
                );
                assert!(
                    ((b.x_m - a.x_m) / (2.0 * h) - r.vx_m_s).abs() < 1e-5,
                    "{}",
                    t.name
                );
                assert!(
                    ((b.y_m - a.y_m) / (2.0 * h) - r.vy_m_s).abs() < 1e-5,
                    "{}",
                    t.name
                );
            }
        }
    }
}
