//! The `[env]` table of a run: the plant preset and its overrides, the training task family
//! and the reward (SPEC 1.4, 5.2, 5.3), checked against their ranges. The learner validates a
//! run's table with it and hands it to every actor in the run's contract ([`crate::contract`]);
//! the MDP crate turns it into a plant.

use serde::{Deserialize, Serialize};

/// Deviation limit: an episode ends when the distance from the reference exceeds it, m
/// (SPEC 1.4; a training margin of SPEC 5.3 may lower it, evaluation never does).
pub const DEVIATION_LIMIT_M: f64 = 10.0;

/// Where an episode's task comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskFamily {
    /// The task given to the environment, every episode (the paper: the unit step). In a
    /// configuration: `paper`.
    #[default]
    #[serde(rename = "paper")]
    Fixed,
    /// SPEC 5.3's "mix": a fresh track drawn from the reset seed every episode
    /// (`quadgain_mdp::mix::mix_task`), with a time-limit horizon.
    Mix,
}

/// How steps are rewarded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardMode {
    /// SPEC 1.4 (the paper's shaped reward, success / deviation / time-out endings).
    #[default]
    Paper,
    /// SPEC 5.3: `max(−0.1·d²/d̄²_base, −10)` per step, `d̄²_base` the baseline controller's mean
    /// `d²` on the same episode with the same draws; `d > 10 m` ends the episode with
    /// `−min(1000, 10 × remaining steps)`; no success ending (the episode runs to its time
    /// limit). Needs a task with a time limit.
    BaselineNormalised,
}

/// The episode setup of an environment beyond the plant: task family and reward mode.
/// `Default` is the paper's (fixed task, SPEC 1.4 reward).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSetup {
    /// Where tasks come from. Default: fixed.
    pub family: TaskFamily,
    /// The reward. Default: the paper's.
    pub reward: RewardMode,
    /// Distance from the reference that ends a training episode as a deviation under the
    /// normalised reward, m. Default [`DEVIATION_LIMIT_M`] (SPEC 5.3's 10 m); a smaller
    /// value is a safety margin for training only — evaluation always judges at 10 m.
    #[serde(default = "default_deviation_limit_m")]
    pub deviation_limit_m: f64,
}

fn default_deviation_limit_m() -> f64 {
    DEVIATION_LIMIT_M
}

impl Default for EpisodeSetup {
    fn default() -> Self {
        EpisodeSetup {
            family: TaskFamily::default(),
            reward: RewardMode::default(),
            deviation_limit_m: DEVIATION_LIMIT_M,
        }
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
}

impl std::str::FromStr for PlantPreset {
    type Err = EnvConfigError;
    fn from_str(s: &str) -> Result<Self, EnvConfigError> {
        match s {
            "ideal" => Ok(PlantPreset::Ideal),
            "real" => Ok(PlantPreset::Real),
            other => Err(EnvConfigError::UnknownPreset(other.to_owned())),
        }
    }
}

/// A setting of the `[env]` table that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvConfigError {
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

/// How many optional settings the `[env]` table has ([`EnvConfig::overrides`]).
pub const N_OVERRIDES: usize = 15;

impl PlantPreset {
    /// Wire code of the run contract.
    pub const fn code(self) -> u8 {
        match self {
            PlantPreset::Ideal => 0,
            PlantPreset::Real => 1,
        }
    }

    /// The preset of a wire code, if any.
    pub const fn from_code(code: u8) -> Option<PlantPreset> {
        match code {
            0 => Some(PlantPreset::Ideal),
            1 => Some(PlantPreset::Real),
            _ => None,
        }
    }
}

impl TaskFamily {
    /// `paper` or `mix`, as in a configuration.
    pub fn name(self) -> &'static str {
        match self {
            TaskFamily::Fixed => "paper",
            TaskFamily::Mix => "mix",
        }
    }

    /// Wire code of the run contract.
    pub const fn code(self) -> u8 {
        match self {
            TaskFamily::Fixed => 0,
            TaskFamily::Mix => 1,
        }
    }

