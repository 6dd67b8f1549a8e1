//! Tuned static gains: a seeded search of the gain box on the training task (the baseline, the
//! 64 corners, random points, then a (1+λ) evolution strategy) that disqualifies every candidate
//! diverging on the safety envelope of SPEC 5.1; and the `static.json` file that holds the result.
//!
//! A candidate is a point `u ∈ [−1, 1]⁶` of the normalised box, mapped to gains with the SPEC 1.3
//! map `lo + (u + 1)/2·(hi − lo)` and clamped to `[lo, hi]` (so a corner is exactly `lo` or `hi`).
//! Its **score** is the ISE of the training task (SPEC 1.5: from hover at the origin, the
//! reference steps to (1, 1) m) flown for a fixed [`TRAINING_STEPS`] = 5 s; lower is better.
//! Only a candidate that would become the best so far is flown on the 80 safety steps; if it
//! diverges on any, it is disqualified. Candidates of one batch are scored on a rayon pool,
//! collected in order, and every random draw is made on one thread before the batch, so the
//! result depends on the seed only, not on the number of threads.

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::eval::{Safety, StaticGains, fly, is_safe, safety};
use crate::gains::{GAIN_NAMES, GainError, Gains};
use crate::params::{GainRanges, QuadParams};
use crate::task::Task;

/// Steps the training task is flown to score a candidate: 5 s, as long as a safety step.
pub const TRAINING_STEPS: u32 = 500;

/// Settings of the search; `Default` is what `quadgain-eval --tune-static` uses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TuneSettings {
    /// Uniform random points of the box added to the baseline and the 64 corners. Default 256.
    pub random: usize,
    /// Generations of the (1+λ) evolution strategy. Default 40.
    pub generations: usize,
    /// Offspring λ per generation. Default 16.
    pub offspring: usize,
    /// Initial mutation step σ, normalised units (the box is `[−1, 1]⁶`). Default 0.2.
    pub sigma0: f64,
    /// Seed of the random points and the mutations. Default 0.
    pub seed: u64,
}

impl Default for TuneSettings {
    fn default() -> Self {
        TuneSettings {
            random: 256,
            generations: 40,
            offspring: 16,
            sigma0: 0.2,
            seed: 0,
        }
    }
}

/// Largest `random` accepted.
pub const MAX_RANDOM: usize = 100_000;
/// Largest `generations` accepted.
pub const MAX_GENERATIONS: usize = 10_000;
/// Largest `offspring` accepted.
pub const MAX_OFFSPRING: usize = 4096;
/// σ grows by this factor after a generation that improved the best, shrinks by its inverse
/// squared otherwise (so it settles where about one generation in three succeeds).
const SIGMA_UP: f64 = 1.25;
/// Bounds of σ during the search, normalised units.
const SIGMA_MIN: f64 = 1e-3;
const SIGMA_MAX: f64 = 1.0;

impl TuneSettings {
    /// Check every field against its allowed range.
    pub fn validate(&self) -> Result<(), TuneError> {
        let bad = |field: &'static str, value: String, range: &'static str| {
            Err(TuneError::Setting {
                field,
                value,
                range,
            })
        };
        if self.random > MAX_RANDOM {
            return bad("random", self.random.to_string(), "[0, 100000]");
        }
        if self.generations > MAX_GENERATIONS {
            return bad("generations", self.generations.to_string(), "[0, 10000]");
        }
        if self.offspring == 0 || self.offspring > MAX_OFFSPRING {
            return bad("offspring", self.offspring.to_string(), "[1, 4096]");
        }
        if !(self.sigma0.is_finite() && self.sigma0 > 0.0 && self.sigma0 <= 2.0) {
            return bad("sigma0", self.sigma0.to_string(), "(0, 2]");
        }
        Ok(())
    }
}

