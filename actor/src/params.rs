//! Physical parameters of the planar quadrotor (SPEC 1.1) and the gain ranges of the action map (SPEC 1.3).

use crate::noise::SensorNoise;
use crate::plant::PlantOptions;
use serde::{Deserialize, Serialize};

/// Physical parameters of the planar quadrotor plant, SI units, and the options of the
/// realistic plant (SPEC 5.2).
///
/// `Default` is the SPEC 1.1 plant exactly (every option off); [`QuadParams::REAL`] is SPEC
/// 5.2's "real" plant. The first seven fields are the *nominal* plant, which the controller
/// also uses; `plant` perturbs the true body.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct QuadParams {
    /// Mass `m`, kg. Default: 2.5.
    pub mass_kg: f64,
    /// Moment of inertia `I` about the out-of-plane axis, kg·m². Default: 1.0.
    pub inertia_kg_m2: f64,
    /// Arm length `l` from the centre to each rotor, m. Default: 1.0.
    pub arm_m: f64,
    /// Gravitational acceleration `g`, m/s². Default: 9.807.
    pub gravity_m_s2: f64,
    /// Linear drag coefficient `Cdv`, N·s/m (force = −Cdv·v). Default: 0.25.
    pub drag_linear: f64,
    /// Angular drag coefficient `Cdω`, N·m·s/rad (torque = −Cdω·ω). Default: 0.02255.
    pub drag_angular: f64,
    /// Upper thrust limit of each rotor as a multiple of the hover weight `m·g`, dimensionless;
    /// each rotor is clamped to `[0, rotor_max_factor·m·g]` N. Default: 1.0.
    pub rotor_max_factor: f64,
    /// Rotor lag, sensor noise, mass/inertia factors, payload change, wind. Default: all off.
    #[serde(default)]
    pub plant: PlantOptions,
}

impl QuadParams {
    /// The SPEC 1.1 plant.
    pub const SPEC: QuadParams = QuadParams {
        mass_kg: 2.5,
        inertia_kg_m2: 1.0,
        arm_m: 1.0,
        gravity_m_s2: 9.807,
        drag_linear: 0.25,
        drag_angular: 0.02255,
        rotor_max_factor: 1.0,
        plant: PlantOptions::IDEAL,
    };

    /// SPEC 5.2's "real" plant: rotor lag 0.04 s, rotors up to 0.8·m·g (thrust-to-weight
    /// 1.6), sensor noise σ = 0.05 m, 0.1 m/s, 0.01 rad, 0.05 rad/s; no wind.
    pub const REAL: QuadParams = QuadParams {
        rotor_max_factor: 0.8,
        plant: PlantOptions {
            rotor_tau_s: 0.04,
            noise: SensorNoise::REAL,
            ..PlantOptions::IDEAL
        },
        ..QuadParams::SPEC
    };

    /// `ideal` or `real` when this is exactly that preset, else `custom`.
    pub fn plant_name(&self) -> &'static str {
        if *self == QuadParams::SPEC {
            "ideal"
        } else if *self == QuadParams::REAL {
            "real"
        } else {
            "custom"
        }
    }

    /// Total thrust that balances gravity, `m·g`, N.
    pub fn hover_thrust_n(&self) -> f64 {
        self.mass_kg * self.gravity_m_s2
    }

    /// Upper thrust limit of one rotor, `rotor_max_factor·m·g`, N (of the nominal mass: the
    /// rotors do not change with the payload).
    pub fn rotor_max_n(&self) -> f64 {
        self.rotor_max_factor * self.mass_kg * self.gravity_m_s2
    }
}

impl Default for QuadParams {
    fn default() -> Self {
        Self::SPEC
    }
}

/// Closed interval `[lo, hi]` of one gain; `lo` is reached at action −1, `hi` at +1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GainRange {
    /// Gain at action −1, in the gain's unit.
    pub lo: f64,
    /// Gain at action +1, in the gain's unit.
    pub hi: f64,
}

impl GainRange {
    /// Whether `value` lies in `[lo, hi]` (false for NaN).
    pub fn contains(&self, value: f64) -> bool {
        self.lo <= value && value <= self.hi
    }

    /// Linear map of an action component: `lo + (a + 1)/2 · (hi − lo)`; `a` is not clipped here.
    pub fn map(&self, a: f64) -> f64 {
        self.lo + (a + 1.0) / 2.0 * (self.hi - self.lo)
    }
}

/// Range of each of the six gains the action maps onto (SPEC 1.3).
///
/// `Default` is the SPEC table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GainRanges {
    /// Position gain `Kpx`, 1/s. Default: [0.5, 2.0].
    pub kpx: GainRange,
    /// Horizontal velocity gain `KpVx`, rad·s/m (negative: a positive tilt θ accelerates towards −x). Default: [−0.5, −0.1].
    pub kpvx: GainRange,
    /// Attitude gain `Kpθ`, 1/s. Default: [5.0, 10.0].
    pub kpth: GainRange,
    /// Rate gain `Kpω`, N·s/rad (thrust difference per rate error). Default: [10.0, 16.0].
    pub kpw: GainRange,
    /// Vertical position gain `Kpy`, 1/s. Default: [0.5, 3.0].
    pub kpy: GainRange,
    /// Vertical velocity gain `KpVy`, N·s/m (collective thrust per velocity error). Default: [5.0, 15.0].
    pub kpvy: GainRange,
}

impl GainRanges {
    /// The SPEC 1.3 table.
    pub const SPEC: GainRanges = GainRanges {
        kpx: GainRange { lo: 0.5, hi: 2.0 },
        kpvx: GainRange { lo: -0.5, hi: -0.1 },
        kpth: GainRange { lo: 5.0, hi: 10.0 },
        kpw: GainRange { lo: 10.0, hi: 16.0 },
        kpy: GainRange { lo: 0.5, hi: 3.0 },
        kpvy: GainRange { lo: 5.0, hi: 15.0 },
    };

    /// The six ranges in the action order `[Kpx, KpVx, Kpθ, Kpω, Kpy, KpVy]`.
    pub fn to_array(&self) -> [GainRange; 6] {
        [
            self.kpx, self.kpvx, self.kpth, self.kpw, self.kpy, self.kpvy,
        ]
    }
}

impl Default for GainRanges {
    fn default() -> Self {
        Self::SPEC
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_defaults() {
        let p = QuadParams::default();
        assert_eq!(p.hover_thrust_n(), 2.5 * 9.807);
        assert_eq!(p.rotor_max_n(), 2.5 * 9.807);
        assert_eq!(p.plant_name(), "ideal");
        assert_eq!(QuadParams::REAL.plant_name(), "real");
        assert_eq!(QuadParams::REAL.rotor_max_n(), 0.8 * 2.5 * 9.807);
        let mut q = QuadParams::REAL;
        q.plant.mass_factor = 1.1;
        assert_eq!(q.plant_name(), "custom");
        let r = GainRanges::default().to_array();
        assert_eq!(r[1], GainRange { lo: -0.5, hi: -0.1 });
        assert_eq!(r[5], GainRange { lo: 5.0, hi: 15.0 });
    }

    #[test]
    fn range_map_and_contains() {
        let r = GainRange { lo: 10.0, hi: 16.0 };
        assert_eq!(r.map(-1.0), 10.0);
        assert_eq!(r.map(0.0), 13.0);
        assert_eq!(r.map(1.0), 16.0);
        assert!(r.contains(10.0) && r.contains(16.0));
        assert!(!r.contains(16.000001) && !r.contains(f64::NAN));
    }
}
