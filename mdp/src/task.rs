//! Tasks (SPEC 1.5): the training step, generic steps and the three evaluation trajectories,
//! each a reference `r(t)` with its start point, goal and timing.

use crate::dynamics::DT_S;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Time the evaluation horizon extends past a trajectory's duration, s (SPEC 1.5: `T + 3 s`).
pub const EVAL_EXTRA_S: f64 = 3.0;

/// Reference `r(t)` the controller tracks: position, m, and velocity, m/s.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Reference {
    /// Reference x, m.
    pub x_m: f64,
    /// Reference y, m.
    pub y_m: f64,
    /// Reference x velocity, m/s (feed-forward).
    pub vx_m_s: f64,
    /// Reference y velocity, m/s (feed-forward).
    pub vy_m_s: f64,
}

/// Shape of a reference over time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Profile {
    /// Reference jumps to `(x_m, y_m)` at `t = 0` and stays; zero velocity.
    Step {
        /// Goal x, m.
        x_m: f64,
        /// Goal y, m.
        y_m: f64,
    },
    /// Minimum-jerk segments of `segment_s` seconds each through the five `points` (m).
    Waypoints {
        /// Points visited in order, m.
        points: [(f64, f64); 5],
        /// Duration of each segment, s.
        segment_s: f64,
    },
    /// `φ = 2π·σ(t/T)`, `x = r sin φ`, `y = r (1 − cos φ)`.
    Circle {
        /// Radius `r`, m.
        radius_m: f64,
        /// Duration `T`, s.
        period_s: f64,
    },
    /// Up to four minimum-jerk segments with their own durations: segment `i < n` goes from
    /// `points[i]` to `points[i + 1]` in `durations_s[i]` seconds; after the last the reference
    /// rests at `points[n]` (SPEC 5.3's waypoint tracks).
    Segments {
        /// Points visited in order, m; entries past `n` are unused.
        points: [(f64, f64); 5],
        /// Duration of each segment, s; entries past `n` are unused.
        durations_s: [f64; 4],
        /// Number of segments, 1..=4.
        n: usize,
    },
    /// SPEC 5.3's minimum-jerk Lissajous curve from the origin:
    /// `φ = 2π·σ(t/T)`, `x = s·Ax(sin(fx·φ + φx) − sin φx)`, `y = Ay(sin(fy·φ + φy) − sin φy)`,
    /// `s = ±1` (mirror in x).
    Lissajous {
        /// Amplitude `Ax`, m.
        x_amp_m: f64,
        /// Amplitude `Ay`, m.
        y_amp_m: f64,
        /// Frequency `fx` (1 or 2).
        fx: f64,
        /// Frequency `fy` (1 or 2).
        fy: f64,
        /// Phase `φx`, rad.
        x_phase_rad: f64,
        /// Phase `φy`, rad.
        y_phase_rad: f64,
        /// `+1`, or `−1` to mirror the curve in x.
        x_sign: f64,
        /// Duration `T`, s.
        period_s: f64,
    },
    /// `φ = 2π·σ(t/T)`, `x = a sin φ`, `y = b sin 2φ`.
    FigureEight {
        /// Amplitude `a` in x, m.
        x_amp_m: f64,
        /// Amplitude `b` in y, m.
        y_amp_m: f64,
        /// Duration `T`, s.
        period_s: f64,
    },
}

/// The reference on the straight segment `p → q` (m) at profile value `s` (σ, 0..=1) and
/// profile rate `rate` (dσ/dt, 1/s): position `p + (q − p)·s`, velocity `(q − p)·rate`.
fn segment_reference(p: (f64, f64), q: (f64, f64), s: f64, rate: f64) -> Reference {
    Reference {
        x_m: p.0 + (q.0 - p.0) * s,
        y_m: p.1 + (q.1 - p.1) * s,
        vx_m_s: (q.0 - p.0) * rate,
        vy_m_s: (q.1 - p.1) * rate,
    }
}

