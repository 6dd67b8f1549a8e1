//! The quadrotor environment, its cascaded controller, tasks, rollouts and evaluation.
//!
//! SPEC sections 1 and 5.1: [`params`] (plant and gain ranges), [`gains`] (action → gains),
//! [`dynamics`] (rigid body + RK4), [`controller`] (cascaded P law), [`task`] (references),
//! [`env`](mod@env) / [`vec_env`] (the MDP), [`eval`] (evaluation and safety envelope), [`plots`],
//! [`follow`] (the live evaluator of a training run) and [`curve`] (its figure).

pub mod controller;
pub mod curve;
pub mod dynamics;
pub mod env;
pub mod eval;
pub mod follow;
pub mod gains;
pub mod params;
pub mod plots;
pub mod policy;
pub mod report;
pub mod rollout;
pub mod service;
pub mod task;
pub mod vec_env;

pub use dynamics::{DT_S, State, Thrusts};
pub use env::{Outcome, QuadEnv, StepResult};
pub use eval::{
    Controller, ControllerChoice, EvalReport, StaticGains, Trace, TrajectoryScore, evaluate,
    safety_divergences,
};
pub use gains::{GainError, Gains};
pub use params::{GainRange, GainRanges, QuadParams};
pub use policy::PolicyController;
pub use quadgain_protocol::{ACT_DIM, OBS_DIM};
pub use task::{Reference, Task};
pub use vec_env::{VecEnv, VecStep};
