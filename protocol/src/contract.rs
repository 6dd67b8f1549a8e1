//! The run's contract: everything an actor must fly and record with that the learner decides —
//! the `[env]` table (plant preset and every override, task family, reward) and the PPO
//! settings applied on the actor side (γ of truncation bootstraps, action repeat, reward
//! scale). The learner sends it in every control message ([`ContractWire`]); an actor adopts it
//! and stamps its [`RunContract::fingerprint`] into every fragment, and the learner rejects a
//! fragment with another fingerprint as `env_mismatch`.

use iceoryx2::prelude::ZeroCopySend;

use crate::env_config::{
    EnvConfig, EnvConfigError, N_OVERRIDES, PlantPreset, RewardMode, TaskFamily,
};

/// Largest action repeat (environment steps per recorded decision).
pub const MAX_ACTION_REPEAT: u32 = 100;
/// Largest reward scale.
pub const MAX_REWARD_SCALE: f64 = 1000.0;

/// What every actor of a run flies and records with. `Default` is the paper's run: the ideal
/// plant, the unit step, SPEC 1.4's reward, γ = 0.99, no action repeat, reward scale 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunContract {
    /// The run's `[env]` table.
    pub env: EnvConfig,
    /// Discount folded into a truncated step's reward (the learner's `ppo.gamma`), in `[0, 1]`.
    /// Default: 0.99.
    pub gamma: f64,
    /// Environment steps per recorded decision (`ppo.action_repeat`), `1..=100`. Default: 1.
    pub action_repeat: u32,
    /// Factor on every recorded reward (`ppo.reward_scale`), `(0, 1000]`. Default: 1.
    pub reward_scale: f64,
}

impl Default for RunContract {
    fn default() -> Self {
        RunContract {
            env: EnvConfig::default(),
            gamma: 0.99,
            action_repeat: 1,
            reward_scale: 1.0,
        }
    }
}

/// Why a contract cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContractError {
    /// A setting of the `[env]` table.
    #[error(transparent)]
    Env(#[from] EnvConfigError),
    /// One of the PPO settings an actor applies.
    #[error("{key} = {value} is out of range; allowed: {allowed}")]
    Range {
        /// The key, e.g. `ppo.gamma`.
        key: &'static str,
        /// The value given.
        value: String,
        /// What is allowed.
        allowed: &'static str,
    },
    /// The wire form is malformed: an unknown code, a set reserved field, a value for an
    /// override that is absent, or a fingerprint that does not match the settings.
    #[error("malformed contract: {0}")]
    Malformed(&'static str),
}

/// One setting in which two contracts differ, for the error an actor gives when its own flags
/// conflict with the run's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ContractDifference {
    /// The setting's key, e.g. `env.plant` or `ppo.gamma`.
    pub setting: &'static str,
    /// Its value in the contract checked (e.g. the actor's flags).
    pub ours: String,
    /// Its value in the run's contract.
    pub run: String,
}

impl std::fmt::Display for ContractDifference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} is {} here but {} in the run",
            self.setting, self.ours, self.run
        )
    }
}

/// An override's value for messages: the number, or `unset` (the preset's value holds).
fn show(v: Option<f64>) -> String {
    v.map_or_else(
        || "unset (the preset's value)".to_owned(),
        |x| x.to_string(),
    )
}

impl RunContract {
    /// Checks every setting; the error names the first bad one and its allowed range.
    pub fn validate(&self) -> Result<(), ContractError> {
        self.env.validate()?;
        if !((0.0..=1.0).contains(&self.gamma)) {
            return Err(ContractError::Range {
                key: "ppo.gamma",
                value: self.gamma.to_string(),
                allowed: "[0, 1]",
            });
        }
        if !(1..=MAX_ACTION_REPEAT).contains(&self.action_repeat) {
            return Err(ContractError::Range {
                key: "ppo.action_repeat",
                value: self.action_repeat.to_string(),
                allowed: "1..=100",
            });
        }
        if !(self.reward_scale > 0.0 && self.reward_scale <= MAX_REWARD_SCALE) {
            return Err(ContractError::Range {
                key: "ppo.reward_scale",
                value: self.reward_scale.to_string(),
                allowed: "(0, 1000]",
            });
        }
        Ok(())
    }

    /// The wire form, fingerprint included.
    pub fn to_wire(&self) -> ContractWire {
        let mut w = ContractWire {
            plant: self.env.plant.code(),
            task: self.env.task.code(),
            reward: self.env.reward.code(),
            gamma_bits: self.gamma.to_bits(),
            reward_scale_bits: self.reward_scale.to_bits(),
            action_repeat: self.action_repeat,
            ..ContractWire::default()
        };
        for (i, (_, v)) in self.env.overrides().into_iter().enumerate() {
            if let Some(v) = v {
                w.override_mask |= 1 << i;
                w.overrides[i] = v.to_bits();
            }
        }
        w.fingerprint = w.digest();
        w
    }

