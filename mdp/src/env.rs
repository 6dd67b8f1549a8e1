//! The single-quadrotor MDP of SPEC 1.4: reset, step, reward and termination; and the
//! episode setups of SPEC 5.3 (the "mix" task family, the baseline-normalised reward).
//!
//! On the paper's tasks every ending — deviation, success, time-out — is a *termination*:
//! `truncated` is false. SPEC 1.4 (and the paper) bootstrap none of them; the time-out is part
//! of the task ("took longer than 20 % over the expected time"), not an artificial cut of an
//! otherwise continuing episode, so the value target after it is zero. Tasks with a time
//! limit (the "mix" family) are *truncated* when they reach it: `truncated` is true and the
//! episode's value should be bootstrapped.

use crate::controller;
use crate::dynamics::{self, DT_S, Thrusts};
use crate::gains::Gains;
use crate::noise::NoiseSource;
use crate::params::QuadParams;
use crate::state::State;
use crate::task::{Reference, Task};
use crate::wind::Gusts;
pub use quadgain_protocol::env_config::{DEVIATION_LIMIT_M, EpisodeSetup, RewardMode, TaskFamily};
pub use quadgain_protocol::outcome::Outcome;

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

/// Floor of the baseline's mean squared distance in the normalised reward, m².
pub const MIN_BASELINE_D2_M2: f64 = 1e-6;
/// Lowest per-step normalised reward.
pub const NORMALISED_REWARD_FLOOR: f64 = -10.0;

/// What one [`QuadEnv::step`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    /// `[e_x, e_vx, e_θ, e_ω, e_y, e_vy]` at the new state and time, with this step's gains.
    pub observation: [f64; 6],
    /// Reward of SPEC 1.4.
    pub reward: f64,
    /// The episode ended (any [`Outcome`] other than `None`).
    pub terminated: bool,
    /// The task's time limit was reached (and it did not terminate): the episode is cut, and
    /// its value should be bootstrapped. Always false on the paper's tasks, which have no time
    /// limit (every ending of SPEC 1.4 is a termination, see the module docs).
    pub truncated: bool,
    /// Which ending, if any.
    pub outcome: Outcome,
}

