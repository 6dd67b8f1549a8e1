//! Publishing to the actors: the control message (run state, roster, contract) and the
//! policy weights.

use quadgain_protocol::layout::{LAYOUT_ID, N_PARAMS};
use quadgain_protocol::message::{
    ControlMsg, LEARNER_SENDER, MAGIC_CONTROL, MAGIC_WEIGHTS, MsgHeader, Roster, weights_crc32,
};

use super::Learner;
use super::error::LearnerError;

impl Learner {
    pub(super) fn publish_control(&mut self, state: u32) -> Result<(), LearnerError> {
        let c = &self.opts.config;
        let msg = ControlMsg {
            msg: MsgHeader::new(
                MAGIC_CONTROL,
                self.domain.key(),
                self.session,
                LEARNER_SENDER,
                self.ppo.policy_version(),
                self.control_seq,
            ),
            state,
            mode: c.run.mode.code(),
            seed: c.ppo.seed,
            n_steps: c.ppo.n_steps as u32,
            n_params: N_PARAMS as u32,
            layout_id: LAYOUT_ID,
            total_steps: c.ppo.total_timesteps,
            roster: Roster::of(self.roster.iter().map(|(&id, m)| (id, m.incarnation))),
            contract: self.contract,
        };
        self.roster_published = true;
        self.control_seq += 1;
        self.ports
            .control
            .send_copy(msg)
            .map_err(|e| LearnerError::Port(format!("send control: {e:?}")))?;
        self.ports
            .wake_actors
            .notify()
            .map_err(|e| LearnerError::Port(format!("notify actors: {e:?}")))?;
        Ok(())
    }

    pub(super) fn publish_weights(&mut self) -> Result<(), LearnerError> {
        let params = self.ppo.params();
        let mut sample = self
            .ports
            .weights
            .loan_slice(N_PARAMS)
            .map_err(|e| LearnerError::Port(format!("loan weights: {e:?}")))?;
        sample.payload_mut().copy_from_slice(params);
        let crc32 = weights_crc32(params);
        *sample.user_header_mut() = quadgain_protocol::message::WeightsHeader {
            msg: MsgHeader::new(
                MAGIC_WEIGHTS,
                self.domain.key(),
                self.session,
                LEARNER_SENDER,
                self.ppo.policy_version(),
                self.weights_seq,
            ),
            layout_id: LAYOUT_ID,
            n_params: N_PARAMS as u32,
            crc32,
        };
        self.weights_seq += 1;
        sample
            .send()
            .map_err(|e| LearnerError::Port(format!("send weights: {e:?}")))?;
        self.ports
            .wake_actors
            .notify()
            .map_err(|e| LearnerError::Port(format!("notify actors: {e:?}")))?;
        Ok(())
    }
}
