//! What actors and learner agree on: message layouts, policy parameter layout and the forward pass.

/// Observation dimension: `[e_x, e_vx, e_θ, e_ω, e_y, e_vy]` (SPEC 1.3).
pub const OBS_DIM: usize = 6;
/// Action dimension: one entry per gain, in `[-1, 1]` after clipping (SPEC 1.3).
pub const ACT_DIM: usize = 6;

pub mod checkpoint;
pub mod layout;
pub mod message;
pub mod mlp;
pub mod transport;
