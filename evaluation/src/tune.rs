//! Tuned static gains: a seeded search of the gain box on the training task (the baseline, the
//! 64 corners, random points, then a (1+λ) evolution strategy) that disqualifies every candidate
//! diverging on the safety envelope of SPEC 5.1. Its result is what a `static.json` holds (read
//! back by [`crate::static_file`]).
//!
//! A candidate is a point `u ∈ [−1, 1]⁶` of the normalised box, mapped to gains with the SPEC 1.3
//! map `lo + (u + 1)/2·(hi − lo)` and clamped to `[lo, hi]` (so a corner is exactly `lo` or `hi`).
//! Its **score** is the ISE of the training task (SPEC 1.5: from hover at the origin, the
//! reference steps to (1, 1) m) flown for a fixed [`TRAINING_STEPS`] = 5 s; lower is better.
//! Only a candidate that would become the best so far is flown on the 80 safety steps; if it
//! diverges on any, it is disqualified. Candidates of one batch are scored on a rayon pool,
//! collected in order, and every random draw is made on one thread before the batch, so the
//! result depends on the seed only, not on the number of threads.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::controller::{Controller, StaticGains};
use crate::eval::{
    SAFETY_DIVERGENCE_M, SAFETY_STEPS, Safety, diverges_on_seeded, exceeds_distance, fly,
    fly_seeded, ise_within, safety_task_count, safety_tasks,
};
use crate::schedule::{GainSchedule, MAX_SCALE_M, MIN_SCALE_M};
use quadgain_mdp::dynamics::DT_S;
use quadgain_mdp::env::MIN_BASELINE_D2_M2;
use quadgain_mdp::gains::Gains;
use quadgain_mdp::params::QuadParams;
use quadgain_mdp::task::Task;
use quadgain_protocol::action_map::{GainRanges, action_of_gains};
use quadgain_protocol::seed::mix64;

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
    /// Their score on the mix objective, when that was the objective (`--objective mix`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mix: Option<MixScore>,
    /// Their safety envelope, flown with the search's safety seeds (0 diverged by
    /// construction).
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

/// The normalised point of `gains` (the inverse of [`gains_at`], up to rounding).
pub fn point_of(gains: &Gains) -> [f64; 6] {
    action_of_gains(&gains.to_array(), &GainRanges::SPEC).map(|a| a.clamp(-1.0, 1.0))
}

/// The schedule of the normalised point `u ∈ [−1, 1]¹⁴`: `u[0..6]` the near gains and
/// `u[6..12]` the far gains (as [`gains_at`]), `u[12]`, `u[13]` the scales `s_x`, `s_y` on a
/// log scale, `s = 0.05·100^((u + 1)/2)` m (0.05 … 5 m; `u = 0` is 0.5 m).
pub fn schedule_at(u: &[f64; 14]) -> GainSchedule {
    let part = |k: usize| -> [f64; 6] { std::array::from_fn(|i| u[k + i]) };
    let scale = |v: f64| {
        let f = (v.clamp(-1.0, 1.0) + 1.0) / 2.0;
        (MIN_SCALE_M * (MAX_SCALE_M / MIN_SCALE_M).powf(f)).clamp(MIN_SCALE_M, MAX_SCALE_M)
    };
    GainSchedule {
        near: gains_at(&part(0)),
        far: gains_at(&part(6)),
        scale_x_m: scale(u[12]),
        scale_y_m: scale(u[13]),
    }
}

/// The score: ISE of the training task flown [`TRAINING_STEPS`] steps with `gains`, m²·s;
/// `+∞` if the flight went non-finite.
pub fn training_ise(gains: &Gains, params: &QuadParams) -> f64 {
    training_ise_of(&mut StaticGains(*gains), params)
}

fn training_ise_of(ctrl: &mut dyn Controller, params: &QuadParams) -> f64 {
    let ise = fly(ctrl, params, Task::training(), TRAINING_STEPS, None).ise;
    if ise.is_finite() { ise } else { f64::INFINITY }
}

