//! Options of the realistic plant (SPEC 5.2): rotor lag, sensor noise, mass and inertia
//! factors, a payload change and wind; the named presets `ideal` and `real`; the `[env]`
//! configuration table that selects them.
//!
//! Every option is off by default, and off is SPEC 1.1 exactly (the environment then takes
//! the same code path, bit for bit, as before the options existed).

use crate::env::{EpisodeSetup, RewardMode, TaskFamily};
use crate::noise::SensorNoise;
use crate::params::QuadParams;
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
/// off. The per-rotor thrust limit is [`QuadParams::rotor_max_factor`].
///
/// The controller always works with the nominal parameters of [`QuadParams`] (its hover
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

/// The named plants of SPEC 5.2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlantPreset {
    /// SPEC 1.1: no lag, rotors up to `m·g`, no noise, no wind.
    #[default]
    Ideal,
    /// SPEC 5.2: rotor lag 0.04 s, rotors up to `0.8·m·g` (thrust-to-weight 1.6), sensor noise
    /// σ = 0.05 m, 0.1 m/s, 0.01 rad, 0.05 rad/s.
    Real,
}

impl PlantPreset {
    /// `ideal` or `real`.
    pub fn name(self) -> &'static str {
        match self {
            PlantPreset::Ideal => "ideal",
            PlantPreset::Real => "real",
        }
    }

    /// The plant of this preset.
    pub fn params(self) -> QuadParams {
        match self {
            PlantPreset::Ideal => QuadParams::SPEC,
            PlantPreset::Real => QuadParams::REAL,
        }
    }
}

impl std::str::FromStr for PlantPreset {
    type Err = PlantError;
    fn from_str(s: &str) -> Result<Self, PlantError> {
        match s {
            "ideal" => Ok(PlantPreset::Ideal),
            "real" => Ok(PlantPreset::Real),
            other => Err(PlantError::UnknownPreset(other.to_owned())),
        }
    }
}

/// A plant option that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// Not a preset name.
    #[error("plant {0:?} is unknown: allowed ideal, real")]
    UnknownPreset(String),
    /// A setting that does not fit the others.
    #[error("{key} = {value} is invalid here; allowed: {allowed}")]
    Invalid {
        /// The key, e.g. `env.reward`.
        key: &'static str,
        /// The value given.
        value: String,
        /// What is allowed.
        allowed: &'static str,
    },
    /// A value outside its range.
    #[error("{key} = {value} is out of range; allowed: {allowed}")]
    Range {
        /// The option's key in the `[env]` table, e.g. `env.rotor_tau_s`.
        key: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
}

/// The `[env]` table of a run configuration: a plant preset and optional overrides of each
/// option, the training task family and the reward.
///
/// ```toml
/// [env]
/// plant = "real"        # ideal | real
/// rotor_tau_s = 0.05    # any plant option below overrides the preset's value
/// task = "mix"          # paper | mix
/// reward = "baseline_normalised"   # paper | baseline_normalised (needs task = "mix")
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// The plant preset. Default: `ideal`.
    pub plant: PlantPreset,
    /// Training tasks: `paper` (the unit step of SPEC 1.5) or `mix` (SPEC 5.3). Default: paper.
    pub task: TaskFamily,
    /// Reward: `paper` (SPEC 1.4) or `baseline_normalised` (SPEC 5.3). Default: paper.
    pub reward: RewardMode,
    /// Rotor time constant, s; 0 (off) or 0.005..=1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotor_tau_s: Option<f64>,
    /// Per-rotor thrust limit, × m·g; 0.5 < x ≤ 10.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotor_max: Option<f64>,
    /// Position noise σ, m; 0..=1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_pos_m: Option<f64>,
    /// Velocity noise σ, m/s; 0..=2.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_vel_m_s: Option<f64>,
    /// Attitude noise σ, rad; 0..=0.5.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_att_rad: Option<f64>,
    /// Rate noise σ, rad/s; 0..=5.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_rate_rad_s: Option<f64>,
    /// Factor on the mass; 0.25..=4.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mass_factor: Option<f64>,
    /// Factor on the inertia; 0.25..=4.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inertia_factor: Option<f64>,
    /// Time of the payload change, s; 0..=3600.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub payload_at_s: Option<f64>,
    /// Mass factor of the payload change (1 = off); 0.25..=4.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub payload_mass_factor: Option<f64>,
    /// Mean wind along x, m/s; −20..=20.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wind_x_m_s: Option<f64>,
    /// Mean wind along y, m/s; −20..=20.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wind_y_m_s: Option<f64>,
    /// Stationary standard deviation of the gusts per axis, m/s; 0..=10.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gust_sigma_m_s: Option<f64>,
    /// Correlation time of the gusts, s; 0.01..=100.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gust_tau_s: Option<f64>,
    /// Training safety margin: distance from the reference that ends a training episode as a
    /// deviation (with its penalty), m; 1..=10, default 10 (SPEC 5.3). Needs
    /// `reward = "baseline_normalised"`; evaluation always judges divergence at 10 m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub deviation_limit_m: Option<f64>,
}

