//! The quadrotor environment, its cascaded controller, tasks, rollouts and evaluation.
//!
//! SPEC sections 1 and 5.1: [`params`] (plant and gain ranges), [`gains`] (action → gains),
//! [`dynamics`] (rigid body + RK4), [`controller`] (cascaded P law), [`task`] (references),
//! [`env`](mod@env) / [`vec_env`] (the MDP), [`eval`] (evaluation and safety envelope),
//! [`tune`] (tuned static gains and schedules), [`plots`], [`follow`] (the live evaluator of a
//! training run) and [`curve`] (its figure).
//! SPEC 5.4 and issue 8: [`schedule`] (the error-magnitude gain schedule), [`suite`] (the
//! evaluation suite: trajectories × noise seeds, held-out steps, safety with noise).
//! SPEC 5.2, the realistic plant: [`plant`] (options and presets), [`noise`] (sensor noise),
//! [`wind`] (mean wind and gusts).

pub mod controller;
pub mod curve;
pub mod dynamics;
pub mod env;
pub mod eval;
pub mod follow;
pub mod gains;
pub mod mix;
pub mod noise;
pub mod params;
pub mod plant;
pub mod plots;
pub mod policy;
pub mod report;
pub mod rollout;
pub mod schedule;
pub mod select;
pub mod service;
pub mod suite;
pub mod task;
pub mod tune;
pub mod vec_env;
pub mod wind;

pub use dynamics::{DT_S, State, Thrusts};
pub use env::{EpisodeSetup, Outcome, QuadEnv, RewardMode, StepResult, TaskFamily};
pub use eval::{
    Controller, ControllerChoice, EvalReport, PAPER_REDUCTION_PCT, Safety, StaticGains, Trace,
    TrajectoryScore, evaluate, safety, safety_divergences,
};
pub use gains::{GainError, Gains};
pub use params::{GainRange, GainRanges, QuadParams};
pub use plant::{EnvConfig, PlantError, PlantOptions, PlantPreset};
pub use policy::PolicyController;
pub use quadgain_protocol::{ACT_DIM, OBS_DIM};
pub use task::{Reference, Task};
pub use vec_env::{VecEnv, VecStep};
