//! The quadrotor environment, its cascaded controller, tasks, rollouts and evaluation.
