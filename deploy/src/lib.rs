//! Launch tooling: resolves a run's configuration, starts and supervises the learner and its
//! actors as separate processes, stops them all on Ctrl-C, then evaluates the final checkpoint
//! ([`run_request`], [`launch`]); and the end-to-end benchmark built on it ([`bench`]).

pub mod bench;
pub mod launch;
pub mod run_id;
pub mod run_request;
