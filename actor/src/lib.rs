//! The actor: [`rollout`] steps a vector of MDP environments with the policy and writes the
//! records of a fragment in place, [`service`] is the process that joins a run over iceoryx2,
//! takes the run's contract from the learner and publishes fragments, [`sampler_store`] keeps an
//! actor's sampler position for its restarts.

pub mod rollout;
pub mod sampler_store;
pub mod service;