/// Settings of the "mix" objective (`--objective mix`). `Default`: 64 episodes, seed 0, the
/// safety envelope with noise seeds 0 … 4, disqualified beyond 5 m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MixObjective {
    /// Episodes of the fixed training set. Default 64.
    pub episodes: usize,
    /// Seed of the set (its episodes' reset seeds derive from it). Default 0.
    pub seed: u64,
    /// Noise seeds `0 … n−1` each of the 80 safety steps is flown with during the search (a
    /// candidate is disqualified if it diverges on any flight): the suite's envelope for
    /// K = n. Default 5 (the suite's default K).
    pub safety_seeds: usize,
    /// The search's disqualifying distance, m: a candidate whose `d` exceeds it on a training
    /// episode or a safety flight is out. Default [`TUNE_DIVERGENCE_M`] = 5 m, half SPEC 5.1's
    /// 10 m: a margin against the noise draws the search does not fly (with 10 m the tuned
    /// controllers sit on the edge of the safe set and diverge on unseen draws).
    #[serde(default = "default_divergence_m")]
    pub divergence_m: f64,
}

/// Default disqualifying distance of the mix-objective searches, m.
pub const TUNE_DIVERGENCE_M: f64 = 5.0;

fn default_divergence_m() -> f64 {
    TUNE_DIVERGENCE_M
}

impl Default for MixObjective {
    fn default() -> Self {
        MixObjective {
            episodes: 64,
            seed: 0,
            safety_seeds: 5,
            divergence_m: TUNE_DIVERGENCE_M,
        }
    }
}

/// Largest `episodes` of the mix objective accepted.
pub const MAX_MIX_EPISODES: usize = 10_000;
/// Largest `safety_seeds` accepted.
pub const MAX_SAFETY_SEEDS: usize = 100;

/// Domain constant of the tuning's episode seeds (a stream no actor and no suite uses).
const MIX_TUNE_DOMAIN: u64 = 0x7475_6e65_5f6d_6978; // "tune_mix"

impl MixObjective {
    /// Check the fields against their ranges.
    pub fn validate(&self) -> Result<(), TuneError> {
        let bad = |field: &'static str, value: usize, range: &'static str| {
            Err(TuneError::Setting {
                field,
                value: value.to_string(),
                range,
            })
        };
        if self.episodes == 0 || self.episodes > MAX_MIX_EPISODES {
            return bad("episodes", self.episodes, "[1, 10000]");
        }
        if self.safety_seeds == 0 || self.safety_seeds > MAX_SAFETY_SEEDS {
            return bad("safety_seeds", self.safety_seeds, "[1, 100]");
        }
        if !(1.0..=SAFETY_DIVERGENCE_M).contains(&self.divergence_m) {
            return Err(TuneError::Setting {
                field: "divergence_m",
                value: self.divergence_m.to_string(),
                range: "[1, 10] m",
            });
        }
        Ok(())
    }

    /// Reset seed of training episode `e`: `mix64(mix64(seed ^ D) + e)` for a domain constant
    /// `D`; the episode's task is `mix::mix_task(seed_e)` and its noise the draws of `seed_e`,
    /// exactly as an actor's environment reset with `seed_e` would fly it.
    pub fn episode_seed(&self, e: usize) -> u64 {
        mix64(mix64(self.seed ^ MIX_TUNE_DOMAIN).wrapping_add(e as u64))
    }

    /// The noise seeds of the search's safety check: `0 … safety_seeds − 1`, the seeds of the
    /// evaluation suite's safety envelope (`suite::SuiteSpec::seeds` with K = `safety_seeds`),
    /// so a tuned controller is safe on the envelope exactly as the suite flies it.
    pub fn safety_seed_list(&self) -> Vec<u64> {
        (0..self.safety_seeds as u64).collect()
    }
}

/// What the search minimises.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Objective {
    /// The paper's training step (ISE, 5 s); the safety check flies the 80 steps with noise
    /// seed 0. The default, and what `--tune-static` did before the objectives existed.
    TrainingStep,
    /// SPEC 5.3's training distribution: the mean over a fixed seeded set of mix episodes
    /// (each flown its horizon, duration + 2 s, with its own noise draws) of
    /// `ISE / ISE_baseline` on the same episode and draws — the quantity the baseline-
    /// normalised reward optimises. A candidate that diverges (`d > 10 m`) on any episode
    /// scores `+∞` (disqualified); the safety check flies the 80 steps with each of
    /// `safety_seeds` noise seeds.
    Mix(MixObjective),
}

