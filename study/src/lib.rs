//! Training without the processes, for reference and for studies over many seeds:
//! [`inproc`] (the single-process loop the service is tested against), [`seed_study`] (many
//! seeds trained side by side, each evaluated, and judged together) and [`study_job`] (the
//! checked study `quadgain-train-inproc` runs, with its checkpoints and `study.json`).

pub mod inproc;
pub mod seed_study;
pub mod study_job;

pub use inproc::{InprocTrainer, UpdateLog};