/// Why a search could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TuneError {
    /// A setting is outside its range.
    #[error("tune setting {field} = {value} is outside the allowed range {range}")]
    Setting {
        /// The setting's name.
        field: &'static str,
        /// The value given.
        value: String,
        /// The allowed range.
        range: &'static str,
    },
    /// The thread pool could not be built.
    #[error("cannot start the search's thread pool: {0}")]
    Threads(String),
    /// Not even the baseline is safe on this plant, and no candidate was.
    #[error("no candidate (the baseline included) is safe on the safety envelope; nothing to save")]
    NoSafeCandidate,
}

/// The training-task score of the result, against the baseline's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingScore {
    /// What was flown.
    pub task: String,
    /// Steps flown ([`TRAINING_STEPS`]).
    pub steps: u32,
    /// `Σ d²·dt` of the tuned gains, m²·s.
    pub ise: f64,
    /// The same for the baseline gains, m²·s.
    pub baseline_ise: f64,
    /// `100·(ise − baseline_ise)/baseline_ise`, %.
    pub ise_change_pct: f64,
}

/// How the result was found: the settings and what the search did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SearchRecord {
    /// The settings.
    #[serde(flatten)]
    pub settings: TuneSettings,
    /// Candidates scored on the training task (baseline + 64 corners + random + λ·generations).
    pub candidates: usize,
    /// Candidates flown on the safety envelope (those that would have been the best so far).
    pub safety_checked: usize,
    /// Of those, the disqualified ones (diverged on at least one step).
    pub disqualified: usize,
    /// Generations of the evolution strategy that improved the best.
    pub improving_generations: usize,
    /// σ at the end, normalised units.
    pub final_sigma: f64,
}

/// The result of [`tune`]; serialised, the `static.json` document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TunedStatic {
    /// The best safe gains, by name (`kpx`, `kpvx`, `kpth`, `kpw`, `kpy`, `kpvy`).
    pub gains: Gains,
    /// Their score on the training task.
    pub training_task: TrainingScore,
    /// Their safety envelope (0 diverged by construction).
    pub safety: Safety,
    /// The search.
    pub search: SearchRecord,
}

/// Gains of the normalised point `u`, clamped into the SPEC ranges.
pub fn gains_at(u: &[f64; 6]) -> Gains {
    let r = GainRanges::SPEC.to_array();
    Gains::from_array(std::array::from_fn(|i| {
        r[i].map(u[i].clamp(-1.0, 1.0)).clamp(r[i].lo, r[i].hi)
    }))
}

/// The score: ISE of the training task flown [`TRAINING_STEPS`] steps with `gains`, m²·s;
/// `+∞` if the flight went non-finite.
pub fn training_ise(gains: &Gains, params: &QuadParams) -> f64 {
    let ise = fly(
        &mut StaticGains(*gains),
        params,
        Task::training(),
        TRAINING_STEPS,
        None,
    )
    .ise;
    if ise.is_finite() { ise } else { f64::INFINITY }
}

/// One scored candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Scored {
    u: [f64; 6],
    ise: f64,
    /// `None`: not checked (could not have become the best).
    safe: Option<bool>,
}

/// Score `points` in parallel; fly the safety envelope only for those better than `threshold`.
fn score_all(points: &[[f64; 6]], params: &QuadParams, threshold: f64) -> Vec<Scored> {
    points
        .par_iter()
        .map(|u| {
            let g = gains_at(u);
            let ise = training_ise(&g, params);
            let safe = (ise < threshold).then(|| is_safe(&mut StaticGains(g), params));
            Scored { u: *u, ise, safe }
        })
        .collect()
}

/// The best so far and the counters.
struct State {
    best: Option<Scored>,
    candidates: usize,
    safety_checked: usize,
    disqualified: usize,
}

impl State {
    fn threshold(&self) -> f64 {
        self.best.map_or(f64::INFINITY, |b| b.ise)
    }