/// One training episode of the mix objective, with its baseline's ISE.
#[derive(Debug, Clone, Copy)]
struct Episode {
    task: Task,
    seed: u64,
    steps: u32,
    baseline_ise: f64,
}

/// The objective, ready to score candidates (the mix episodes and baseline ISEs made once).
pub(crate) struct Scorer {
    params: QuadParams,
    episodes: Vec<Episode>,
    safety_seeds: Vec<u64>,
    /// Disqualifying distance of the search's flights, m.
    limit_m: f64,
}

impl Scorer {
    /// The mix objective `m` on `params`, its safety check flown with `safety_seeds` instead
    /// of `m`'s own (the checkpoint selection's validation seeds, `crate::select`).
    pub(crate) fn mix_with_safety_seeds(
        params: &QuadParams,
        m: &MixObjective,
        safety_seeds: Vec<u64>,
    ) -> Self {
        Scorer {
            safety_seeds,
            ..Scorer::new(params, &Objective::Mix(*m))
        }
    }

    fn new(params: &QuadParams, objective: &Objective) -> Self {
        match objective {
            Objective::TrainingStep => Scorer {
                params: *params,
                episodes: Vec::new(),
                safety_seeds: vec![0],
                limit_m: SAFETY_DIVERGENCE_M,
            },
            Objective::Mix(m) => {
                let episodes = (0..m.episodes)
                    .into_par_iter()
                    .map(|e| {
                        let seed = m.episode_seed(e);
                        let task = quadgain_mdp::mix::mix_task(seed);
                        let limit = task.time_limit_s.unwrap_or(task.duration_s + 2.0);
                        let steps = (limit / DT_S).round() as u32;
                        let base = fly_seeded(
                            &mut StaticGains::baseline(),
                            params,
                            task,
                            steps,
                            seed,
                            None,
                        );
                        Episode {
                            task,
                            seed,
                            steps,
                            // The floor of the normalised reward (SPEC 5.3's d̄²_base floor).
                            baseline_ise: if base.ise.is_finite() {
                                base.ise.max(MIN_BASELINE_D2_M2 * f64::from(steps) * DT_S)
                            } else {
                                f64::INFINITY
                            },
                        }
                    })
                    .collect();
                Scorer {
                    params: *params,
                    episodes,
                    safety_seeds: m.safety_seed_list(),
                    limit_m: m.divergence_m,
                }
            }
        }
    }

    /// The candidate's score (lower is better; `+∞` disqualifies).
    pub(crate) fn score(&self, ctrl: &mut dyn Controller) -> f64 {
        if self.episodes.is_empty() {
            return training_ise_of(ctrl, &self.params);
        }
        let mut sum = 0.0;
        for e in &self.episodes {
            match ise_within(ctrl, &self.params, e.task, e.seed, e.steps, self.limit_m) {
                Some(ise) => sum += ise / e.baseline_ise,
                None => return f64::INFINITY,
            }
        }
        sum / self.episodes.len() as f64
    }

    /// Within the limit on the 80 steps with every safety seed (largest steps first, stops at
    /// the first excess). With the single seed 0 and 10 m this is [`crate::eval::is_safe`].
    fn safe(&self, ctrl: &mut dyn Controller) -> bool {
        let tasks: Vec<Task> = safety_tasks().collect();
        !tasks.into_iter().rev().any(|task| {
            self.safety_seeds
                .iter()
                .any(|&s| exceeds_distance(ctrl, &self.params, task, s, SAFETY_STEPS, self.limit_m))
        })
    }

    /// Of the 80 steps, how many go past the search's limit on some safety seed, and how many
    /// diverge (past 10 m) on some safety seed: `(over_limit, diverged)`.
    pub(crate) fn envelope_counts(&self, ctrl: &mut dyn Controller) -> (usize, usize) {
        let (mut over, mut diverged) = (0, 0);
        for task in safety_tasks() {
            let past = |limit: f64, c: &mut dyn Controller| {
                self.safety_seeds
                    .iter()
                    .any(|&s| exceeds_distance(c, &self.params, task, s, SAFETY_STEPS, limit))
            };
            if past(self.limit_m, ctrl) {
                over += 1;
                if self.limit_m >= SAFETY_DIVERGENCE_M || past(SAFETY_DIVERGENCE_M, ctrl) {
                    diverged += 1;
                }
            }
        }
        (over, diverged)
    }

