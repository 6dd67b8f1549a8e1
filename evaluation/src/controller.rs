//! The gain controller an evaluation flies: the [`Controller`] trait (six gains from the
//! observation, once per control step) and [`StaticGains`], the same gains at every step.

use quadgain_mdp::gains::Gains;

/// Anything that chooses the six gains from the observation, once per control step.
pub trait Controller {
    /// Gains for the next step, given the current observation `[e_x, e_vx, e_θ, e_ω, e_y, e_vy]`.
    fn gains(&mut self, observation: &[f64; 6]) -> Gains;

    /// Called before each evaluated flight (trajectory or safety step); default: nothing.
    fn reset(&mut self) {}
}

/// The same gains at every step — the baseline or any other static tuning.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticGains(pub Gains);

impl StaticGains {
    /// The baseline controller (SPEC 1.3).
    pub fn baseline() -> Self {
        StaticGains(Gains::baseline())
    }
}

impl Controller for StaticGains {
    fn gains(&mut self, _observation: &[f64; 6]) -> Gains {
        self.0
    }
}
