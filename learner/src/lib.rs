//! PPO learner: losses and gradients, optimiser, checkpoints and metrics.
//!
//! Stable-Baselines3-equivalent PPO (SPEC section 2, `shared/notes/ppo-sb3.md`) over the flat
//! parameter vector of [`quadgain_protocol::layout`]:
//! [`config`] (hyperparameters), [`init`] (orthogonal init), [`rollout_buffer`] and [`gae`]
//! (samples and advantages), [`loss`] and [`backward`] (the loss and its hand-written
//! gradient), [`adam`], [`ppo`] (the update), [`stats`] (episode counters), [`assemble`]
//! (fragments into a rollout buffer), and the learner process: [`run_config`] and [`service`],
//! which also writes [`tensorboard`] event files. It links the contract (`quadgain_protocol`)
//! alone: never the MDP, the actor or the evaluation (the in-process loop and the seed studies
//! that need them live in `quadgain-study`).

pub mod adam;
pub mod assemble;
pub mod backward;
pub mod breakdown;
pub mod ckpt_writer;
pub mod config;
pub mod gae;
pub mod init;
pub mod loss;
pub mod lr_schedule;

pub mod ppo;
pub mod rollout_buffer;
pub mod stats;
pub mod synthetic;
pub mod tensorboard;
pub mod two_core;

pub use config::{ConfigError, PpoConfig};
pub use ppo::{Ppo, PpoError, UpdateStats};
pub use rollout_buffer::RolloutBuffer;
pub mod run_config;
pub mod service;