    fn safety_of(&self, ctrl: &mut dyn Controller) -> Safety {
        let diverged = safety_tasks()
            .filter(|&task| {
                self.safety_seeds
                    .iter()
                    .any(|&s| diverges_on_seeded(ctrl, &self.params, task, s, SAFETY_STEPS))
            })
            .count();
        Safety {
            diverged,
            steps: safety_task_count(),
        }
    }
}

/// One scored candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Scored<const D: usize> {
    u: [f64; D],
    score: f64,
    /// `None`: not checked (could not have become the best).
    safe: Option<bool>,
}

/// Score `points` in parallel; fly the safety envelope only for those better than `threshold`.
fn score_all<const D: usize, C: Controller>(
    points: &[[f64; D]],
    scorer: &Scorer,
    make: &(dyn Fn(&[f64; D]) -> C + Sync),
    threshold: f64,
) -> Vec<Scored<D>> {
    points
        .par_iter()
        .map(|u| {
            let mut c = make(u);
            let score = scorer.score(&mut c);
            let safe = (score < threshold).then(|| scorer.safe(&mut c));
            Scored { u: *u, score, safe }
        })
        .collect()
}

/// The best so far and the counters.
struct State<const D: usize> {
    best: Option<Scored<D>>,
    candidates: usize,
    safety_checked: usize,
    disqualified: usize,
}

impl<const D: usize> State<D> {
    fn new() -> Self {
        State {
            best: None,
            candidates: 0,
            safety_checked: 0,
            disqualified: 0,
        }
    }

    fn threshold(&self) -> f64 {
        self.best.map_or(f64::INFINITY, |b| b.score)
    }