    /// The contract of a wire form, checked: every code known, reserved fields zero, the
    /// fingerprint that of the settings, and every setting in range ([`RunContract::validate`]).
    pub fn from_wire(w: &ContractWire) -> Result<RunContract, ContractError> {
        let malformed = ContractError::Malformed;
        if w.reserved0 != 0 || w.reserved1 != 0 || w.override_mask >> N_OVERRIDES != 0 {
            return Err(malformed("a reserved field is set"));
        }
        let mut env = EnvConfig {
            plant: PlantPreset::from_code(w.plant).ok_or(malformed("unknown plant code"))?,
            task: TaskFamily::from_code(w.task).ok_or(malformed("unknown task code"))?,
            reward: RewardMode::from_code(w.reward).ok_or(malformed("unknown reward code"))?,
            ..EnvConfig::default()
        };
        for (i, slot) in env.overrides_mut().into_iter().enumerate() {
            if w.override_mask & (1 << i) != 0 {
                *slot = Some(f64::from_bits(w.overrides[i]));
            } else if w.overrides[i] != 0 {
                return Err(malformed("a value for an absent override"));
            }
        }
        if w.fingerprint != w.digest() {
            return Err(malformed("the fingerprint is not that of the settings"));
        }
        let c = RunContract {
            env,
            gamma: f64::from_bits(w.gamma_bits),
            action_repeat: w.action_repeat,
            reward_scale: f64::from_bits(w.reward_scale_bits),
        };
        c.validate()?;
        Ok(c)
    }

    /// The fingerprint every fragment of the run carries: FNV-1a 64 of the canonical wire
    /// bytes (each setting's code or IEEE-754 bits, little-endian).
    pub fn fingerprint(&self) -> u64 {
        self.to_wire().fingerprint
    }

    /// The first setting in which `self` and `run` differ, in the order plant, task, reward,
    /// the overrides, γ, action repeat, reward scale; `None` if they are the same contract.
    pub fn first_difference(&self, run: &RunContract) -> Option<ContractDifference> {
        let diff = |setting, ours: String, theirs: String| {
            Some(ContractDifference {
                setting,
                ours,
                run: theirs,
            })
        };
        if self.env.plant != run.env.plant {
            return diff(
                "env.plant",
                self.env.plant.name().into(),
                run.env.plant.name().into(),
            );
        }
        if self.env.task != run.env.task {
            return diff(
                "env.task",
                self.env.task.name().into(),
                run.env.task.name().into(),
            );
        }
        if self.env.reward != run.env.reward {
            return diff(
                "env.reward",
                self.env.reward.name().into(),
                run.env.reward.name().into(),
            );
        }
        for ((key, a), (_, b)) in self.env.overrides().into_iter().zip(run.env.overrides()) {
            if a.map(f64::to_bits) != b.map(f64::to_bits) {
                return diff(key, show(a), show(b));
            }
        }
        if self.gamma.to_bits() != run.gamma.to_bits() {
            return diff("ppo.gamma", self.gamma.to_string(), run.gamma.to_string());
        }
        if self.action_repeat != run.action_repeat {
            return diff(
                "ppo.action_repeat",
                self.action_repeat.to_string(),
                run.action_repeat.to_string(),
            );
        }
        if self.reward_scale.to_bits() != run.reward_scale.to_bits() {
            return diff(
                "ppo.reward_scale",
                self.reward_scale.to_string(),
                run.reward_scale.to_string(),
            );
        }
        None
    }
}

/// The contract as it crosses shared memory, inside the control message: codes, a mask of the
/// overrides given, every number as its IEEE-754 bits (so equality is exact and the message
/// stays `Eq`), and the fingerprint.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("quadgain::ContractWire")]
#[repr(C)]
pub struct ContractWire {
    /// [`PlantPreset::code`].
    pub plant: u8,
    /// [`TaskFamily::code`].
    pub task: u8,
    /// [`RewardMode::code`].
    pub reward: u8,
    /// Reserved, zero.
    pub reserved0: u8,
    /// Bit `i` set: override `i` of [`EnvConfig::overrides`] is given.
    pub override_mask: u32,
    /// The overrides' bits in the order of [`EnvConfig::overrides`]; 0 where not given.
    pub overrides: [u64; N_OVERRIDES],
    /// γ's bits.
    pub gamma_bits: u64,
    /// The reward scale's bits.
    pub reward_scale_bits: u64,
    /// Environment steps per recorded decision.
    pub action_repeat: u32,
    /// Reserved, zero.
    pub reserved1: u32,
    /// [`RunContract::fingerprint`] of the settings above.
    pub fingerprint: u64,
}

