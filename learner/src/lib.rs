//! PPO learner: losses and gradients, optimiser, checkpoints and metrics.