    /// Score a batch; the best safe one that beats the current best replaces it. True if so.
    fn batch<C: Controller>(
        &mut self,
        points: &[[f64; D]],
        scorer: &Scorer,
        make: &(dyn Fn(&[f64; D]) -> C + Sync),
    ) -> bool {
        let scored = score_all(points, scorer, make, self.threshold());
        self.candidates += scored.len();
        self.safety_checked += scored.iter().filter(|s| s.safe.is_some()).count();
        self.disqualified += scored.iter().filter(|s| s.safe == Some(false)).count();
        // `min_by` keeps the first of equal minima: ties go to the earlier candidate.
        let winner = scored
            .into_iter()
            .filter(|s| s.safe == Some(true))
            .min_by(|a, b| a.score.total_cmp(&b.score));
        match winner {
            Some(w) if w.score < self.threshold() => {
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

/// `n` uniform points of `[−1, 1]^D`, drawn in order from `rng`.
fn random_points<const D: usize>(rng: &mut ChaCha8Rng, n: usize) -> Vec<[f64; D]> {
    (0..n)
        .map(|_| std::array::from_fn(|_| rng.random_range(-1.0..=1.0)))
        .collect()
}

/// What a search returns: the best safe point and the record.
struct Found<const D: usize> {
    best: Scored<D>,
    improving: usize,
    sigma: f64,
    candidates: usize,
    safety_checked: usize,
    disqualified: usize,
}

/// Score the `first` batches in order, then run the (1+λ)-ES from the best (σ adapted by
/// success), drawing from `rng` on this thread.
fn search<const D: usize, C: Controller>(
    first: &[Vec<[f64; D]>],
    s: &TuneSettings,
    rng: &mut ChaCha8Rng,
    scorer: &Scorer,
    make: &(dyn Fn(&[f64; D]) -> C + Sync),
) -> Result<Found<D>, TuneError> {
    let mut state = State::<D>::new();
    for batch in first {
        state.batch(batch, scorer, make);
    }
    if state.best.is_none() {
        return Err(TuneError::NoSafeCandidate);
    }
    let mut sigma = s.sigma0;
    let mut improving = 0;
    let mut offspring = vec![[0.0; D]; s.offspring];
    for _ in 0..s.generations {
        let parent = state.best.map_or([0.0; D], |b| b.u);
        for child in &mut offspring {
            *child = std::array::from_fn(|i| {
                let z: f64 = rng.sample(StandardNormal);
                (parent[i] + sigma * z).clamp(-1.0, 1.0)
            });
        }
        if state.batch(&offspring, scorer, make) {
            improving += 1;
            sigma = (sigma * SIGMA_UP).min(SIGMA_MAX);
        } else {
            sigma = (sigma / (SIGMA_UP * SIGMA_UP)).max(SIGMA_MIN);
        }
    }
    let best = state.best.ok_or(TuneError::NoSafeCandidate)?;
    Ok(Found {
        best,
        improving,
        sigma,
        candidates: state.candidates,
        safety_checked: state.safety_checked,
        disqualified: state.disqualified,
    })
}

fn pool(threads: Option<usize>) -> Result<rayon::ThreadPool, TuneError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| TuneError::Threads(e.to_string()))
}

fn validate(settings: &TuneSettings, objective: &Objective) -> Result<(), TuneError> {
    settings.validate()?;
    if let Objective::Mix(m) = objective {
        m.validate()?;
    }
    Ok(())
}

/// Search the best static gains on `params` (see the module docs) on the training step.
/// `threads`: size of the pool (`None`: rayon's default, every core); the result does not
/// depend on it.
pub fn tune(
    params: &QuadParams,
    settings: &TuneSettings,
    threads: Option<usize>,
) -> Result<TunedStatic, TuneError> {
    tune_static(params, settings, &Objective::TrainingStep, threads)
}

/// [`tune`] with a choice of [`Objective`].
pub fn tune_static(
    params: &QuadParams,
    settings: &TuneSettings,
    objective: &Objective,
    threads: Option<usize>,
) -> Result<TunedStatic, TuneError> {
    validate(settings, objective)?;
    pool(threads)?.install(|| static_search(params, settings, objective))
}

fn static_search(
    params: &QuadParams,
    s: &TuneSettings,
    objective: &Objective,
) -> Result<TunedStatic, TuneError> {
    let scorer = Scorer::new(params, objective);
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    // The baseline first (so the result is never worse than it when it is safe), then the
    // corners and the random points as one batch.
    let mut second: Vec<[f64; 6]> = corners();
    second.extend(random_points::<6>(&mut rng, s.random));
    let make = |u: &[f64; 6]| StaticGains(gains_at(u));
    let found = search(&[vec![[0.0; 6]], second], s, &mut rng, &scorer, &make)?;
    let gains = gains_at(&found.best.u);
    let mut ctrl = StaticGains(gains);
    let base_step = training_ise(&Gains::baseline(), params);
    let own_step = training_ise(&gains, params);
    Ok(TunedStatic {
        gains,
        training_task: TrainingScore {
            task: "training step: hover at (0, 0) m, reference (1, 1) m, flown 5 s".into(),
            steps: TRAINING_STEPS,
            ise: own_step,
            baseline_ise: base_step,
            ise_change_pct: 100.0 * (own_step - base_step) / base_step,
        },
        mix: mix_record(objective, found.best.score),
        safety: scorer.safety_of(&mut ctrl),
        search: found.record(s),
    })
}

impl<const D: usize> Found<D> {
    fn record(&self, s: &TuneSettings) -> SearchRecord {
        SearchRecord {
            settings: *s,
            candidates: self.candidates,
            safety_checked: self.safety_checked,
            disqualified: self.disqualified,
            improving_generations: self.improving,
            final_sigma: self.sigma,
        }
    }
}

fn mix_record(objective: &Objective, score: f64) -> Option<MixScore> {
    match objective {
        Objective::TrainingStep => None,
        Objective::Mix(m) => Some(MixScore {
            settings: *m,
            ise_ratio: score,
            ise_change_pct: 100.0 * (score - 1.0),
        }),
    }
}

/// The mix-objective score of a result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MixScore {
    /// The objective's settings.
    #[serde(flatten)]
    pub settings: MixObjective,
    /// Mean over the episodes of `ISE / ISE_baseline` (1 = the baseline).
    pub ise_ratio: f64,
    /// `100·(ise_ratio − 1)`, %.
    pub ise_change_pct: f64,
}

/// Settings of the schedule search; `Default` is what `quadgain-eval --tune-schedule` uses:
/// 256 random points, 120 generations of λ = 16, σ₀ = 0.2, seed 0.
pub fn schedule_settings() -> TuneSettings {
    TuneSettings {
        random: 256,
        generations: 120,
        offspring: 16,
        sigma0: 0.2,
        seed: 0,
    }
}

/// The result of [`tune_schedule`]; serialised, the `schedule.json` document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TunedSchedule {
    /// The best safe schedule.
    pub schedule: GainSchedule,
    /// The static gains the search started from (near = far = these).
    pub start: Gains,
    /// Its objective score (mix objective; `None` on the training step).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mix: Option<MixScore>,
    /// Its training-step ISE (the training-step objective's score), m²·s.
    pub training_step_ise: f64,
    /// Its safety envelope, flown with the search's safety seeds (0 diverged by construction).
    pub safety: Safety,
    /// The search.
    pub search: SearchRecord,
}