/// Checks `value` against `ok`; the error names `key` and `allowed`.
fn check(
    key: &'static str,
    value: f64,
    ok: bool,
    allowed: &'static str,
) -> Result<f64, PlantError> {
    if value.is_finite() && ok {
        Ok(value)
    } else {
        Err(PlantError::Range {
            key,
            value,
            allowed,
        })
    }
}

impl EnvConfig {
    /// A configuration of the preset alone.
    pub fn preset(plant: PlantPreset) -> Self {
        EnvConfig {
            plant,
            ..EnvConfig::default()
        }
    }

    /// The episode setup (task family and reward), checked: the normalised reward needs the
    /// time-limit horizons of `mix`.
    pub fn setup(&self) -> Result<EpisodeSetup, PlantError> {
        if self.reward == RewardMode::BaselineNormalised && self.task != TaskFamily::Mix {
            return Err(PlantError::Invalid {
                key: "env.reward",
                value: "baseline_normalised".to_owned(),
                allowed: "paper with task = \"paper\"; baseline_normalised needs task = \"mix\"",
            });
        }
        let deviation_limit_m = match self.deviation_limit_m {
            None => crate::env::DEVIATION_LIMIT_M,
            Some(_) if self.reward != RewardMode::BaselineNormalised => {
                return Err(PlantError::Invalid {
                    key: "env.deviation_limit_m",
                    value: "set with reward = \"paper\"".to_owned(),
                    allowed: "only with reward = \"baseline_normalised\" (SPEC 1.4 fixes 10 m)",
                });
            }
            Some(v) => check(
                "env.deviation_limit_m",
                v,
                (1.0..=crate::env::DEVIATION_LIMIT_M).contains(&v),
                "1..=10 m",
            )?,
        };
        Ok(EpisodeSetup {
            family: self.task,
            reward: self.reward,
            deviation_limit_m,
        })
    }

