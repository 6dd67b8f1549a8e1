//! The trained policy as a gain controller: the Gaussian's mean action, clipped, mapped to gains.

use quadgain_protocol::layout::LAYOUT;
use quadgain_protocol::mlp::{ForwardScratch, deterministic_action};
use quadgain_protocol::{ACT_DIM, OBS_DIM};

use crate::controller::Controller;
use quadgain_mdp::gains::Gains;

/// The evaluation controller of SPEC 1.5: the policy's mean action clipped to `[-1, 1]`.
#[derive(Debug, Clone)]
pub struct PolicyController {
    params: Vec<f32>,
    scratch: ForwardScratch<f32>,
}

impl PolicyController {
    /// A controller driven by `params` (the flat vector of `quadgain_protocol::layout`; the
    /// value net may be absent). `None` if the vector is too short for the policy.
    pub fn new(params: Vec<f32>) -> Option<Self> {
        (params.len() >= LAYOUT.policy_range().end).then(|| Self {
            params,
            scratch: ForwardScratch::new(),
        })
    }

    /// The deterministic action (clipped mean) for an observation.
    pub fn action(&mut self, observation: &[f64; OBS_DIM]) -> [f64; ACT_DIM] {
        let obs = observation.map(|x| x as f32);
        let mut a = [0.0f32; ACT_DIM];
        deterministic_action(&self.params, &obs, &mut self.scratch, &mut a);
        a.map(f64::from)
    }
}

impl Controller for PolicyController {
    fn gains(&mut self, observation: &[f64; OBS_DIM]) -> Gains {
        Gains::from_action(&self.action(observation))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use quadgain_protocol::layout::N_PARAMS;

    #[test]
    fn zero_weights_give_the_baseline_gains() {
        // All-zero weights: mean action 0 everywhere, i.e. the baseline controller.
        let mut p = PolicyController::new(vec![0.0; N_PARAMS]).unwrap();
        assert_eq!(
            p.gains(&[1.0, -2.0, 0.3, 0.1, 5.0, -1.0]),
            Gains::baseline()
        );
    }

    #[test]
    fn output_bias_saturates_to_the_range_ends() {
        // Head bias +5 on every action: clipped to +1, i.e. every gain at its upper end.
        let mut params = vec![0.0; N_PARAMS];
        for b in &mut params[LAYOUT.policy.b3.range()] {
            *b = 5.0;
        }
        let mut p = PolicyController::new(params).unwrap();
        assert_eq!(p.action(&[0.0; 6]), [1.0; 6]);
        assert!(PolicyController::new(vec![0.0; 10]).is_none());
    }
}