/// One planar quadrotor flying one [`Task`]; allocation-free per step, and deterministic
/// given the seed of its last reset (which seeds the sensor noise and the gusts of the
/// realistic plant, SPEC 5.2; on the ideal plant the seed changes nothing).
///
/// After a terminating step the caller resets; stepping on simply continues the flight
/// (evaluation uses this to run a fixed horizon).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct QuadEnv {
    params: QuadParams,
    /// The true body: the nominal plant with the mass/inertia factors (and, once it happened,
    /// the payload change) applied. Equal to `params` on the ideal plant.
    body: QuadParams,
    /// Every plant option off (SPEC 1.1 exactly): the step takes the original code path.
    ideal: bool,
    /// No rotor lag and no wind: the SPEC 1.1 integrator (`dynamics::rk4_step`) applies.
    plain_dynamics: bool,
    /// The payload change is configured and has not happened yet in this episode.
    payload_pending: bool,
    /// Actual rotor thrusts (the lag's state; with no lag, the last command), N.
    rotors: Thrusts,
    /// The state as the sensors report it (the true state plus this step's noise draw);
    /// only maintained when the noise is on.
    measured: State,
    noise: Option<NoiseSource>,
    gusts: Option<Gusts>,
    /// Fixed task, paper reward, no time limit: the scoring of SPEC 1.4 as before.
    plain_episode: bool,
    setup: EpisodeSetup,
    /// Steps of the task's time limit, if it has one.
    limit_steps: Option<u32>,
    /// The baseline controller's mean `d²` on this episode (normalised reward), m².
    baseline_d2_m2: f64,
    /// The baseline's flight of the normalised reward (made once, reused every reset).
    baseline: Option<Box<QuadEnv>>,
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
        Self::with_setup(params, task, EpisodeSetup::default())
    }

    /// An environment with an episode setup: with [`TaskFamily::Mix`] `task` is only the
    /// first episode's placeholder (every reset draws a new one). Already reset (seed 0).
    pub fn with_setup(params: QuadParams, task: Task, setup: EpisodeSetup) -> Self {
        let o = &params.plant;
        let mut env = QuadEnv {
            params,
            body: params,
            ideal: o.is_ideal(),
            plain_dynamics: !o.has_lag() && !o.wind.is_on(),
            payload_pending: false,
            rotors: hover_rotors(&params),
            measured: State::default(),
            noise: o.noise.is_on().then(|| NoiseSource::new(&o.noise, 0)),
            gusts: o.wind.is_on().then(|| Gusts::new(&o.wind, DT_S, 0)),
            plain_episode: true,
            setup,
            limit_steps: None,
            baseline_d2_m2: 0.0,
            baseline: (setup.reward == RewardMode::BaselineNormalised)
                .then(|| Box::new(QuadEnv::new(params, task))),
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

    /// Hover at rest at the task's start, `t = 0`, ISE = 0, rotors at hover thrust `m·g/2`
    /// each; returns the first observation (baseline gains, at the first noisy measurement
    /// when the noise is on). `seed` seeds the sensor noise and the gusts of this episode (one
    /// independent stream each); on the ideal plant it changes nothing.
    pub fn reset(&mut self, seed: u64) -> [f64; 6] {
        self.seed = seed;
        if self.setup.family == TaskFamily::Mix {
            self.task = crate::mix::mix_task(seed);
        }
        self.limit_steps = self.task.time_limit_s.map(|l| (l / DT_S).round() as u32);
        self.plain_episode = self.setup.reward == RewardMode::Paper && self.limit_steps.is_none();
        if let Some(b) = &mut self.baseline {
            // The baseline flies the same task with the same seed, so the same draws.
            b.task = self.task;
            b.reset(seed);
            let n = self
                .limit_steps
                .unwrap_or(self.task.eval_horizon_steps())
                .max(1);
            let g = Gains::baseline();
            for _ in 0..n {
                b.step_gains(&g);
            }
            self.baseline_d2_m2 = (b.ise() / (f64::from(n) * DT_S)).max(MIN_BASELINE_D2_M2);
        }
        self.state = State::hover_at(self.task.start.0, self.task.start.1);
        let o = &self.params.plant;
        self.body.mass_kg = self.params.mass_kg * o.mass_factor;
        self.body.inertia_kg_m2 = self.params.inertia_kg_m2 * o.inertia_factor;
        self.payload_pending = o.payload.is_on();
        // Hover thrust of the nominal plant: the controller's feed-forward, so the rotors start
        // where the first command puts them when the vehicle is at the reference.
        self.rotors = hover_rotors(&self.params);
        if let Some(g) = &mut self.gusts {
            g.reset(seed);
        }
        self.steps = 0;
        self.time_s = 0.0;
        self.ise = 0.0;
        self.itse = 0.0;
        self.gains = Gains::baseline();
        self.reference = self.task.reference(0.0);
        // d_prev of the first step's shaped reward: the distance at t = 0.
        self.distance_m = self.position_error();
        if let Some(n) = &mut self.noise {
            n.reseed(seed);
            self.measured = n.measure(&self.state);
        }
        controller::observation(self.sensed(), &self.reference, &self.gains)
    }

    /// The state the controller and the observation see: the noisy measurement when the
    /// noise is on, else the true state.
    fn sensed(&self) -> &State {
        if self.noise.is_some() {
            &self.measured
        } else {
            &self.state
        }
    }

    /// Map `action` to gains (clipped to `[-1, 1]`) and [`QuadEnv::step_gains`].
    pub fn step(&mut self, action: &[f64; 6]) -> StepResult {
        self.step_gains(&Gains::from_action(action))
    }

    /// One control step of `dt = 0.01 s` with `gains` (SPEC 1.4).
    pub fn step_gains(&mut self, gains: &Gains) -> StepResult {
        self.gains = *gains;
        if self.ideal {
            // SPEC 1.1 exactly, the code path of before the plant options: no branch below.
            let command = controller::thrusts(&self.params, &self.state, &self.reference, gains);
            self.state = dynamics::rk4_step(&self.params, &self.state, &command, DT_S);
            self.rotors = command;
            self.advance_clock();
            let obs = controller::observation(&self.state, &self.reference, gains);
            return self.score(obs);
        }
        if self.payload_pending && self.time_s >= self.params.plant.payload.at_s {
            self.body.mass_kg *= self.params.plant.payload.mass_factor;
            self.payload_pending = false;
        }
        // The controller is nominal (`params`) and sees the measurement; it drives `body`.
        let command = controller::thrusts(&self.params, self.sensed(), &self.reference, gains);
        if self.plain_dynamics {
            self.state = dynamics::rk4_step(&self.body, &self.state, &command, DT_S);
            self.rotors = command;
        } else {
            let air = self.gusts.as_ref().map_or((0.0, 0.0), Gusts::air_velocity);
            (self.state, self.rotors) = dynamics::rk4_step_plant(
                &self.body,
                &self.state,
                &self.rotors,
                &command,
                self.params.plant.rotor_tau_s,
                air,
                DT_S,
            );
            if let Some(g) = &mut self.gusts {
                g.advance();
            }
        }
        self.advance_clock();
        if let Some(n) = &mut self.noise {
            self.measured = n.measure(&self.state);
        }
        let obs = controller::observation(self.sensed(), &self.reference, gains);
        self.score(obs)
    }

    /// `n ← n + 1`, `t ← n·dt`, the reference at the new `t`.
    #[inline(always)]
    fn advance_clock(&mut self) {
        self.steps += 1;
        self.time_s = self.steps as f64 * DT_S;
        self.reference = self.task.reference(self.time_s);
    }

    /// `d` (true state), ISE/ITSE, the checks and the reward, around `observation`.
    #[inline(always)]
    fn score(&mut self, observation: [f64; 6]) -> StepResult {
        let d_prev = self.distance_m;
        let d = self.position_error();
        self.distance_m = d;
        let d2dt = d * d * DT_S;
        self.ise += d2dt;
        self.itse += self.time_s * d2dt;

        if self.plain_episode {
            let (outcome, reward) = self.judge(d, d_prev);
            return StepResult {
                observation,
                reward,
                terminated: outcome != Outcome::None,
                truncated: false,
                outcome,
            };
        }
        let (outcome, reward) = match self.setup.reward {
            RewardMode::Paper => self.judge(d, d_prev),
            RewardMode::BaselineNormalised => self.judge_normalised(d),
        };
        let terminated = outcome != Outcome::None;
        StepResult {
            observation,
            reward,
            terminated,
            truncated: !terminated && self.limit_steps.is_some_and(|n| self.steps >= n),
            outcome,
        }
    }

    /// SPEC 5.3's reward: deviation (`d` beyond the setup's limit, 10 m unless a training
    /// margin is set, or a non-finite state) ends with `−min(1000, 10 × remaining steps)`;
    /// otherwise `max(−0.1·d²/d̄²_base, −10)`.
    fn judge_normalised(&self, d: f64) -> (Outcome, f64) {
        if d.is_nan() || d > self.setup.deviation_limit_m {
            let remaining = self.limit_steps.unwrap_or(0).saturating_sub(self.steps);
            return (
                Outcome::Deviation,
                -(10.0 * f64::from(remaining)).min(1000.0),
            );
        }
        let r = -0.1 * d * d / self.baseline_d2_m2;
        (Outcome::None, r.max(NORMALISED_REWARD_FLOOR))
    }

    /// The baseline controller's mean `d²` over this episode's horizon with this episode's
    /// draws (normalised reward only; else 0), m².
    pub fn baseline_d2_m2(&self) -> f64 {
        self.baseline_d2_m2
    }

    /// The episode setup (task family and reward mode).
    pub fn setup(&self) -> EpisodeSetup {
        self.setup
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

    /// Current plant state (the true one; see [`QuadEnv::measured_state`]).
    pub fn state(&self) -> &State {
        &self.state
    }

    /// The state the controller and the observation see: the true state plus this step's
    /// sensor noise (the true state when the noise is off).
    pub fn measured_state(&self) -> &State {
        self.sensed()
    }

    /// Actual rotor thrusts: with rotor lag the lag's state, otherwise the last command (at
    /// reset: hover, `m·g/2` each), N.
    pub fn rotor_thrusts(&self) -> &Thrusts {
        &self.rotors
    }

    /// The true body's mass now (nominal × mass factor, × the payload factor once it
    /// happened), kg.
    pub fn body_mass_kg(&self) -> f64 {
        self.body.mass_kg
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

/// Hover thrust per rotor of the nominal plant, `m·g/2` each.
fn hover_rotors(params: &QuadParams) -> Thrusts {
    let half = params.hover_thrust_n() / 2.0;
    Thrusts {
        t1_n: half,
        t2_n: half,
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

    fn noisy() -> QuadParams {
        QuadParams::REAL
    }

    #[test]
    fn same_seed_same_flight_other_seed_other_flight() {
        let fly = |seed: u64| {
            let mut env = QuadEnv::new(noisy(), Task::training());
            let mut obs = vec![env.reset(seed)];
            for _ in 0..200 {
                obs.push(env.step(&[0.0; 6]).observation);
            }
            (obs, *env.state(), env.ise())
        };
        assert_eq!(fly(3), fly(3));
        assert_ne!(fly(3).1, fly(4).1);
        // Reset replays the episode: the draws restart with the seed.
        let mut env = QuadEnv::new(noisy(), Task::training());
        let a = env.reset(9);
        env.step(&[0.5; 6]);
        assert_eq!(env.reset(9), a);
    }

    #[test]
    fn every_controller_sees_the_same_draws() {
        // Two different gain sequences on the same seed: the sensor offsets (measured − true)
        // agree step by step, since the draws do not depend on the flight.
        let mut a = QuadEnv::new(noisy(), Task::training());
        let mut b = QuadEnv::new(noisy(), Task::training());
        a.reset(5);
        b.reset(5);
        for k in 0..300 {
            a.step(&[0.0; 6]);
            b.step(&[if k % 2 == 0 { 1.0 } else { -1.0 }; 6]);
            let (ma, ta) = (a.measured_state().to_array(), a.state().to_array());
            let (mb, tb) = (b.measured_state().to_array(), b.state().to_array());
            for i in 0..6 {
                let (na, nb) = (ma[i] - ta[i], mb[i] - tb[i]);
                assert!(
                    (na - nb).abs() < 1e-12,
                    "step {k} channel {i}: {na} vs {nb}"
                );
            }
        }
        assert_ne!(a.state(), b.state(), "the flights themselves differ");
    }

    #[test]
    fn noise_reaches_the_observation_but_not_the_error_measures() {
        let mut env = QuadEnv::new(noisy(), Task::training());
        let o0 = env.reset(1);
        assert_eq!(
            o0,
            controller::observation(env.measured_state(), env.reference(), &Gains::baseline())
        );
        assert_ne!(env.measured_state(), env.state());
        let mut ise = 0.0;
        for _ in 0..100 {
            let r = env.step(&[0.0; 6]);
            assert_eq!(
                r.observation,
                controller::observation(env.measured_state(), env.reference(), env.gains())
            );
            let (ex, ey) = (
                env.state().px - env.reference().x_m,
                env.state().py - env.reference().y_m,
            );
            let d = (ex * ex + ey * ey).sqrt();
            assert_eq!(env.distance_m(), d, "d uses the true state");
            ise += d * d * DT_S;
        }
        assert!((env.ise() - ise).abs() < 1e-15);
    }

    #[test]
    fn payload_change_happens_at_its_time() {
        // Hover on the reference; from t = 0.5 s the mass is 1.2 × 2.5 kg. Until then the
        // hover is exact; the first heavier step starts at rest with the nominal hover thrust,
        // so v̇y = g·(1/1.2 − 1) (drag changes it by O(Cdv·dt/m) ≈ 1e-3 relative).
        let mut p = QuadParams::default();
        p.plant.payload = crate::plant::PayloadChange {
            at_s: 0.5,
            mass_factor: 1.2,
        };
        let mut env = QuadEnv::new(p, Task::step_to(0.0, 0.0));
        for _ in 0..50 {
            env.step(&[0.0; 6]);
        }
        assert_eq!(*env.state(), State::default());
        assert_eq!(env.body_mass_kg(), 2.5);
        env.step(&[0.0; 6]);
        assert_eq!(env.body_mass_kg(), 2.5 * 1.2);
        let expected = 9.807 * (1.0 / 1.2 - 1.0) * DT_S;
        assert!(
            (env.state().vy / expected - 1.0).abs() < 2e-3,
            "{} vs {expected}",
            env.state().vy
        );
        env.reset(0);
        assert_eq!(env.body_mass_kg(), 2.5, "reset restores the mass");
    }

    #[test]
    fn mass_and_inertia_factors_scale_the_body_only() {
        let mut p = QuadParams::default();
        p.plant.mass_factor = 1.25;
        p.plant.inertia_factor = 2.0;
        let mut env = QuadEnv::new(p, Task::step_to(0.0, 0.0));
        assert_eq!(env.body_mass_kg(), 2.5 * 1.25);
        // The controller is nominal: at the reference it commands m·g, so the heavier body sinks.
        env.step(&[0.0; 6]);
        let expected = 9.807 * (1.0 / 1.25 - 1.0) * DT_S;
        assert!((env.state().vy / expected - 1.0).abs() < 2e-3);
        // Double inertia: the first step of a sideways step turns about half as fast.
        let run = |inertia_factor: f64| {
            let mut p = QuadParams::default();
            p.plant.inertia_factor = inertia_factor;
            let mut env = QuadEnv::new(p, Task::step_to(1.0, 0.0));
            env.step(&[0.0; 6]);
            env.state().omega
        };
        let ratio = run(2.0) / run(1.0);
        assert!((ratio - 0.5).abs() < 1e-3, "{ratio}");
    }

    #[test]
    fn rotors_start_at_hover_and_lag() {
        let mut env = QuadEnv::new(QuadParams::REAL, Task::training());
        env.reset(0);
        let half = 2.5 * 9.807 / 2.0;
        assert_eq!(
            *env.rotor_thrusts(),
            Thrusts {
                t1_n: half,
                t2_n: half
            }
        );
        env.step(&[0.0; 6]);
        // The first command of the unit step is T1 = 0.8·m·g (clamped), T2 ≈ 2.7 N (with the
        // noisy measurement, near it): after 10 ms of a 40 ms lag the rotors are on their way.
        let r = env.rotor_thrusts();
        assert!(r.t1_n > half && r.t1_n < 0.8 * 2.0 * half, "{r:?}");
        assert!(r.t2_n < half && r.t2_n > 2.0, "{r:?}");
    }

    #[test]
    fn gusts_move_a_hovering_vehicle() {
        let mut p = QuadParams::default();
        p.plant.wind.gust_sigma_m_s = 2.0;
        let flight = |seed| {
            let mut env = QuadEnv::new(p, Task::step_to(0.0, 0.0));
            env.reset(seed);
            for _ in 0..100 {
                env.step(&[0.0; 6]);
            }
            *env.state()
        };
        assert_ne!(flight(1), State::default());
        assert_eq!(flight(1), flight(1));
        assert_ne!(flight(1), flight(2));
    }

    fn mix(reward: RewardMode) -> EpisodeSetup {
        EpisodeSetup {
            family: TaskFamily::Mix,
            reward,
            ..Default::default()
        }
    }

    #[test]
    fn mix_draws_a_task_per_reset_and_truncates_at_its_limit() {
        let mut env = QuadEnv::with_setup(
            QuadParams::default(),
            Task::training(),
            mix(RewardMode::Paper),
        );
        for seed in [3u64, 4, 5] {
            env.reset(seed);
            assert_eq!(*env.task(), crate::mix::mix_task(seed));
            let limit = (env.task().time_limit_s.unwrap() / DT_S).round() as u32;
            for n in 1..=limit {
                let r = env.step(&[0.0; 6]);
                if r.terminated {
                    // The paper's success ending is possible once t ≥ duration.
                    assert_eq!(r.outcome, Outcome::Success);
                    assert!(env.time_s() >= env.task().duration_s);
                    break;
                }
                assert_eq!(r.truncated, n == limit, "seed {seed} step {n}");
            }
        }
    }

    #[test]
    fn the_baseline_scores_minus_a_tenth_per_step_on_its_own_normalisation() {
        // With the baseline's own gains on the same draws, Σ −0.1·d²/d̄²_base over the N steps
        // of the horizon is −0.1·N·mean(d²)/d̄²_base = −0.1·N exactly (no step is capped here),
        // on the ideal plant and on the noisy one (the baseline run shares the draws).
        for params in [QuadParams::default(), QuadParams::REAL] {
            let mut env = QuadEnv::with_setup(
                params,
                Task::training(),
                mix(RewardMode::BaselineNormalised),
            );
            for seed in [1u64, 2, 7] {
                env.reset(seed);
                assert!(env.baseline_d2_m2() > 0.0);
                let (mut total, mut n) = (0.0, 0u32);
                loop {
                    let r = env.step_gains(&Gains::baseline());
                    assert!(!r.terminated && r.reward > NORMALISED_REWARD_FLOOR);
                    total += r.reward;
                    n += 1;
                    if r.truncated {
                        break;
                    }
                }
                assert!(
                    (total / (-0.1 * f64::from(n)) - 1.0).abs() < 1e-9,
                    "{}: {total} over {n} steps",
                    env.task().name
                );
            }
        }
    }

    #[test]
    fn normalised_deviation_costs_ten_per_remaining_step() {
        let task = Task {
            time_limit_s: Some(0.5),
            ..Task::step_to(1.0, 0.0)
        };
        let setup = EpisodeSetup {
            family: TaskFamily::Fixed,
            reward: RewardMode::BaselineNormalised,
            ..Default::default()
        };
        let mut env = QuadEnv::with_setup(QuadParams::default(), task, setup);
        let nan = Gains {
            kpw: f64::NAN,
            ..Gains::baseline()
        };
        let r = env.step_gains(&nan);
        // 50 steps in the horizon, 49 left after the first: −min(1000, 490).
        assert_eq!(
            (r.outcome, r.reward, r.terminated),
            (Outcome::Deviation, -490.0, true)
        );
        assert!(!r.truncated);
        let mut env = QuadEnv::with_setup(
            QuadParams::default(),
            Task::training(),
            mix(RewardMode::BaselineNormalised),
        );
        env.reset(0);
        let r = env.step_gains(&nan);
        assert_eq!(r.reward, -1000.0, "capped at 1000");
    }

    #[test]
    fn a_training_margin_ends_the_episode_before_ten_metres() {
        // A reference 7 m away: inside SPEC's 10 m, beyond a 5 m training margin.
        let task = Task {
            time_limit_s: Some(0.5),
            ..Task::step_to(7.0, 0.0)
        };
        let setup = |limit| EpisodeSetup {
            family: TaskFamily::Fixed,
            reward: RewardMode::BaselineNormalised,
            deviation_limit_m: limit,
        };
        let mut env = QuadEnv::with_setup(QuadParams::default(), task, setup(10.0));
        let r = env.step_gains(&Gains::baseline());
        assert_eq!((r.outcome, r.terminated), (Outcome::None, false));
        let mut env = QuadEnv::with_setup(QuadParams::default(), task, setup(5.0));
        let r = env.step_gains(&Gains::baseline());
        // 50 steps in the horizon, 49 left after the first: −min(1000, 490).
        assert_eq!(
            (r.outcome, r.reward, r.terminated),
            (Outcome::Deviation, -490.0, true)
        );
    }

    #[test]
    fn default_setup_is_the_paper() {
        let env = QuadEnv::new(QuadParams::default(), Task::training());
        assert_eq!(env.setup(), EpisodeSetup::default());
        assert_eq!(env.baseline_d2_m2(), 0.0);
    }
}
