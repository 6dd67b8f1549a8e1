//! Small iceoryx2 helpers of the glue: publishing what came over the link on local ports.

use iceoryx2::node::Node;
use iceoryx2::port::notifier::Notifier;
use quadgain_protocol::message::{
    ControlMsg, FragmentHeader, StateHeader, StepRecord, WeightsHeader,
};
use quadgain_protocol::transport::{
    FragmentPublisher, Ipc, LearnerPorts, OpenError, RunDomain, SenderPorts, StatePublisher,
};

use crate::BridgeError;

/// Node name of the actor host's link reader (not an actor name: no learner counts it).
pub const LINK_NODE: &str = "bridge-link";

/// Maps a port failure to a [`BridgeError::Port`] naming what was done.
pub fn port<E: core::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> BridgeError {
    move |e| BridgeError::Port(format!("{what}: {e:?}"))
}

/// A notifier of the local `wake_learner` event in a node of its own.
pub fn wake_learner_notifier(domain: &RunDomain) -> Result<(Node<Ipc>, Notifier<Ipc>), OpenError> {
    quadgain_protocol::transport::wake_learner_notifier(domain, LINK_NODE)
}

/// Publish weights on the actor host's weights service and wake the local actors.
pub fn publish_weights(
    ports: &LearnerPorts,
    header: &WeightsHeader,
    params: &[f32],
) -> Result<(), BridgeError> {
    let mut sample = ports
        .weights
        .loan_slice_uninit(params.len())
        .map_err(port("loan weights"))?;
    *sample.user_header_mut() = *header;
    let sample = sample.write_from_slice(params);
    sample.send().map_err(port("send weights"))?;
    ports.wake_actors.notify().map_err(port("wake actors"))?;
    Ok(())
}

/// Publish a control message on the actor host's control service and wake the local actors.
pub fn publish_control(ports: &LearnerPorts, msg: &ControlMsg) -> Result<(), BridgeError> {
    ports
        .control
        .send_copy(*msg)
        .map_err(port("send control"))?;
    ports.wake_actors.notify().map_err(port("wake actors"))?;
    Ok(())
}

/// One remote actor on the learner host: its ports and its publishers (made at first use).
pub struct Remote {
    /// The actor host it runs on.
    pub host: u64,
    /// Its node `actor-<id>` and ports.
    pub ports: SenderPorts,
    fragments: Option<(FragmentPublisher, usize)>,
    states: Option<StatePublisher>,
}

impl Remote {
    /// A remote actor on `host` with `ports`.
    pub fn new(host: u64, ports: SenderPorts) -> Self {
        Self {
            host,
            ports,
            fragments: None,
            states: None,
        }
    }

    /// Hand a fragment to the learner; true if some subscriber took it.
    pub fn fragment(
        &mut self,
        header: &FragmentHeader,
        records: &[StepRecord],
    ) -> Result<bool, BridgeError> {
        let n = records.len();
        if self.fragments.as_ref().is_none_or(|(_, cap)| *cap < n) {
            self.fragments = None;
            let p = self.ports.fragment_publisher(n)?;
            self.fragments = Some((p, n.max(1)));
        }
        let (publisher, _) = self
            .fragments
            .as_ref()
            .expect("the publisher was made just above when missing");
        let mut sample = publisher
            .loan_slice_uninit(n)
            .map_err(port("loan fragment"))?;
        *sample.user_header_mut() = *header;
        let reached = sample
            .write_from_slice(records)
            .send()
            .map_err(port("send fragment"))?;
        if reached > 0 {
            self.ports
                .wake_learner
                .notify()
                .map_err(port("wake learner"))?;
        }
        Ok(reached > 0)
    }

    /// Hand an actor state to the learner; true if some subscriber took it.
    pub fn state(&mut self, header: &StateHeader, bytes: &[u8]) -> Result<bool, BridgeError> {
        let publisher = match &self.states {
            Some(p) => p,
            None => self
                .states
                .insert(self.ports.state_publisher(2 * bytes.len())?),
        };
        let mut sample = publisher
            .loan_slice_uninit(bytes.len())
            .map_err(port("loan state"))?;
        *sample.user_header_mut() = *header;
        let reached = sample
            .write_from_slice(bytes)
            .send()
            .map_err(port("send state"))?;
        Ok(reached > 0)
    }

    /// Hand a membership message to the learner.
    pub fn member(&self, msg: &quadgain_protocol::message::MemberMsg) -> Result<bool, BridgeError> {
        let reached = self
            .ports
            .members
            .send_copy(*msg)
            .map_err(port("send member"))?;
        self.ports
            .wake_learner
            .notify()
            .map_err(port("wake learner"))?;
        Ok(reached > 0)
    }
}
