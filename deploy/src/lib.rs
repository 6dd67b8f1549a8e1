//! Launch tooling: resolves a run's configuration, starts and supervises the learner and its
//! actors as separate processes, stops them all on Ctrl-C, then evaluates the final checkpoint
//! ([`run_request`], [`launch`]; a learner-host bridge for remote actors, [`bridge`]; the
//! learner's ledger as a table, [`ledger_table`]; the sweep of stale run domains, bounded in
//! time, [`housekeeping`]); and the end-to-end benchmark built on it ([`bench`]).

pub mod bench;
pub mod bridge;
pub mod housekeeping;
pub mod launch;
pub mod ledger_table;
pub mod run_id;
pub mod run_request;