    /// The family of a wire code, if any.
    pub const fn from_code(code: u8) -> Option<TaskFamily> {
        match code {
            0 => Some(TaskFamily::Fixed),
            1 => Some(TaskFamily::Mix),
            _ => None,
        }
    }
}

impl RewardMode {
    /// `paper` or `baseline_normalised`, as in a configuration.
    pub fn name(self) -> &'static str {
        match self {
            RewardMode::Paper => "paper",
            RewardMode::BaselineNormalised => "baseline_normalised",
        }
    }

    /// Wire code of the run contract.
    pub const fn code(self) -> u8 {
        match self {
            RewardMode::Paper => 0,
            RewardMode::BaselineNormalised => 1,
        }
    }

    /// The reward mode of a wire code, if any.
    pub const fn from_code(code: u8) -> Option<RewardMode> {
        match code {
            0 => Some(RewardMode::Paper),
            1 => Some(RewardMode::BaselineNormalised),
            _ => None,
        }
    }
}

impl EnvConfig {
    /// Every optional setting as `(key, value)`, in the fixed order of the run contract's wire
    /// form (`None`: not given, the preset's value holds).
    pub fn overrides(&self) -> [(&'static str, Option<f64>); N_OVERRIDES] {
        [
            ("env.rotor_tau_s", self.rotor_tau_s),
            ("env.rotor_max", self.rotor_max),
            ("env.noise_pos_m", self.noise_pos_m),
            ("env.noise_vel_m_s", self.noise_vel_m_s),
            ("env.noise_att_rad", self.noise_att_rad),
            ("env.noise_rate_rad_s", self.noise_rate_rad_s),
            ("env.mass_factor", self.mass_factor),
            ("env.inertia_factor", self.inertia_factor),
            ("env.payload_at_s", self.payload_at_s),
            ("env.payload_mass_factor", self.payload_mass_factor),
            ("env.wind_x_m_s", self.wind_x_m_s),
            ("env.wind_y_m_s", self.wind_y_m_s),
            ("env.gust_sigma_m_s", self.gust_sigma_m_s),
            ("env.gust_tau_s", self.gust_tau_s),
            ("env.deviation_limit_m", self.deviation_limit_m),
        ]
    }

    /// The optional settings' slots, in the order of [`EnvConfig::overrides`].
    pub fn overrides_mut(&mut self) -> [&mut Option<f64>; N_OVERRIDES] {
        [
            &mut self.rotor_tau_s,
            &mut self.rotor_max,
            &mut self.noise_pos_m,
            &mut self.noise_vel_m_s,
            &mut self.noise_att_rad,
            &mut self.noise_rate_rad_s,
            &mut self.mass_factor,
            &mut self.inertia_factor,
            &mut self.payload_at_s,
            &mut self.payload_mass_factor,
            &mut self.wind_x_m_s,
            &mut self.wind_y_m_s,
            &mut self.gust_sigma_m_s,
            &mut self.gust_tau_s,
            &mut self.deviation_limit_m,
        ]
    }
}

/// A range test and the range as an error states it.
type Range = (fn(f64) -> bool, &'static str);

/// The allowed range of each override, in the order of [`EnvConfig::overrides`]: the test and
/// the range as an error states it; `None` for `deviation_limit_m`, which [`EnvConfig::setup`]
/// checks together with the reward it needs.
const RANGES: [Option<Range>; N_OVERRIDES] = [
    Some((
        |v| v == 0.0 || (0.005..=1.0).contains(&v),
        "0 (off) or 0.005..=1 s",
    )),
    Some((
        |v| v > 0.5 && v <= 10.0,
        "0.5 < rotor_max <= 10 (× m·g per rotor; hover needs 0.5)",
    )),
    Some((|v| (0.0..=1.0).contains(&v), "0..=1 m")),
    Some((|v| (0.0..=2.0).contains(&v), "0..=2 m/s")),
    Some((|v| (0.0..=0.5).contains(&v), "0..=0.5 rad")),
    Some((|v| (0.0..=5.0).contains(&v), "0..=5 rad/s")),
    Some((|v| (0.25..=4.0).contains(&v), "0.25..=4")),
    Some((|v| (0.25..=4.0).contains(&v), "0.25..=4")),
    Some((|v| (0.0..=3600.0).contains(&v), "0..=3600 s")),
    Some((|v| (0.25..=4.0).contains(&v), "0.25..=4")),
    Some((|v| (-20.0..=20.0).contains(&v), "-20..=20 m/s")),
    Some((|v| (-20.0..=20.0).contains(&v), "-20..=20 m/s")),
    Some((|v| (0.0..=10.0).contains(&v), "0..=10 m/s")),
    Some((|v| (0.01..=100.0).contains(&v), "0.01..=100 s")),
    None,
];

/// Checks `value` against `ok`; the error names `key` and `allowed`.
fn check(
    key: &'static str,
    value: f64,
    ok: bool,
    allowed: &'static str,
) -> Result<f64, EnvConfigError> {
    if value.is_finite() && ok {
        Ok(value)
    } else {
        Err(EnvConfigError::Range {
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
    pub fn setup(&self) -> Result<EpisodeSetup, EnvConfigError> {
        if self.reward == RewardMode::BaselineNormalised && self.task != TaskFamily::Mix {
            return Err(EnvConfigError::Invalid {
                key: "env.reward",
                value: "baseline_normalised".to_owned(),
                allowed: "paper with task = \"paper\"; baseline_normalised needs task = \"mix\"",
            });
        }
        let deviation_limit_m = match self.deviation_limit_m {
            None => DEVIATION_LIMIT_M,
            Some(_) if self.reward != RewardMode::BaselineNormalised => {
                return Err(EnvConfigError::Invalid {
                    key: "env.deviation_limit_m",
                    value: "set with reward = \"paper\"".to_owned(),
                    allowed: "only with reward = \"baseline_normalised\" (SPEC 1.4 fixes 10 m)",
                });
            }
            Some(v) => check(
                "env.deviation_limit_m",
                v,
                (1.0..=DEVIATION_LIMIT_M).contains(&v),
                "1..=10 m",
            )?,
        };
        Ok(EpisodeSetup {
            family: self.task,
            reward: self.reward,
            deviation_limit_m,
        })
    }

    /// Checks every given override against its range, then the episode setup with
    /// [`EnvConfig::setup`] (the error names the first bad key). This is the one place the
    /// ranges live: the MDP applies a checked table to its preset
    /// (`quadgain_mdp::QuadParams::from_env`).
    pub fn validate(&self) -> Result<(), EnvConfigError> {
        for ((key, value), range) in self.overrides().into_iter().zip(RANGES) {
            if let (Some(v), Some((ok, allowed))) = (value, range) {
                check(key, v, ok(v), allowed)?;
            }
        }
        self.setup().map(|_| ())
    }

    /// Read the `[env]` table of a TOML document, a run configuration (its `[run]` and `[ppo]`
    /// tables are not read here; any other table or top-level key is refused, as a run refuses
    /// it, so a misspelt `[envv]` is not silently the ideal plant; a missing `[env]` is the
    /// default, `ideal`). `origin` names the source in errors.
    pub fn from_toml_table(text: &str, origin: &str) -> Result<EnvConfig, String> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Doc {
            #[serde(default)]
            env: EnvConfig,
            #[serde(default, rename = "run")]
            _run: Option<toml::Value>,
            #[serde(default, rename = "ppo")]
            _ppo: Option<toml::Value>,
        }
        let doc: Doc = toml::from_str(text).map_err(|e| format!("{origin}: {}", e.message()))?;
        doc.env.validate().map_err(|e| format!("{origin}: {e}"))?;
        Ok(doc.env)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_and_their_slots_are_in_one_order() {
        let mut c = EnvConfig::default();
        for (i, slot) in c.overrides_mut().into_iter().enumerate() {
            *slot = Some(i as f64);
        }
        let keys: Vec<&str> = c.overrides().iter().map(|(k, _)| *k).collect();
        assert_eq!(keys[0], "env.rotor_tau_s");
        assert_eq!(keys[14], "env.deviation_limit_m");
        for (i, (key, v)) in c.overrides().into_iter().enumerate() {
            assert_eq!(v, Some(i as f64), "{key}");
        }
        assert_eq!((c.mass_factor, c.gust_tau_s), (Some(6.0), Some(13.0)));
        // Every key appears in the serialised table under its name.
        let text = toml::to_string(&c).expect("an EnvConfig serialises");
        for key in keys {
            let bare = key.trim_start_matches("env.");
            assert!(text.contains(&format!("{bare} = ")), "{bare}: {text}");
        }
        for p in [PlantPreset::Ideal, PlantPreset::Real] {
            assert_eq!(PlantPreset::from_code(p.code()), Some(p));
        }
        for t in [TaskFamily::Fixed, TaskFamily::Mix] {
            assert_eq!(TaskFamily::from_code(t.code()), Some(t));
        }
        for r in [RewardMode::Paper, RewardMode::BaselineNormalised] {
            assert_eq!(RewardMode::from_code(r.code()), Some(r));
        }
        assert_eq!(PlantPreset::from_code(2), None);
    }

    #[test]
    fn each_override_has_its_own_range() {
        // Per override, in the order of `overrides`: a value just inside its range and one just
        // outside (inside a neighbour's range where possible, so a shifted table is caught).
        let cases: [(f64, f64); N_OVERRIDES - 1] = [
            (0.005, 0.004),
            (0.51, 0.5),
            (1.0, 1.5),
            (2.0, 2.5),
            (0.5, 0.6),
            (5.0, 5.5),
            (0.25, 0.2),
            (4.0, 4.5),
            (3600.0, 3601.0),
            (0.25, 0.2),
            (-20.0, -21.0),
            (20.0, 21.0),
            (10.0, 10.5),
            (0.01, 0.005),
        ];
        for (i, (inside, outside)) in cases.into_iter().enumerate() {
            let with = |v: f64| {
                let mut c = EnvConfig::default();
                *c.overrides_mut()[i] = Some(v);
                c
            };
            let key = with(inside).overrides()[i].0;
            assert_eq!(with(inside).validate(), Ok(()), "{key} = {inside}");
            match with(outside).validate() {
                Err(EnvConfigError::Range { key: k, value, .. }) => {
                    assert_eq!((k, value), (key, outside))
                }
                other => panic!("{key} = {outside}: {other:?}"),
            }
        }
    }

    #[test]
    fn bad_values_are_named() {
        let bad = EnvConfig {
            rotor_tau_s: Some(-0.1),
            ..EnvConfig::default()
        };
        let e = bad.validate().unwrap_err().to_string();
        assert!(
            e.contains("env.rotor_tau_s = -0.1") && e.contains("0.005..=1"),
            "{e}"
        );
        for (bad, key) in [
            (
                EnvConfig {
                    rotor_max: Some(0.5),
                    ..EnvConfig::default()
                },
                "env.rotor_max",
            ),
            (
                EnvConfig {
                    gust_sigma_m_s: Some(f64::NAN),
                    ..EnvConfig::default()
                },
                "env.gust_sigma_m_s",
            ),
            (
                EnvConfig {
                    wind_y_m_s: Some(20.5),
                    ..EnvConfig::default()
                },
                "env.wind_y_m_s",
            ),
        ] {
            let e = bad.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
        assert_eq!(EnvConfig::preset(PlantPreset::Real).validate(), Ok(()));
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
        for misplaced in ["[envv]\nplant = \"real\"\n", "plant = \"real\"\n"] {
            let e = EnvConfig::from_toml_table(misplaced, "f").unwrap_err();
            assert!(
                e.contains("unknown field") && e.contains("env"),
                "{misplaced:?}: {e}"
            );
        }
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