impl ContractWire {
    /// FNV-1a 64 over every field but the fingerprint, little-endian.
    fn digest(&self) -> u64 {
        let mut h = crate::hash::Fnv1a::new();
        h.write(&[self.plant, self.task, self.reward, self.reserved0]);
        h.write(&self.override_mask.to_le_bytes());
        for o in &self.overrides {
            h.write(&o.to_le_bytes());
        }
        h.write(&self.gamma_bits.to_le_bytes());
        h.write(&self.reward_scale_bits.to_le_bytes());
        h.write(&self.action_repeat.to_le_bytes());
        h.write(&self.reserved1.to_le_bytes());
        h.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn real_mix() -> RunContract {
        RunContract {
            env: EnvConfig {
                plant: PlantPreset::Real,
                task: TaskFamily::Mix,
                reward: RewardMode::BaselineNormalised,
                deviation_limit_m: Some(5.0),
                rotor_tau_s: Some(0.05),
                ..EnvConfig::default()
            },
            gamma: 0.995,
            action_repeat: 5,
            reward_scale: 0.03,
        }
    }

    #[test]
    fn the_wire_form_round_trips() {
        for c in [RunContract::default(), real_mix()] {
            let w = c.to_wire();
            assert_eq!(RunContract::from_wire(&w), Ok(c));
            assert_eq!(w.fingerprint, c.fingerprint());
        }
        assert_ne!(
            RunContract::default().fingerprint(),
            real_mix().fingerprint()
        );
    }

    #[test]
    fn the_fingerprint_is_fnv1a_of_the_canonical_bytes() {
        // Worked by hand: the default contract's bytes are 0,0,0,0, mask 0 (4 bytes), fifteen
        // zero u64s, 0.99's bits, 1.0's bits, action repeat 1, reserved 0.
        let mut bytes = vec![0u8; 8 + 15 * 8];
        bytes.extend_from_slice(&0.99f64.to_bits().to_le_bytes());
        bytes.extend_from_slice(&1.0f64.to_bits().to_le_bytes());
        bytes.extend_from_slice(&1u32.to_le_bytes());
        bytes.extend_from_slice(&0u32.to_le_bytes());
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        assert_eq!(RunContract::default().fingerprint(), h);
    }

    #[test]
    fn every_setting_changes_the_fingerprint() {
        let base = real_mix();
        let fp = base.fingerprint();
        let mut variants = vec![];
        let mut c = base;
        c.env.plant = PlantPreset::Ideal;
        variants.push(c);
        let mut c = base;
        c.env.rotor_tau_s = None;
        variants.push(c);
        let mut c = base;
        c.env.mass_factor = Some(1.0);
        variants.push(c);
        let mut c = base;
        c.gamma = 0.99;
        variants.push(c);
        let mut c = base;
        c.action_repeat = 4;
        variants.push(c);
        let mut c = base;
        c.reward_scale = 0.031;
        variants.push(c);
        for v in variants {
            assert_ne!(v.fingerprint(), fp, "{v:?}");
            assert!(base.first_difference(&v).is_some());
        }
    }

    #[test]
    fn malformed_wire_forms_are_refused() {
        let good = real_mix().to_wire();
        let mut w = good;
        w.plant = 7;
        assert_eq!(
            RunContract::from_wire(&w),
            Err(ContractError::Malformed("unknown plant code"))
        );
        let mut w = good;
        w.gamma_bits = 0.5f64.to_bits();
        assert!(matches!(
            RunContract::from_wire(&w),
            Err(ContractError::Malformed(m)) if m.contains("fingerprint")
        ));
        let mut w = good;
        w.overrides[1] = 1;
        assert!(RunContract::from_wire(&w).is_err());
        let mut w = good;
        w.override_mask |= 1 << 20;
        assert!(RunContract::from_wire(&w).is_err());
        // Well formed but out of range: the error names the setting.
        let bad = RunContract {
            action_repeat: 0,
            ..RunContract::default()
        };
        let e = RunContract::from_wire(&bad.to_wire())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("ppo.action_repeat") && e.contains("1..=100"),
            "{e}"
        );
        let bad = RunContract {
            env: EnvConfig {
                rotor_max: Some(20.0),
                ..EnvConfig::default()
            },
            ..RunContract::default()
        };
        let e = RunContract::from_wire(&bad.to_wire())
            .unwrap_err()
            .to_string();
        assert!(e.contains("env.rotor_max = 20"), "{e}");
    }

    #[test]
    fn the_first_difference_names_the_setting() {
        let run = RunContract::default();
        let ours = RunContract {
            env: EnvConfig::preset(PlantPreset::Real),
            ..run
        };
        let d = ours.first_difference(&run).expect("they differ");
        assert_eq!(d.setting, "env.plant");
        assert_eq!(d.to_string(), "env.plant is real here but ideal in the run");
        assert_eq!(run.first_difference(&run), None);
        let ours = RunContract {
            env: EnvConfig {
                noise_pos_m: Some(0.0),
                ..EnvConfig::default()
            },
            ..run
        };
        let d = ours.first_difference(&run).expect("they differ");
        assert_eq!(
            (d.setting, d.ours.as_str(), d.run.as_str()),
            ("env.noise_pos_m", "0", "unset (the preset's value)")
        );
        let ours = RunContract { gamma: 0.95, ..run };
        assert_eq!(ours.first_difference(&run).unwrap().setting, "ppo.gamma");
    }
}