    /// The plant: the preset with every given override applied, each checked against its
    /// range (the error names the first bad key).
    pub fn resolve(&self) -> Result<QuadParams, PlantError> {
        let mut p = self.plant.params();
        let o = &mut p.plant;
        if let Some(v) = self.rotor_tau_s {
            o.rotor_tau_s = check(
                "env.rotor_tau_s",
                v,
                v == 0.0 || (0.005..=1.0).contains(&v),
                "0 (off) or 0.005..=1 s",
            )?;
        }
        if let Some(v) = self.rotor_max {
            p.rotor_max_factor = check(
                "env.rotor_max",
                v,
                v > 0.5 && v <= 10.0,
                "0.5 < rotor_max <= 10 (× m·g per rotor; hover needs 0.5)",
            )?;
        }
        let sigma = |key, v: Option<f64>, hi: f64, allowed, cur: f64| match v {
            Some(v) => check(key, v, (0.0..=hi).contains(&v), allowed),
            None => Ok(cur),
        };
        o.noise.pos_m = sigma(
            "env.noise_pos_m",
            self.noise_pos_m,
            1.0,
            "0..=1 m",
            o.noise.pos_m,
        )?;
        o.noise.vel_m_s = sigma(
            "env.noise_vel_m_s",
            self.noise_vel_m_s,
            2.0,
            "0..=2 m/s",
            o.noise.vel_m_s,
        )?;
        o.noise.att_rad = sigma(
            "env.noise_att_rad",
            self.noise_att_rad,
            0.5,
            "0..=0.5 rad",
            o.noise.att_rad,
        )?;
        o.noise.rate_rad_s = sigma(
            "env.noise_rate_rad_s",
            self.noise_rate_rad_s,
            5.0,
            "0..=5 rad/s",
            o.noise.rate_rad_s,
        )?;
        let factor = |key, v: Option<f64>, cur: f64| match v {
            Some(v) => check(key, v, (0.25..=4.0).contains(&v), "0.25..=4"),
            None => Ok(cur),
        };
        o.mass_factor = factor("env.mass_factor", self.mass_factor, o.mass_factor)?;
        o.inertia_factor = factor("env.inertia_factor", self.inertia_factor, o.inertia_factor)?;
        o.payload.mass_factor = factor(
            "env.payload_mass_factor",
            self.payload_mass_factor,
            o.payload.mass_factor,
        )?;
        if let Some(v) = self.payload_at_s {
            o.payload.at_s = check(
                "env.payload_at_s",
                v,
                (0.0..=3600.0).contains(&v),
                "0..=3600 s",
            )?;
        }
        let wind = |key, v: Option<f64>, cur: f64| match v {
            Some(v) => check(key, v, (-20.0..=20.0).contains(&v), "-20..=20 m/s"),
            None => Ok(cur),
        };
        o.wind.mean_x_m_s = wind("env.wind_x_m_s", self.wind_x_m_s, o.wind.mean_x_m_s)?;
        o.wind.mean_y_m_s = wind("env.wind_y_m_s", self.wind_y_m_s, o.wind.mean_y_m_s)?;
        if let Some(v) = self.gust_sigma_m_s {
            o.wind.gust_sigma_m_s = check(
                "env.gust_sigma_m_s",
                v,
                (0.0..=10.0).contains(&v),
                "0..=10 m/s",
            )?;
        }
        if let Some(v) = self.gust_tau_s {
            o.wind.gust_tau_s = check(
                "env.gust_tau_s",
                v,
                (0.01..=100.0).contains(&v),
                "0.01..=100 s",
            )?;
        }
        Ok(p)
    }

