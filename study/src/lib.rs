//! Training without the processes, for reference and for studies over many seeds:
//! [`inproc`] (the single-process loop the service is tested against) and [`seed_study`] (many
//! seeds trained side by side, each evaluated, and judged together).

pub mod inproc;
pub mod seed_study;

pub use inproc::{InprocTrainer, UpdateLog};