    /// Score a batch; the best safe one that beats the current best replaces it. True if so.
    fn batch(&mut self, points: &[[f64; 6]], params: &QuadParams) -> bool {
        let scored = score_all(points, params, self.threshold());
        self.candidates += scored.len();
        self.safety_checked += scored.iter().filter(|s| s.safe.is_some()).count();
        self.disqualified += scored.iter().filter(|s| s.safe == Some(false)).count();
        // `min_by` keeps the first of equal minima: ties go to the earlier candidate.
        let winner = scored
            .into_iter()
            .filter(|s| s.safe == Some(true))
            .min_by(|a, b| a.ise.total_cmp(&b.ise));
        match winner {
            Some(w) if w.ise < self.threshold() => {
                self.best = Some(w);
                true
            }
            _ => false,
        }
    }
}

/// The 64 corners of the box, corner `m` having `u_i = +1` where bit `i` of `m` is set.
pub fn corners() -> Vec<[f64; 6]> {
    (0..64u32)
        .map(|m| std::array::from_fn(|i| if m >> i & 1 == 1 { 1.0 } else { -1.0 }))
        .collect()
}

/// Search the best static gains on `params` (see the module docs). `threads`: size of the
/// pool (`None`: rayon's default, every core); the result does not depend on it.
pub fn tune(
    params: &QuadParams,
    settings: &TuneSettings,
    threads: Option<usize>,
) -> Result<TunedStatic, TuneError> {
    settings.validate()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| TuneError::Threads(e.to_string()))?;
    pool.install(|| search(params, settings))
}

fn search(params: &QuadParams, s: &TuneSettings) -> Result<TunedStatic, TuneError> {
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    let mut state = State {
        best: None,
        candidates: 0,
        safety_checked: 0,
        disqualified: 0,
    };
    // The baseline first (so the result is never worse than it when it is safe), then the
    // corners and the random points as one batch.
    state.batch(&[[0.0; 6]], params);
    let mut first: Vec<[f64; 6]> = corners();
    first.extend((0..s.random).map(|_| std::array::from_fn(|_| rng.random_range(-1.0..=1.0))));
    state.batch(&first, params);
    if state.best.is_none() {
        return Err(TuneError::NoSafeCandidate);
    }

    // (1+λ)-ES around the best, σ adapted by success.
    let mut sigma = s.sigma0;
    let mut improving = 0;
    let mut offspring = vec![[0.0; 6]; s.offspring];
    for _ in 0..s.generations {
        let parent = state.best.map_or([0.0; 6], |b| b.u);
        for child in &mut offspring {
            *child = std::array::from_fn(|i| {
                let z: f64 = rng.sample(StandardNormal);
                (parent[i] + sigma * z).clamp(-1.0, 1.0)
            });
        }
        if state.batch(&offspring, params) {
            improving += 1;
            sigma = (sigma * SIGMA_UP).min(SIGMA_MAX);
        } else {
            sigma = (sigma / (SIGMA_UP * SIGMA_UP)).max(SIGMA_MIN);
        }
    }

    let best = state.best.ok_or(TuneError::NoSafeCandidate)?;
    let gains = gains_at(&best.u);
    let baseline_ise = training_ise(&Gains::baseline(), params);
    Ok(TunedStatic {
        gains,
        training_task: TrainingScore {
            task: "training step: hover at (0, 0) m, reference (1, 1) m, flown 5 s".into(),
            steps: TRAINING_STEPS,
            ise: best.ise,
            baseline_ise,
            ise_change_pct: 100.0 * (best.ise - baseline_ise) / baseline_ise,
        },
        safety: safety(&mut StaticGains(gains), params),
        search: SearchRecord {
            settings: *s,
            candidates: state.candidates,
            safety_checked: state.safety_checked,
            disqualified: state.disqualified,
            improving_generations: improving,
            final_sigma: sigma,
        },
    })
}

/// Why a `static.json` could not be used.
#[derive(Debug, thiserror::Error)]
pub enum StaticFileError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not JSON.
    #[error("{path}: not valid JSON: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde_json's message.
        message: String,
    },
    /// A field is missing or of the wrong type.
    #[error("{path}: {field}: {message}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The field, e.g. `gains.kpw`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A gain is not finite or outside its SPEC range.
    #[error("{path}: gains: {source}")]
    Gain {
        /// The file.
        path: PathBuf,
        /// Which gain and its range.
        source: GainError,
    },
}

