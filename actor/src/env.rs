//! The single-quadrotor MDP of SPEC 1.4: reset, step, reward and termination.
//!
//! Every ending — deviation, success, time-out — is a *termination*: `truncated` is always
//! false. SPEC 1.4 (and the paper) bootstrap none of them; the time-out is part of the task
//! ("took longer than 20 % over the expected time"), not an artificial cut of an otherwise
//! continuing episode, so the value target after it is zero.

use crate::controller;
use crate::dynamics::{self, DT_S, State};
use crate::gains::Gains;
use crate::params::QuadParams;
use crate::task::{Reference, Task};
use serde::{Deserialize, Serialize};

/// Deviation limit: the episode ends when `d` exceeds it, m.
pub const DEVIATION_LIMIT_M: f64 = 10.0;
/// Success radius around the goal, m.
pub const SUCCESS_RADIUS_M: f64 = 0.1;
/// Success speed limit, m/s.
pub const SUCCESS_SPEED_M_S: f64 = 0.25;
/// Time-out factor on the task's expected time.
pub const TIMEOUT_FACTOR: f64 = 1.2;
/// Reward on deviation.
pub const DEVIATION_REWARD: f64 = -5.0;
/// Reward on time-out.
pub const TIMEOUT_REWARD: f64 = -1.0;

/// How a step ended the episode, if it did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The episode goes on.
    #[default]
    None,
    /// At the goal, slow enough, after the task's duration.
    Success,
    /// More than 10 m from the reference.
    Deviation,
    /// Past 1.2 × the expected time.
    Timeout,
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
}

/// What one [`QuadEnv::step`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    /// `[e_x, e_vx, e_θ, e_ω, e_y, e_vy]` at the new state and time, with this step's gains.
    pub observation: [f64; 6],
    /// Reward of SPEC 1.4.
    pub reward: f64,
    /// The episode ended (any [`Outcome`] other than `None`).
    pub terminated: bool,
    /// Always false: every ending of SPEC 1.4 is a termination (see the module docs).
    pub truncated: bool,
    /// Which ending, if any.
    pub outcome: Outcome,
}

/// One planar quadrotor flying one [`Task`]; deterministic, allocation-free per step.
///
/// After a terminating step the caller resets; stepping on simply continues the flight
/// (evaluation uses this to run a fixed horizon).
#[derive(Debug, Clone)]
pub struct QuadEnv {
    params: QuadParams,
    task: Task,
    state: State,
    steps: u32,
    time_s: f64,
    ise: f64,
    itse: f64,
    distance_m: f64,
    gains: Gains,
    reference: Reference,
    seed: u64,
}

impl QuadEnv {
    /// An environment for `task` on the plant `params`, already reset (seed 0).
    pub fn new(params: QuadParams, task: Task) -> Self {
        let mut env = QuadEnv {
            params,
            task,
            state: State::default(),
            steps: 0,
            time_s: 0.0,
            ise: 0.0,
            itse: 0.0,
            distance_m: 0.0,
            gains: Gains::baseline(),
            reference: Reference::default(),
            seed: 0,
        };
        env.reset(0);
        env
    }

    /// Hover at rest at the task's start, `t = 0`, ISE = 0; returns the first observation
    /// (baseline gains). The environment is deterministic: `seed` is only stored, for later
    /// noise options.
    pub fn reset(&mut self, seed: u64) -> [f64; 6] {
        self.seed = seed;
        self.state = State::hover_at(self.task.start.0, self.task.start.1);
        self.steps = 0;
        self.time_s = 0.0;
        self.ise = 0.0;
        self.itse = 0.0;
        self.gains = Gains::baseline();
        self.reference = self.task.reference(0.0);
        // d_prev of the first step's shaped reward: the distance at t = 0.
        self.distance_m = self.position_error();
        controller::observation(&self.state, &self.reference, &self.gains)
    }

    /// Map `action` to gains (clipped to `[-1, 1]`) and [`QuadEnv::step_gains`].
    pub fn step(&mut self, action: &[f64; 6]) -> StepResult {
        self.step_gains(&Gains::from_action(action))
    }

    /// One control step of `dt = 0.01 s` with `gains` (SPEC 1.4).
    pub fn step_gains(&mut self, gains: &Gains) -> StepResult {
        self.gains = *gains;
        let thrusts = controller::thrusts(&self.params, &self.state, &self.reference, gains);
        self.state = dynamics::rk4_step(&self.params, &self.state, &thrusts, DT_S);
        self.steps += 1;
        self.time_s = self.steps as f64 * DT_S;
        self.reference = self.task.reference(self.time_s);

        let d_prev = self.distance_m;
        let d = self.position_error();
        self.distance_m = d;
        let d2dt = d * d * DT_S;
        self.ise += d2dt;
        self.itse += self.time_s * d2dt;

        let (outcome, reward) = self.judge(d, d_prev);
        StepResult {
            observation: controller::observation(&self.state, &self.reference, gains),
            reward,
            terminated: outcome != Outcome::None,
            truncated: false,
            outcome,
        }
    }

