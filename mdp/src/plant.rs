//! Options of the realistic plant (SPEC 5.2): rotor lag, sensor noise, mass and inertia
//! factors, a payload change and wind. The named presets and the `[env]` table that selects
//! them are the contract's (`quadgain_protocol::env_config`); `QuadParams::from_env` applies one.
//!
//! Every option is off by default, and off is SPEC 1.1 exactly (the environment then takes
//! the same code path, bit for bit, as before the options existed).

use crate::noise::SensorNoise;
use crate::wind::Wind;
use serde::{Deserialize, Serialize};

/// A mid-flight payload change: from `at_s` on, the body's mass is multiplied by
/// `mass_factor` (a load picked up or dropped at the centre of mass: mass only, the inertia
/// is unchanged). `mass_factor = 1` is off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PayloadChange {
    /// Time after reset from which the change applies, s (the first step that starts at
    /// `t ≥ at_s` flies with it). Default: 0.
    pub at_s: f64,
    /// Factor on the mass from `at_s` on, dimensionless. Default: 1 (off).
    pub mass_factor: f64,
}

impl PayloadChange {
    /// No payload change.
    pub const OFF: PayloadChange = PayloadChange {
        at_s: 0.0,
        mass_factor: 1.0,
    };

    /// Whether the change does anything.
    pub fn is_on(&self) -> bool {
        self.mass_factor != 1.0
    }
}

/// Options of the plant beyond SPEC 1.1. `Default` (= [`PlantOptions::IDEAL`]) is every option
/// off. The per-rotor thrust limit is [`crate::params::QuadParams::rotor_max_factor`].
///
/// The controller always works with the nominal parameters of [`crate::params::QuadParams`] (its hover
/// feed-forward is the nominal `m·g`); the factors and the payload change the true body only.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlantOptions {
    /// Rotor time constant `τ`, s: each rotor's thrust follows its command through
    /// `Ṫi = (Ti_cmd − Ti)/τ`, integrated in the RK4 state (8 states), starting at hover thrust
    /// `m·g/2` per rotor, the commands held over the step. 0 = no lag (thrust = command).
    /// Default: 0. "real": 0.04.
    pub rotor_tau_s: f64,
    /// Sensor noise added to the state the controller and the observation see. Default: off.
    pub noise: SensorNoise,
    /// Factor on the true mass, dimensionless. Default: 1.
    pub mass_factor: f64,
    /// Factor on the true moment of inertia, dimensionless. Default: 1.
    pub inertia_factor: f64,
    /// Mid-flight payload change. Default: off.
    pub payload: PayloadChange,
    /// Wind: mean and Ornstein–Uhlenbeck gusts. Default: none.
    pub wind: Wind,
}

impl PlantOptions {
    /// Every option off: SPEC 1.1.
    pub const IDEAL: PlantOptions = PlantOptions {
        rotor_tau_s: 0.0,
        noise: SensorNoise::OFF,
        mass_factor: 1.0,
        inertia_factor: 1.0,
        payload: PayloadChange::OFF,
        wind: Wind::CALM,
    };

    /// Whether the rotors lag their commands.
    pub fn has_lag(&self) -> bool {
        self.rotor_tau_s > 0.0
    }

    /// Whether every option is off (SPEC 1.1 exactly).
    pub fn is_ideal(&self) -> bool {
        *self == PlantOptions::IDEAL
    }
}

impl Default for PlantOptions {
    fn default() -> Self {
        Self::IDEAL
    }
}
