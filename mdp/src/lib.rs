//! The quadrotor MDP: pure simulation, no IPC, no files, no plots.
//!
//! SPEC sections 1 and 5: [`params`] (the plant and its presets), [`gains`] (the six gains),
//! [`state`] (the state vector), [`dynamics`] (rigid body + RK4), [`controller`] (cascaded P
//! law), [`task`] (references), [`mix`] (SPEC 5.3's training tracks), [`plant`] (the realistic
//! plant's options), [`noise`] (sensor noise), [`wind`] (mean wind and gusts), [`env`](mod@env)
//! (one environment) and [`vec_env`] (many, stepped together). The `[env]` table, outcomes, the action ↔ gain map and
//! the seed mixer are the contract's (`quadgain_protocol`).
//!
//! A new plant option goes into [`plant`] (its field), `quadgain_protocol::env_config` (its
//! `[env]` key and range) and [`params::QuadParams::from_env`] (applying it).

pub mod controller;
pub mod dynamics;
pub mod env;
pub mod gains;
pub mod mix;
pub mod noise;
pub mod params;
pub mod plant;
pub mod state;
pub mod task;
pub mod vec_env;
pub mod wind;

pub use dynamics::{DT_S, Thrusts};
pub use env::{EpisodeSetup, Outcome, QuadEnv, RewardMode, StepResult, TaskFamily};
pub use gains::{GainError, Gains};
pub use params::QuadParams;
pub use plant::PlantOptions;
pub use quadgain_protocol::action_map::{GainRange, GainRanges};
pub use quadgain_protocol::env_config::{EnvConfig, EnvConfigError, PlantPreset};
pub use quadgain_protocol::{ACT_DIM, OBS_DIM};
pub use state::State;
pub use task::{Reference, Task};
pub use vec_env::{VecEnv, VecStep};
