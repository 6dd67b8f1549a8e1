//! Physical parameters of the planar quadrotor (SPEC 1.1), the named plants of SPEC 5.2, and
//! the plant of a run's `[env]` table.

use crate::noise::SensorNoise;
use crate::plant::PlantOptions;
use quadgain_protocol::env_config::{EnvConfig, EnvConfigError, PlantPreset};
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

    /// The plant of a preset.
    pub fn of_preset(preset: PlantPreset) -> QuadParams {
        match preset {
            PlantPreset::Ideal => QuadParams::SPEC,
            PlantPreset::Real => QuadParams::REAL,
        }
    }

    /// The plant of an `[env]` table: its preset with every given override applied, after
    /// [`EnvConfig::validate`] (the error names the first bad key).
    pub fn from_env(env: &EnvConfig) -> Result<QuadParams, EnvConfigError> {
        env.validate()?;
        let mut p = QuadParams::of_preset(env.plant);
        let o = &mut p.plant;
        let set = |slot: &mut f64, v: Option<f64>| {
            if let Some(v) = v {
                *slot = v;
            }
        };
        set(&mut o.rotor_tau_s, env.rotor_tau_s);
        set(&mut p.rotor_max_factor, env.rotor_max);
        set(&mut o.noise.pos_m, env.noise_pos_m);
        set(&mut o.noise.vel_m_s, env.noise_vel_m_s);
        set(&mut o.noise.att_rad, env.noise_att_rad);
        set(&mut o.noise.rate_rad_s, env.noise_rate_rad_s);
        set(&mut o.mass_factor, env.mass_factor);
        set(&mut o.inertia_factor, env.inertia_factor);
        set(&mut o.payload.mass_factor, env.payload_mass_factor);
        set(&mut o.payload.at_s, env.payload_at_s);
        set(&mut o.wind.mean_x_m_s, env.wind_x_m_s);
        set(&mut o.wind.mean_y_m_s, env.wind_y_m_s);
        set(&mut o.wind.gust_sigma_m_s, env.gust_sigma_m_s);
        set(&mut o.wind.gust_tau_s, env.gust_tau_s);
        Ok(p)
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

#[cfg(test)]
mod tests {
    use super::*;

    use crate::wind::Wind;
    use quadgain_protocol::action_map::{GainRange, GainRanges};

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
    fn ideal_is_spec_and_real_is_spec_5_2() {
        assert_eq!(
            QuadParams::from_env(&EnvConfig::default()).unwrap(),
            QuadParams::default()
        );
        assert!(QuadParams::default().plant.is_ideal());
        let r = QuadParams::from_env(&EnvConfig::preset(PlantPreset::Real)).unwrap();
        assert_eq!(r.rotor_max_factor, 0.8);
        assert_eq!(r.plant.rotor_tau_s, 0.04);
        assert_eq!(
            r.plant.noise,
            SensorNoise {
                pos_m: 0.05,
                vel_m_s: 0.1,
                att_rad: 0.01,
                rate_rad_s: 0.05
            }
        );
        assert_eq!(r.plant.wind, Wind::CALM);
        assert_eq!((r.mass_kg, r.inertia_kg_m2), (2.5, 1.0));
    }

    #[test]
    fn overrides_apply_and_bad_values_are_named() {
        let c = EnvConfig {
            plant: PlantPreset::Real,
            noise_pos_m: Some(0.0),
            rotor_max: Some(1.2),
            ..EnvConfig::default()
        };
        let p = QuadParams::from_env(&c).unwrap();
        assert_eq!((p.plant.noise.pos_m, p.rotor_max_factor), (0.0, 1.2));
        assert_eq!(p.plant.noise.vel_m_s, 0.1);
        let bad = EnvConfig {
            rotor_tau_s: Some(-0.1),
            ..EnvConfig::default()
        };
        let e = QuadParams::from_env(&bad).unwrap_err().to_string();
        assert!(
            e.contains("env.rotor_tau_s = -0.1") && e.contains("0.005..=1"),
            "{e}"
        );
        let bad = EnvConfig {
            rotor_max: Some(0.5),
            ..EnvConfig::default()
        };
        assert!(
            QuadParams::from_env(&bad)
                .unwrap_err()
                .to_string()
                .contains("env.rotor_max")
        );
        let bad = EnvConfig {
            gust_sigma_m_s: Some(f64::NAN),
            ..EnvConfig::default()
        };
        assert!(
            QuadParams::from_env(&bad)
                .unwrap_err()
                .to_string()
                .contains("env.gust_sigma_m_s")
        );
    }
}