/// Minimum-jerk profile `σ(u) = 10u³ − 15u⁴ + 6u⁵` and its derivative `dσ/du`,
/// with `u` clamped to `[0, 1]` (so the derivative is 0 outside).
pub fn min_jerk(u: f64) -> (f64, f64) {
    let u = u.clamp(0.0, 1.0);
    let u2 = u * u;
    let u3 = u2 * u;
    let sigma = 10.0 * u3 - 15.0 * u3 * u + 6.0 * u3 * u2;
    let dsigma = 30.0 * u2 - 60.0 * u3 + 30.0 * u2 * u2;
    (sigma, dsigma)
}

impl Profile {
    /// Reference at time `t_s` (s since reset).
    pub fn at(&self, t_s: f64) -> Reference {
        match *self {
            Profile::Step { x_m, y_m } => Reference {
                x_m,
                y_m,
                vx_m_s: 0.0,
                vy_m_s: 0.0,
            },
            Profile::Waypoints { points, segment_s } => {
                let last = points.len() - 1;
                let i = ((t_s / segment_s).floor().max(0.0) as usize).min(last - 1);
                let (s, ds) = min_jerk((t_s - i as f64 * segment_s) / segment_s);
                segment_reference(points[i], points[i + 1], s, ds / segment_s)
            }
            Profile::Segments {
                points,
                durations_s,
                n,
            } => {
                // The segment that holds t; past the last, its end (σ = 1, rate 0).
                let mut start = 0.0;
                let mut i = 0;
                while i + 1 < n && t_s >= start + durations_s[i] {
                    start += durations_s[i];
                    i += 1;
                }
                let seg = durations_s[i];
                let (s, ds) = min_jerk((t_s - start) / seg);
                segment_reference(points[i], points[i + 1], s, ds / seg)
            }
            Profile::Lissajous {
                x_amp_m,
                y_amp_m,
                fx,
                fy,
                x_phase_rad,
                y_phase_rad,
                x_sign,
                period_s,
            } => {
                let (phi, phi_dot) = phase(t_s, period_s);
                let ax = x_sign * x_amp_m;
                Reference {
                    x_m: ax * ((fx * phi + x_phase_rad).sin() - x_phase_rad.sin()),
                    y_m: y_amp_m * ((fy * phi + y_phase_rad).sin() - y_phase_rad.sin()),
                    vx_m_s: ax * fx * (fx * phi + x_phase_rad).cos() * phi_dot,
                    vy_m_s: y_amp_m * fy * (fy * phi + y_phase_rad).cos() * phi_dot,
                }
            }
            Profile::Circle { radius_m, period_s } => {
                let (phi, phi_dot) = phase(t_s, period_s);
                Reference {
                    x_m: radius_m * phi.sin(),
                    y_m: radius_m * (1.0 - phi.cos()),
                    vx_m_s: radius_m * phi.cos() * phi_dot,
                    vy_m_s: radius_m * phi.sin() * phi_dot,
                }
            }
            Profile::FigureEight {
                x_amp_m,
                y_amp_m,
                period_s,
            } => {
                let (phi, phi_dot) = phase(t_s, period_s);
                Reference {
                    x_m: x_amp_m * phi.sin(),
                    y_m: y_amp_m * (2.0 * phi).sin(),
                    vx_m_s: x_amp_m * phi.cos() * phi_dot,
                    vy_m_s: y_amp_m * 2.0 * (2.0 * phi).cos() * phi_dot,
                }
            }
        }
    }

    /// Where the reference ends, m.
    pub fn goal(&self) -> (f64, f64) {
        match *self {
            Profile::Step { x_m, y_m } => (x_m, y_m),
            Profile::Waypoints { points, .. } => points[points.len() - 1],
            Profile::Segments { points, n, .. } => points[n],
            Profile::Lissajous { .. } => {
                // φ = 2π at the end: sin(f·2π + φ0) − sin φ0 = 0 for integer f.
                let r = self.at(f64::INFINITY);
                (r.x_m, r.y_m)
            }
            // φ = 2π at the end: back at the start, the origin.
            Profile::Circle { .. } | Profile::FigureEight { .. } => (0.0, 0.0),
        }
    }
}