/// Search the best safe [`GainSchedule`] for `objective`: the start schedule near = far =
/// `start` (scales 0.5 m) first, then `settings.random` uniform points of the 14-dimensional
/// box (no corners: 2¹⁴ are too many), then the (1+λ)-ES from the best. Same determinism as
/// [`tune`].
pub fn tune_schedule(
    params: &QuadParams,
    settings: &TuneSettings,
    objective: &Objective,
    start: &Gains,
    threads: Option<usize>,
) -> Result<TunedSchedule, TuneError> {
    validate(settings, objective)?;
    pool(threads)?.install(|| {
        let scorer = Scorer::new(params, objective);
        let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
        let p = point_of(start);
        let first: [f64; 14] = std::array::from_fn(|i| if i < 12 { p[i % 6] } else { 0.0 });
        let random = random_points::<14>(&mut rng, settings.random);
        let make = |u: &[f64; 14]| schedule_at(u);
        let found = search(&[vec![first], random], settings, &mut rng, &scorer, &make)?;
        let mut schedule = schedule_at(&found.best.u);
        Ok(TunedSchedule {
            schedule,
            start: *start,
            mix: mix_record(objective, found.best.score),
            training_step_ise: training_ise_of(&mut schedule, params),
            safety: scorer.safety_of(&mut schedule),
            search: found.record(settings),
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::static_file::load_static;
    use serde_json::Value;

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
        let scorer = Scorer::new(&p, &Objective::TrainingStep);
        let make = |u: &[f64; 6]| StaticGains(gains_at(u));
        let s = score_all(&[u, [0.0; 6]], &scorer, &make, f64::INFINITY);
        // It beats the baseline on the training step, but diverges on the envelope.
        assert!(s[0].score < s[1].score, "{} vs {}", s[0].score, s[1].score);
        assert_eq!(s[0].safe, Some(false));
        assert_eq!(s[1].safe, Some(true));
        // A candidate no better than the threshold is not flown on the envelope at all.
        assert_eq!(score_all(&[u], &scorer, &make, 0.0)[0].safe, None);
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

    fn mix(episodes: usize) -> MixObjective {
        MixObjective {
            episodes,
            ..MixObjective::default()
        }
    }

    #[test]
    fn the_mix_objective_is_the_mean_ratio_to_the_baseline_on_the_same_draws() {
        let p = QuadParams::REAL;
        let m = mix(6);
        let scorer = Scorer::new(&p, &Objective::Mix(m));
        assert_eq!(scorer.safety_seeds, [0, 1, 2, 3, 4]);
        assert_eq!(scorer.limit_m, 5.0);
        for (e, ep) in scorer.episodes.iter().enumerate() {
            assert_eq!(ep.seed, m.episode_seed(e));
            assert_eq!(ep.task, quadgain_mdp::mix::mix_task(ep.seed));
            let limit = ep.task.time_limit_s.unwrap();
            assert_eq!(ep.steps, (limit / DT_S).round() as u32);
        }
        // The baseline against itself: every ratio exactly 1.
        assert_eq!(scorer.score(&mut StaticGains::baseline()), 1.0);
        // Another controller: the mean of its ratios, recomputed by hand.
        let g = Gains::from_array([1.16, -0.5, 5.0, 15.6, 1.7, 15.0]);
        let by_hand: f64 = scorer
            .episodes
            .iter()
            .map(|ep| {
                let f = fly_seeded(&mut StaticGains(g), &p, ep.task, ep.steps, ep.seed, None);
                let b = fly_seeded(
                    &mut StaticGains::baseline(),
                    &p,
                    ep.task,
                    ep.steps,
                    ep.seed,
                    None,
                );
                f.ise / b.ise
            })
            .sum::<f64>()
            / 6.0;
        let got = scorer.score(&mut StaticGains(g));
        assert!(got < 0.9, "better than the baseline: {got}");
        assert!((got - by_hand).abs() < 1e-12, "{got} vs {by_hand}");
    }

    #[test]
    fn a_candidate_beyond_the_margin_on_a_training_episode_is_out() {
        // With a 1 m margin every candidate is out on the first mix step longer than 1 m
        // (d is the step's length at t = 0): nothing is left to save.
        let m = MixObjective {
            divergence_m: 1.0,
            ..mix(12)
        };
        let has_long_step =
            (0..12).any(
                |e| match quadgain_mdp::mix::mix_task(m.episode_seed(e)).profile {
                    quadgain_mdp::task::Profile::Step { x_m, y_m } => x_m.hypot(y_m) > 1.0,
                    _ => false,
                },
            );
        assert!(
            has_long_step,
            "the first 12 episodes hold a step longer than 1 m"
        );
        let r = tune_static(&QuadParams::REAL, &small(1), &Objective::Mix(m), Some(1));
        assert_eq!(r.unwrap_err(), TuneError::NoSafeCandidate);
        let e = tune_static(
            &QuadParams::REAL,
            &small(1),
            &Objective::Mix(MixObjective {
                divergence_m: 20.0,
                ..mix(4)
            }),
            Some(1),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("divergence_m = 20") && e.contains("[1, 10] m"),
            "{e}"
        );
        let e = tune_static(
            &QuadParams::REAL,
            &small(1),
            &Objective::Mix(mix(0)),
            Some(1),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("episodes = 0") && e.contains("[1, 10000]"),
            "{e}"
        );
    }

    #[test]
    fn the_schedule_search_is_safe_deterministic_and_starts_from_the_static_gains() {
        let p = QuadParams::REAL;
        let objective = Objective::Mix(mix(3));
        let settings = TuneSettings {
            random: 3,
            generations: 2,
            offspring: 3,
            sigma0: 0.2,
            seed: 5,
        };
        // A safe static start on `real` (inside the margin on every safety flight).
        let start = Gains::from_array([1.0, -0.3, 6.0, 14.0, 1.5, 12.0]);
        let scorer = Scorer::new(&p, &objective);
        assert!(scorer.safe(&mut StaticGains(start)), "the start is safe");
        let one = tune_schedule(&p, &settings, &objective, &start, Some(1)).unwrap();
        let two = tune_schedule(&p, &settings, &objective, &start, Some(2)).unwrap();
        assert_eq!(one, two);
        assert_eq!(one.search.candidates, 1 + 3 + 2 * 3);
        // No worse than the start (near = far = start, which was safe).
        let start_score = scorer.score(&mut StaticGains(start));
        let own = scorer.score(&mut one.schedule.clone());
        assert!(own <= start_score + 1e-12, "{own} vs {start_score}");
        assert_eq!(one.mix.as_ref().map(|m| m.ise_ratio), Some(own));
        assert_eq!(one.safety.diverged, 0);
        assert!(scorer.safe(&mut one.schedule.clone()));
        // The start point maps back to the start's gains (up to rounding).
        let s0 = schedule_at(&std::array::from_fn(|i| {
            if i < 12 { point_of(&start)[i % 6] } else { 0.0 }
        }));
        for (a, b) in s0.near.to_array().iter().zip(start.to_array()) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        assert!((s0.scale_x_m - 0.5).abs() < 1e-12 && (s0.scale_y_m - 0.5).abs() < 1e-12);
        // The box's ends are the scale range's ends.
        let ends = schedule_at(&std::array::from_fn(|i| if i == 12 { -1.0 } else { 1.0 }));
        assert_eq!((ends.scale_x_m, ends.scale_y_m), (MIN_SCALE_M, MAX_SCALE_M));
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
