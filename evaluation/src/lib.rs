//! Evaluation of controllers on the MDP: the paper's table, the suite and the safety envelope,
//! tuned static gains and gain schedules, checkpoint selection, the run report and its figures,
//! and the live follower of a training run.
//!
//! [`controller`] (the gain controller an evaluation flies, and static gains), [`eval`] (the
//! paper's evaluation and safety envelope), [`policy`] (a checkpoint's policy as a controller),
//! [`suite`] (trajectories × noise seeds, held-out steps; SPEC 5.4), [`tune`] (tuned static
//! gains and schedules), [`static_file`] (reading `static.json`), [`schedule`] (the
//! error-magnitude gain schedule),
//! [`select`] (choosing a run's checkpoint), [`report`] (a run's table and figures), [`plots`],
//! [`follow`] (the live evaluator of a training run), [`curve`] (its figure) and [`job`] (the
//! job of `quadgain-eval`: evaluate, tune or fly the suite, with its output; [`output`] checks
//! that its outputs can be written before it starts). A new metric
//! goes into [`eval`] (`TrajectoryScore`) and, if it belongs in the table, [`report`].

pub mod controller;
pub mod curve;
pub mod eval;
pub mod follow;
pub mod job;
pub mod output;
pub mod plots;
pub mod policy;
pub mod report;
pub mod schedule;
pub mod select;
pub mod static_file;
pub mod suite;
pub mod tune;

pub use controller::{Controller, StaticGains};
pub use eval::{
    ControllerChoice, EvalReport, PAPER_REDUCTION_PCT, Safety, Trace, TrajectoryScore, evaluate,
    safety, safety_divergences,
};
pub use policy::PolicyController;
