//! The contract between every quadgain process: message layouts and their validation, the
//! policy's parameter layout and forward pass, checkpoints, the run's `[env]` table, episode
//! outcomes and their wire codes, the action ↔ gain map, the seed mixer and the iceoryx2
//! transport. It depends on no other crate of the workspace.

/// Observation dimension: `[e_x, e_vx, e_θ, e_ω, e_y, e_vy]` (SPEC 1.3).
pub const OBS_DIM: usize = 6;
/// Action dimension: one entry per gain, in `[-1, 1]` after clipping (SPEC 1.3).
pub const ACT_DIM: usize = 6;

pub mod action_map;
pub mod activation;
pub mod checkpoint;
pub mod contract;
pub mod env_config;
pub mod gemm;
pub mod hash;
pub mod layout;
pub mod lock;
pub mod message;
pub mod mlp;
pub mod mlp_lanes;
pub mod outcome;
mod pod;
pub mod private_fs;
pub mod run_dir;
pub mod runtime_dir;
pub mod seed;
pub mod transport;
