//! `quadgain-bridge`: one process per host, the only one that links zenoh, so that a run's
//! actors can run on other hosts than its learner (issue 18).
//!
//! [`wire`] holds the messages on the link between hosts, [`ledger`] the sequence numbers,
//! cumulative acknowledgements and bounded resend window that make every fragment trained on
//! at most once and none lost silently.

pub mod ledger;
pub mod wire;