/// Read the gains of a `static.json` (as [`tune`] writes it): `gains` must hold the six
/// numbers by name, each inside its SPEC range; the other fields are not needed.
pub fn load_static(path: &Path) -> Result<Gains, StaticFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| StaticFileError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let doc: Value = serde_json::from_str(&text).map_err(|e| StaticFileError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let field = |field: &str, message: String| StaticFileError::Field {
        path: path.to_path_buf(),
        field: field.to_owned(),
        message,
    };
    let gains = doc
        .get("gains")
        .ok_or_else(|| {
            field(
                "gains",
                "missing (an object of the six gains by name)".into(),
            )
        })?
        .as_object()
        .ok_or_else(|| field("gains", "not an object of the six gains by name".into()))?;
    if let Some(extra) = gains.keys().find(|k| !GAIN_NAMES.contains(&k.as_str())) {
        return Err(field(
            &format!("gains.{extra}"),
            format!("not a gain (expected {})", GAIN_NAMES.join(", ")),
        ));
    }
    let ranges = GainRanges::SPEC.to_array();
    let mut values = [0.0; 6];
    for (i, name) in GAIN_NAMES.iter().enumerate() {
        let range = format!("allowed range [{}, {}]", ranges[i].lo, ranges[i].hi);
        let v = gains
            .get(*name)
            .ok_or_else(|| field(&format!("gains.{name}"), format!("missing ({range})")))?;
        values[i] = v.as_f64().ok_or_else(|| {
            field(
                &format!("gains.{name}"),
                format!("{v} is not a number ({range})"),
            )
        })?;
    }
    Gains::try_new(values, &GainRanges::SPEC).map_err(|source| StaticFileError::Gain {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(seed: u64) -> TuneSettings {
        TuneSettings {
            random: 8,
            generations: 4,
            offspring: 8,
            sigma0: 0.2,
            seed,
        }
    }

    #[test]
    fn the_corner_of_spec_5_1_is_disqualified() {
        // [2.0, −0.5, 10, 10, 3.0, 15]: u = [+1, −1, +1, −1, +1, +1].
        let u = [1.0, -1.0, 1.0, -1.0, 1.0, 1.0];
        assert_eq!(
            gains_at(&u),
            Gains::from_array([2.0, -0.5, 10.0, 10.0, 3.0, 15.0])
        );
        assert!(corners().contains(&u));
        let p = QuadParams::default();
        let s = score_all(&[u, [0.0; 6]], &p, f64::INFINITY);
        // It beats the baseline on the training step, but diverges on the envelope.
        assert!(s[0].ise < s[1].ise, "{} vs {}", s[0].ise, s[1].ise);
        assert_eq!(s[0].safe, Some(false));
        assert_eq!(s[1].safe, Some(true));
        // A candidate no better than the threshold is not flown on the envelope at all.
        assert_eq!(score_all(&[u], &p, 0.0)[0].safe, None);
    }

    #[test]
    fn the_result_is_safe_and_no_worse_than_the_baseline() {
        let p = QuadParams::default();
        let r = tune(&p, &small(3), Some(2)).unwrap();
        // Recomputed independently of the search's bookkeeping.
        let base = training_ise(&Gains::baseline(), &p);
        let own = fly(&mut StaticGains(r.gains), &p, Task::training(), 500, None);
        assert_eq!(own.ise, r.training_task.ise);
        assert_eq!(r.training_task.baseline_ise, base);
        assert!(own.ise < base, "{} vs baseline {base}", own.ise);
        assert_eq!(
            crate::eval::safety_divergences(&mut StaticGains(r.gains), &p),
            0
        );
        assert_eq!(r.safety.diverged, 0);
        // Every gain inside its SPEC range (so `--static` accepts the file).
        assert!(Gains::try_new(r.gains.to_array(), &GainRanges::SPEC).is_ok());
        // 1 + 64 + 8 + 4·8 candidates; the aggressive corners were disqualified.
        assert_eq!(r.search.candidates, 1 + 64 + 8 + 4 * 8);
        assert!(r.search.disqualified > 0);
        assert!(r.search.safety_checked >= r.search.disqualified);
    }

    #[test]
    fn the_search_is_deterministic_for_a_seed_whatever_the_threads() {
        let p = QuadParams::default();
        let one = tune(&p, &small(7), Some(1)).unwrap();
        let two = tune(&p, &small(7), Some(2)).unwrap();
        assert_eq!(one, two);
        let other = tune(&p, &small(8), Some(2)).unwrap();
        assert_ne!(one.gains, other.gains, "another seed explores other points");
    }

    #[test]
    fn bad_settings_name_the_field_and_range() {
        for (s, needle) in [
            (
                TuneSettings {
                    offspring: 0,
                    ..TuneSettings::default()
                },
                "offspring = 0 is outside the allowed range [1, 4096]",
            ),
            (
                TuneSettings {
                    sigma0: f64::NAN,
                    ..TuneSettings::default()
                },
                "sigma0 = NaN",
            ),
            (
                TuneSettings {
                    random: MAX_RANDOM + 1,
                    ..TuneSettings::default()
                },
                "random = 100001",
            ),
        ] {
            let e = tune(&QuadParams::default(), &s, Some(1))
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{e}");
        }
    }

    #[test]
    fn static_json_round_trips_and_bad_files_are_named() {
        let dir = std::env::temp_dir().join(format!("qg-tune-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let r = tune(
            &QuadParams::default(),
            &TuneSettings {
                random: 0,
                generations: 1,
                offspring: 2,
                ..TuneSettings::default()
            },
            Some(1),
        )
        .unwrap();
        let good = dir.join("static.json");
        std::fs::write(&good, serde_json::to_string_pretty(&r).unwrap()).unwrap();
        assert_eq!(load_static(&good).unwrap(), r.gains);
        let doc: Value = serde_json::from_str(&std::fs::read_to_string(&good).unwrap()).unwrap();
        assert_eq!(
            doc["safety"],
            serde_json::json!({"diverged": 0, "steps": 80})
        );
        assert_eq!(doc["search"]["seed"], 0);
        assert!(doc["gains"]["kpvy"].is_number());

        let cases = [
            ("not json", "not valid JSON"),
            ("{}", "gains: missing"),
            ("{\"gains\": [1, 2]}", "gains: not an object"),
            (
                "{\"gains\": {\"kpx\": 1, \"kpvx\": -0.3, \"kpth\": 7, \"kpw\": 13, \"kpy\": 1}}",
                "gains.kpvy: missing (allowed range [5, 15])",
            ),
            (
                "{\"gains\": {\"kpx\": \"fast\", \"kpvx\": -0.3, \"kpth\": 7, \"kpw\": 13, \"kpy\": 1, \"kpvy\": 9}}",
                "gains.kpx: \"fast\" is not a number (allowed range [0.5, 2])",
            ),
            (
                "{\"gains\": {\"kpx\": 1, \"kpvx\": 0.3, \"kpth\": 7, \"kpw\": 13, \"kpy\": 1, \"kpvy\": 9}}",
                "gains: gain kpvx: 0.3 is outside the allowed range [-0.5, -0.1]",
            ),
            (
                "{\"gains\": {\"kpx\": 1, \"kpvx\": -0.3, \"kpth\": 7, \"kpw\": 13, \"kpy\": 1, \"kpvy\": 9, \"kpz\": 1}}",
                "gains.kpz: not a gain",
            ),
        ];
        for (i, (text, needle)) in cases.iter().enumerate() {
            let p = dir.join(format!("bad{i}.json"));
            std::fs::write(&p, text).unwrap();
            let e = load_static(&p).unwrap_err().to_string();
            assert!(e.contains(needle) && e.contains("bad"), "{text}: {e}");
        }
        let e = load_static(&dir.join("missing.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.json"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