/// `φ = 2π·σ(t/T)` and `φ̇ = 2π·σ'(t/T)/T`.
fn phase(t_s: f64, period_s: f64) -> (f64, f64) {
    let (s, ds) = min_jerk(t_s / period_s);
    (2.0 * PI * s, 2.0 * PI * ds / period_s)
}

/// Every task name a [`Task`] can carry (a stored task's name must be one of them).
pub const TASK_NAMES: [&str; 7] = [
    "step",
    "waypoints",
    "circle",
    "figure_eight",
    "mix_step",
    "mix_waypoints",
    "mix_lissajous",
];

/// A stored [`Task`] as it is read: its name owned, made static by `TryFrom` (one of
/// [`TASK_NAMES`], else an error).
#[derive(Deserialize)]
struct StoredTask {
    name: String,
    start: (f64, f64),
    profile: Profile,
    duration_s: f64,
    expected_time_s: f64,
    time_limit_s: Option<f64>,
}

impl<'de> Deserialize<'de> for Task {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Task, D::Error> {
        Task::try_from(StoredTask::deserialize(d)?).map_err(serde::de::Error::custom)
    }
}

impl TryFrom<StoredTask> for Task {
    type Error = String;
    fn try_from(t: StoredTask) -> Result<Task, String> {
        let name = TASK_NAMES
            .iter()
            .find(|n| **n == t.name)
            .copied()
            .ok_or_else(|| format!("unknown task name {:?}", t.name))?;
        Ok(Task {
            name,
            start: t.start,
            profile: t.profile,
            duration_s: t.duration_s,
            expected_time_s: t.expected_time_s,
            time_limit_s: t.time_limit_s,
        })
    }
}

/// An episode's task: start point, reference, and the timing the termination checks use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Task {
    /// Short name: one of [`TASK_NAMES`] (`step`, `waypoints`, `circle`, `figure_eight`, or
    /// a mix draw's `mix_step`, `mix_waypoints`, `mix_lissajous`).
    pub name: &'static str,
    /// Hover point at reset, m.
    pub start: (f64, f64),
    /// The reference over time.
    pub profile: Profile,
    /// Success is possible only once `t ≥ duration_s`, s.
    pub duration_s: f64,
    /// Time-out once `t ≥ 1.2·expected_time_s`, s (infinite: no time-out).
    pub expected_time_s: f64,
    /// A time limit: the episode is *truncated* (bootstrapped, not terminated) once
    /// `t ≥ time_limit_s`. `None` (the paper's tasks): no limit.
    pub time_limit_s: Option<f64>,
}

impl Task {
    /// The paper's training task: from (0, 0) a step to (1, 1) m at `t = 0`, duration 0,
    /// expected time 5 s (time-out after 600 steps).
    pub fn training() -> Task {
        Task::step_to(1.0, 1.0)
    }

    /// From hover at the origin, a reference step to `(x_m, y_m)` at `t = 0`; duration 0,
    /// expected time 5 s.
    pub fn step_to(x_m: f64, y_m: f64) -> Task {
        Task {
            name: "step",
            start: (0.0, 0.0),
            profile: Profile::Step { x_m, y_m },
            duration_s: 0.0,
            expected_time_s: 5.0,
            time_limit_s: None,
        }
    }

    /// Evaluation trajectory 1: minimum-jerk segments of 4 s through
    /// (0,0) → (2,1) → (4,0) → (2,−1) → (0,0) m; T = 16 s.
    pub fn waypoints() -> Task {
        let points = [(0.0, 0.0), (2.0, 1.0), (4.0, 0.0), (2.0, -1.0), (0.0, 0.0)];
        Task::evaluation(
            "waypoints",
            Profile::Waypoints {
                points,
                segment_s: 4.0,
            },
            16.0,
        )
    }

