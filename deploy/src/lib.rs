//! Launch tooling: resolves a run's configuration, starts and supervises the learner and its
//! actors as separate processes, stops them all on Ctrl-C, then evaluates the final checkpoint.

pub mod launch;
pub mod run_id;