    /// Termination checks in SPEC order (deviation → success → time-out) and the reward.
    fn judge(&self, d: f64, d_prev: f64) -> (Outcome, f64) {
        // A NaN distance (non-finite state) also counts as a deviation.
        if d.is_nan() || d > DEVIATION_LIMIT_M {
            return (Outcome::Deviation, DEVIATION_REWARD);
        }
        let (gx, gy) = self.task.goal();
        let (gdx, gdy) = (self.state.px - gx, self.state.py - gy);
        let goal_dist = (gdx * gdx + gdy * gdy).sqrt();
        let speed = (self.state.vx * self.state.vx + self.state.vy * self.state.vy).sqrt();
        if self.time_s >= self.task.duration_s
            && goal_dist < SUCCESS_RADIUS_M
            && speed < SUCCESS_SPEED_M_S
        {
            return (Outcome::Success, 10.0 / self.ise.max(1e-3));
        }
        if self.time_s >= TIMEOUT_FACTOR * self.task.expected_time_s {
            return (Outcome::Timeout, TIMEOUT_REWARD);
        }
        (Outcome::None, 0.05 * (d_prev / d.max(1e-6) - 1.0).min(2.0))
    }

    /// `‖p − p_ref(t)‖` at the current state and time, m.
    fn position_error(&self) -> f64 {
        let ex = self.state.px - self.reference.x_m;
        let ey = self.state.py - self.reference.y_m;
        (ex * ex + ey * ey).sqrt()
    }

    /// Current plant state.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// Time since reset, `n·dt`, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Steps since reset.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Integral squared error `Σ d²·dt` since reset, m²·s.
    pub fn ise(&self) -> f64 {
        self.ise
    }

    /// Integral time-weighted squared error `Σ t·d²·dt` since reset, m²·s².
    pub fn itse(&self) -> f64 {
        self.itse
    }

    /// Distance `d` to the reference after the last step (at reset: at `t = 0`), m.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }

    /// Reference at the current time.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// Gains of the last step (at reset: the baseline).
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// The task being flown.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// The plant parameters.
    pub fn params(&self) -> &QuadParams {
        &self.params
    }

    /// Seed given to the last reset.
    pub fn seed(&self) -> u64 {
        self.seed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_at_the_goal_stays_at_rest_and_succeeds() {
        // Reference at the start point: hover is an equilibrium of the closed loop, d = 0,
        // and the first step already succeeds (duration 0) with reward 10 / max(0, 1e-3).
        let mut env = QuadEnv::new(QuadParams::default(), Task::step_to(0.0, 0.0));
        assert_eq!(env.reset(7), [0.0; 6]);
        let r = env.step(&[0.0; 6]);
        assert_eq!(*env.state(), State::default());
        assert_eq!(r.outcome, Outcome::Success);
        assert_eq!(r.reward, 10.0 / 1e-3);
        assert!(r.terminated && !r.truncated);
    }

    #[test]
    fn hover_with_a_remote_goal_time() {
        // A task whose success needs t ≥ 1 s: hovering on the reference keeps d = d_prev = 0,
        // so the shaped reward is 0.05·min(0/1e-6 − 1, 2) = −0.05 each step, until success at
        // step 100 (t = 100·0.01 = 1.0 exactly).
        let task = Task {
            duration_s: 1.0,
            ..Task::step_to(0.0, 0.0)
        };
        let mut env = QuadEnv::new(QuadParams::default(), task);
        for n in 1..=100u32 {
            let r = env.step(&[0.0; 6]);
            assert_eq!(env.time_s(), n as f64 * 0.01);
            if n < 100 {
                assert_eq!((r.outcome, r.reward), (Outcome::None, -0.05), "step {n}");
            } else {
                assert_eq!(r.outcome, Outcome::Success);
            }
        }
        assert_eq!(*env.state(), State::default());
    }

    #[test]
    fn time_out_after_600_steps() {
        // With the lowest gains a 7 m step is too slow: time-out when t = 600·0.01 reaches
        // 1.2·5 s (the golden episode_timeout.csv ends the same way).
        let mut env = QuadEnv::new(QuadParams::default(), Task::step_to(7.0, 0.0));
        let mut last = None;
        for n in 1..=600u32 {
            let r = env.step(&[-1.0; 6]);
            if r.terminated {
                last = Some((n, r.outcome, r.reward));
                break;
            }
        }
        assert_eq!(last, Some((600, Outcome::Timeout, -1.0)));
    }

    #[test]
    fn deviation_first() {
        let mut env = QuadEnv::new(QuadParams::default(), Task::step_to(10.5, 0.5));
        let r = env.step(&[0.0; 6]);
        assert_eq!(
            (r.outcome, r.reward, r.terminated),
            (Outcome::Deviation, -5.0, true)
        );
    }

    #[test]
    fn observation_uses_the_gains_of_the_action() {
        let mut env = QuadEnv::new(QuadParams::default(), Task::training());
        let a = [1.0, -1.0, 0.3, 0.0, 0.9, -0.2];
        let r = env.step(&a);
        let g = Gains::from_action(&a);
        assert_eq!(
            r.observation,
            controller::observation(env.state(), env.reference(), &g)
        );
        assert_eq!(*env.gains(), g);
    }
}