    /// Read the `[env]` table of a TOML document (other tables are ignored; a missing `[env]`
    /// is the default, `ideal`). `origin` names the source in errors.
    pub fn from_toml_table(text: &str, origin: &str) -> Result<EnvConfig, String> {
        #[derive(Deserialize)]
        struct Doc {
            #[serde(default)]
            env: EnvConfig,
        }
        let doc: Doc = toml::from_str(text).map_err(|e| format!("{origin}: {}", e.message()))?;
        doc.env.resolve().map_err(|e| format!("{origin}: {e}"))?;
        doc.env.setup().map_err(|e| format!("{origin}: {e}"))?;
        Ok(doc.env)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_is_spec_and_real_is_spec_5_2() {
        assert_eq!(
            EnvConfig::default().resolve().unwrap(),
            QuadParams::default()
        );
        assert!(QuadParams::default().plant.is_ideal());
        let r = EnvConfig::preset(PlantPreset::Real).resolve().unwrap();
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
        let p = c.resolve().unwrap();
        assert_eq!((p.plant.noise.pos_m, p.rotor_max_factor), (0.0, 1.2));
        assert_eq!(p.plant.noise.vel_m_s, 0.1);
        let bad = EnvConfig {
            rotor_tau_s: Some(-0.1),
            ..EnvConfig::default()
        };
        let e = bad.resolve().unwrap_err().to_string();
        assert!(
            e.contains("env.rotor_tau_s = -0.1") && e.contains("0.005..=1"),
            "{e}"
        );
        let bad = EnvConfig {
            rotor_max: Some(0.5),
            ..EnvConfig::default()
        };
        assert!(
            bad.resolve()
                .unwrap_err()
                .to_string()
                .contains("env.rotor_max")
        );
        let bad = EnvConfig {
            gust_sigma_m_s: Some(f64::NAN),
            ..EnvConfig::default()
        };
        assert!(
            bad.resolve()
                .unwrap_err()
                .to_string()
                .contains("env.gust_sigma_m_s")
        );
        let e = "fast".parse::<PlantPreset>().unwrap_err().to_string();
        assert!(e.contains("\"fast\"") && e.contains("ideal, real"), "{e}");
    }

    #[test]
    fn toml_table() {
        let c = EnvConfig::from_toml_table("[run]\nx = 1\n[env]\nplant = \"real\"\n", "f").unwrap();
        assert_eq!(c, EnvConfig::preset(PlantPreset::Real));
        assert_eq!(
            EnvConfig::from_toml_table("", "f").unwrap(),
            EnvConfig::default()
        );
        let e = EnvConfig::from_toml_table("[env]\nplant = \"moon\"\n", "f").unwrap_err();
        assert!(e.contains("moon"), "{e}");
        let e = EnvConfig::from_toml_table("[env]\nrotor_tau = 1\n", "f").unwrap_err();
        assert!(e.contains("rotor_tau"), "{e}");
        let e = EnvConfig::from_toml_table("[env]\nmass_factor = 9.0\n", "f").unwrap_err();
        assert!(e.contains("env.mass_factor = 9"), "{e}");
        let c = EnvConfig::from_toml_table(
            "[env]\ntask = \"mix\"\nreward = \"baseline_normalised\"\n",
            "f",
        )
        .unwrap();
        assert_eq!(
            c.setup().unwrap(),
            EpisodeSetup {
                family: TaskFamily::Mix,
                reward: RewardMode::BaselineNormalised,
                deviation_limit_m: 10.0,
            }
        );
        let c = EnvConfig::from_toml_table(
            "[env]\ntask = \"mix\"\nreward = \"baseline_normalised\"\ndeviation_limit_m = 5.0\n",
            "f",
        )
        .unwrap();
        assert_eq!(c.setup().unwrap().deviation_limit_m, 5.0);
        for bad in ["0.5", "10.5", "nan"] {
            let e = EnvConfig::from_toml_table(
                &format!(
                    "[env]\ntask = \"mix\"\nreward = \"baseline_normalised\"\ndeviation_limit_m = {bad}\n"
                ),
                "f",
            )
            .unwrap_err();
            assert!(
                e.contains("env.deviation_limit_m") && e.contains("1..=10 m"),
                "{e}"
            );
        }
        let e = EnvConfig::from_toml_table("[env]\ndeviation_limit_m = 5.0\n", "f").unwrap_err();
        assert!(
            e.contains("env.deviation_limit_m") && e.contains("baseline_normalised"),
            "{e}"
        );
        assert_eq!(
            EnvConfig::default().setup().unwrap(),
            EpisodeSetup::default()
        );
        let e = EnvConfig::from_toml_table("[env]\nreward = \"baseline_normalised\"\n", "f")
            .unwrap_err();
        assert!(e.contains("env.reward") && e.contains("mix"), "{e}");
        let e = EnvConfig::from_toml_table("[env]\ntask = \"random\"\n", "f").unwrap_err();
        assert!(e.contains("random") && e.contains("mix"), "{e}");
    }
}