    /// Evaluation trajectory 2: circle of radius 1.5 m through the origin; T = 12 s.
    pub fn circle() -> Task {
        Task::evaluation(
            "circle",
            Profile::Circle {
                radius_m: 1.5,
                period_s: 12.0,
            },
            12.0,
        )
    }

    /// Evaluation trajectory 3: figure eight `x = 2 sin φ`, `y = sin 2φ` m; T = 16 s.
    pub fn figure_eight() -> Task {
        let profile = Profile::FigureEight {
            x_amp_m: 2.0,
            y_amp_m: 1.0,
            period_s: 16.0,
        };
        Task::evaluation("figure_eight", profile, 16.0)
    }

    /// The three evaluation trajectories in the paper's table order.
    pub fn evaluation_set() -> [Task; 3] {
        [Task::waypoints(), Task::circle(), Task::figure_eight()]
    }

    /// Evaluation tasks start at rest at the origin; `expected_time_s = T` is only there for
    /// completeness (evaluation runs a fixed horizon and ignores terminations).
    fn evaluation(name: &'static str, profile: Profile, period_s: f64) -> Task {
        Task {
            name,
            start: (0.0, 0.0),
            profile,
            duration_s: period_s,
            expected_time_s: period_s,
            time_limit_s: None,
        }
    }

    /// Reference at `t_s` seconds after reset.
    pub fn reference(&self, t_s: f64) -> Reference {
        self.profile.at(t_s)
    }

    /// Goal point of the success check, m.
    pub fn goal(&self) -> (f64, f64) {
        self.profile.goal()
    }

    /// Evaluation horizon `T + 3 s` in control steps.
    pub fn eval_horizon_steps(&self) -> u32 {
        ((self.duration_s + EVAL_EXTRA_S) / DT_S).round() as u32
    }
}

impl Default for Task {
    fn default() -> Self {
        Task::training()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_jerk_endpoints() {
        assert_eq!(min_jerk(0.0), (0.0, 0.0));
        assert_eq!(min_jerk(1.0), (1.0, 0.0));
        assert_eq!(min_jerk(2.0), (1.0, 0.0));
        assert_eq!(min_jerk(-1.0), (0.0, 0.0));
        assert_eq!(min_jerk(0.5), (0.5, 1.875));
    }

    #[test]
    fn velocities_are_derivatives() {
        // Central differences of the position agree with the analytic velocity.
        for task in Task::evaluation_set() {
            for k in 1..200 {
                let t = k as f64 * 0.0937;
                let h = 1e-6;
                let (a, b, r) = (
                    task.reference(t - h),
                    task.reference(t + h),
                    task.reference(t),
                );
                let (vx, vy) = ((b.x_m - a.x_m) / (2.0 * h), (b.y_m - a.y_m) / (2.0 * h));
                assert!(
                    (vx - r.vx_m_s).abs() < 1e-6,
                    "{} t={t}: {vx} vs {}",
                    task.name,
                    r.vx_m_s
                );
                assert!(
                    (vy - r.vy_m_s).abs() < 1e-6,
                    "{} t={t}: {vy} vs {}",
                    task.name,
                    r.vy_m_s
                );
            }
        }
    }

    #[test]
    fn horizons_and_goals() {
        let [w, c, f] = Task::evaluation_set();
        assert_eq!(
            [w, c, f].map(|t| t.eval_horizon_steps()),
            [1900, 1500, 1900]
        );
        assert_eq!(
            w.reference(8.0),
            Reference {
                x_m: 4.0,
                y_m: 0.0,
                vx_m_s: 0.0,
                vy_m_s: 0.0
            }
        );
        assert_eq!(w.reference(30.0), Reference::default());
        assert_eq!(c.reference(6.0).y_m, 3.0); // half way round: φ = π
        assert_eq!(Task::training().reference(0.0).x_m, 1.0);
        assert_eq!(Task::training().goal(), (1.0, 1.0));
    }
}
