//! The evaluation suite on a (realistic) plant: the three SPEC trajectories × K noise seeds,
//! H held-out random steps, and the safety envelope with noise; deterministic, scored on rayon.
//!
//! **Seeds.** Every controller flies the same draws:
//! - trajectory `t` with noise seed `k` for `k = 0 … K−1` (seed 0 is the single noise
//!   realisation of the plain evaluation, `eval::evaluate`);
//! - held-out step `i`: its distance (uniform 0.3–2.5 m), direction (uniform angle) and noise
//!   seed are the `i`-th triple of draws of one ChaCha8 stream seeded with
//!   [`HELDOUT_STREAM_SEED`], a constant used nowhere else. Training never draws from it: an
//!   actor's mix tasks come from `mix::mix_task(s) = draw(stream_rng(s, Stream::Task))`, i.e.
//!   ChaCha8 keyed by `mix64(mix64(s) ^ 3)` for its episode seeds `s`, and the tuning's
//!   episodes are mix tasks of their own seeds; the held-out stream would coincide with one of
//!   them only if a 64-bit key collided (`tests::held_out_steps_are_not_training_tasks`
//!   checks the first 4096 episodes of 16 actors and the tuning set);
//! - safety step `j` (SPEC 5.1, 80 steps) with each noise seed `k = 0 … K−1`; a step counts as
//!   diverged if any of its K flights diverges (`d > 10 m`), so "n of 80" is comparable with
//!   SPEC 5.1 and stricter than one draw per step. The JSON also has the diverged flights of
//!   the 80·K.
//!
//! A held-out step is flown 5 s (500 steps, no early end); it diverges if `d > 10 m` at any
//! step. Its ISE enters the held-out mean only if it did not diverge (a diverged flight's ISE
//! measures nothing; the count says how many were left out).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::controller::Controller;
use crate::eval::{
    SAFETY_DIVERGENCE_M, SAFETY_STEPS, diverges_on_seeded, fly_seeded, safety_task_count,
    safety_tasks,
};
use quadgain_mdp::gains::Gains;
use quadgain_mdp::params::QuadParams;
use quadgain_mdp::task::Task;

/// Seed of the held-out steps' stream (a constant no other part of quadgain seeds with).
pub const HELDOUT_STREAM_SEED: u64 = 0x6865_6c64_5f6f_7574; // "held_out"
/// Shortest held-out step, m (as the mix step family).
pub const HELDOUT_MIN_M: f64 = 0.3;
/// Longest held-out step, m.
pub const HELDOUT_MAX_M: f64 = 2.5;
/// Steps a held-out step is flown (5 s).
pub const HELDOUT_STEPS: u32 = 500;
/// Largest K and H accepted.
pub const MAX_SUITE_COUNT: usize = 1000;

/// What the suite flies. `Default`: K = 5 noise seeds, H = 32 held-out steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SuiteSpec {
    /// K: noise seeds `0 … K−1` of every trajectory and safety step. Default 5.
    pub noise_seeds: usize,
    /// H: held-out random steps. Default 32.
    pub heldout_steps: usize,
}

impl Default for SuiteSpec {
    fn default() -> Self {
        SuiteSpec {
            noise_seeds: 5,
            heldout_steps: 32,
        }
    }
}

/// A suite setting out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("suite setting {field} = {value} is outside the allowed range [1, {MAX_SUITE_COUNT}]")]
pub struct SuiteError {
    /// `noise_seeds` or `heldout_steps`.
    pub field: &'static str,
    /// The value given.
    pub value: usize,
}

/// One held-out step: the goal and the noise seed of its flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldOutStep {
    /// The task (from hover at the origin, a step to the goal at `t = 0`).
    pub task: Task,
    /// Reset (noise) seed of its flight.
    pub seed: u64,
}

impl SuiteSpec {
    /// Check K and H against `[1, 1000]`.
    pub fn validate(&self) -> Result<(), SuiteError> {
        for (field, value) in [
            ("noise_seeds", self.noise_seeds),
            ("heldout_steps", self.heldout_steps),
        ] {
            if value == 0 || value > MAX_SUITE_COUNT {
                return Err(SuiteError { field, value });
            }
        }
        Ok(())
    }

    /// The noise seeds `0 … K−1`.
    pub fn seeds(&self) -> Vec<u64> {
        (0..self.noise_seeds as u64).collect()
    }

    /// The H held-out steps (see the module docs).
    pub fn heldout(&self) -> Vec<HeldOutStep> {
        let mut rng = ChaCha8Rng::seed_from_u64(HELDOUT_STREAM_SEED);
        (0..self.heldout_steps)
            .map(|_| {
                let r: f64 = rng.random_range(HELDOUT_MIN_M..=HELDOUT_MAX_M);
                let a: f64 = rng.random_range(0.0..2.0 * PI);
                let seed: u64 = rng.random();
                let mut task = Task::step_to(r * a.cos(), r * a.sin());
                task.name = "heldout_step";
                HeldOutStep { task, seed }
            })
            .collect()
    }
}

/// A controller's scores on one trajectory over the K noise seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SuiteTrajectory {
    /// `waypoints`, `circle` or `figure_eight`.
    pub name: String,
    /// Steps flown (horizon `T + 3 s`).
    pub steps: u32,
    /// Mean ISE over the seeds, m²·s.
    pub ise: f64,
    /// Mean ITSE over the seeds, m²·s².
    pub itse: f64,
    /// ISE per noise seed, in seed order, m²·s.
    pub ise_per_seed: Vec<f64>,
    /// ITSE per noise seed, m²·s².
    pub itse_per_seed: Vec<f64>,
}

/// A controller's held-out steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeldOutScore {
    /// Steps flown (H).
    pub steps: usize,
    /// Mean ISE over the steps that did not diverge, m²·s (`null` in JSON if all diverged).
    pub ise: f64,
    /// Steps on which `d > 10 m` at some time.
    pub diverged: usize,
    /// ISE per step, in draw order (`null`: diverged), m²·s.
    pub ise_per_step: Vec<Option<f64>>,
}

/// A controller's safety envelope on the suite's plant with noise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SuiteSafety {
    /// Steps diverged with at least one of the K noise seeds.
    pub diverged: usize,
    /// Steps: 80.
    pub steps: usize,
    /// Flights diverged of the `steps × K`.
    pub flights_diverged: usize,
    /// Flights flown (`steps × K`).
    pub flights: usize,
}

/// One controller's suite result; serialised, an entry of `quadgain-eval --suite --json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SuiteReport {
    /// `baseline`, `tuned_static`, `tuned_schedule`, `policy` (set by the caller).
    pub controller: String,
    /// Per trajectory, table order.
    pub trajectories: Vec<SuiteTrajectory>,
    /// The held-out steps.
    pub heldout: HeldOutScore,
    /// The safety envelope.
    pub safety: SuiteSafety,
}

/// One flight of the suite.
#[derive(Debug, Clone, Copy)]
enum Job {
    Trajectory { t: usize, seed: u64 },
    HeldOut { i: usize },
    Safety { j: usize, seed: u64 },
}

/// Result of a [`Job`]: `(ise, itse)` of a full flight, or whether a safety flight diverged.
#[derive(Debug, Clone, Copy)]
enum Outcome {
    Flight { ise: f64, itse: f64, diverged: bool },
    Safety(bool),
}

fn jobs(spec: &SuiteSpec) -> Vec<Job> {
    let mut v = Vec::new();
    for t in 0..3 {
        for seed in spec.seeds() {
            v.push(Job::Trajectory { t, seed });
        }
    }
    v.extend((0..spec.heldout_steps).map(|i| Job::HeldOut { i }));
    for j in 0..safety_task_count() {
        for seed in spec.seeds() {
            v.push(Job::Safety { j, seed });
        }
    }
    v
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Builds a fresh controller for each flight (flights run in parallel).
pub type ControllerFactory<'a> = &'a (dyn Fn() -> Box<dyn Controller> + Sync);

/// How [`run_suite_with`] flies the suite's flights.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightOrder {
    /// On the current rayon pool, flights interleaved across its threads.
    Parallel,
    /// One after another on the calling thread, in the suite's order: for a controller that
    /// must not be called from two threads or two flights at once (a Python callable that
    /// keeps state between decisions).
    InOrder,
}

/// Fly the suite with the controllers `make` builds, on the current rayon pool. The result
/// depends on the spec, the plant and the controller only (not on the number of threads).
pub fn run_suite(
    spec: &SuiteSpec,
    params: &QuadParams,
    controller: &str,
    make: ControllerFactory<'_>,
) -> Result<SuiteReport, SuiteError> {
    run_suite_with(spec, params, controller, make, FlightOrder::Parallel)
}

/// [`run_suite`] with the flights flown in `order`; the report is the same either way for a
/// controller whose gains depend on the observation only.
pub fn run_suite_with(
    spec: &SuiteSpec,
    params: &QuadParams,
    controller: &str,
    make: ControllerFactory<'_>,
    order: FlightOrder,
) -> Result<SuiteReport, SuiteError> {
    spec.validate()?;
    let trajectories = Task::evaluation_set();
    let heldout = spec.heldout();
    let safety: Vec<Task> = safety_tasks().collect();
    let fly = |job: &Job| -> Outcome {
        let mut c = make();
        match *job {
            Job::Trajectory { t, seed } => {
                let task = trajectories[t];
                let f = fly_seeded(
                    c.as_mut(),
                    params,
                    task,
                    task.eval_horizon_steps(),
                    seed,
                    None,
                );
                Outcome::Flight {
                    ise: f.ise,
                    itse: f.itse,
                    diverged: false,
                }
            }
            Job::HeldOut { i } => {
                let h = heldout[i];
                let f = fly_seeded(c.as_mut(), params, h.task, HELDOUT_STEPS, h.seed, None);
                Outcome::Flight {
                    ise: f.ise,
                    itse: f.itse,
                    diverged: f.max_distance_m.is_nan() || f.max_distance_m > SAFETY_DIVERGENCE_M,
                }
            }
            Job::Safety { j, seed } => Outcome::Safety(diverges_on_seeded(
                c.as_mut(),
                params,
                safety[j],
                seed,
                SAFETY_STEPS,
            )),
        }
    };
    let jobs = jobs(spec);
    let outcomes: Vec<Outcome> = match order {
        FlightOrder::Parallel => jobs.par_iter().map(fly).collect(),
        FlightOrder::InOrder => jobs.iter().map(fly).collect(),
    };

    let k = spec.noise_seeds;
    let flights = |range: std::ops::Range<usize>| -> Vec<(f64, f64, bool)> {
        outcomes[range]
            .iter()
            .map(|o| match *o {
                Outcome::Flight {
                    ise,
                    itse,
                    diverged,
                } => (ise, itse, diverged),
                Outcome::Safety(_) => unreachable!("jobs() orders flights before safety"),
            })
            .collect()
    };
    let trajectories = trajectories
        .iter()
        .enumerate()
        .map(|(t, task)| {
            let f = flights(t * k..(t + 1) * k);
            let ise_per_seed: Vec<f64> = f.iter().map(|x| x.0).collect();
            let itse_per_seed: Vec<f64> = f.iter().map(|x| x.1).collect();
            SuiteTrajectory {
                name: task.name.to_string(),
                steps: task.eval_horizon_steps(),
                ise: mean(&ise_per_seed),
                itse: mean(&itse_per_seed),
                ise_per_seed,
                itse_per_seed,
            }
        })
        .collect();
    let h = flights(3 * k..3 * k + spec.heldout_steps);
    let ise_per_step: Vec<Option<f64>> = h.iter().map(|x| (!x.2).then_some(x.0)).collect();
    let kept: Vec<f64> = ise_per_step.iter().flatten().copied().collect();
    let heldout = HeldOutScore {
        steps: spec.heldout_steps,
        ise: if kept.is_empty() {
            f64::NAN
        } else {
            mean(&kept)
        },
        diverged: h.iter().filter(|x| x.2).count(),
        ise_per_step,
    };
    let safe: Vec<bool> = outcomes[3 * k + spec.heldout_steps..]
        .iter()
        .map(|o| matches!(o, Outcome::Safety(true)))
        .collect();
    let safety = SuiteSafety {
        diverged: safe.chunks(k).filter(|c| c.iter().any(|&d| d)).count(),
        steps: safety_task_count(),
        flights_diverged: safe.iter().filter(|&&d| d).count(),
        flights: safe.len(),
    };
    Ok(SuiteReport {
        controller: controller.to_string(),
        trajectories,
        heldout,
        safety,
    })
}

/// The gains a controller chose at a step, with the measured error magnitudes it saw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainSample {
    /// `|e_x|` of the observation, m.
    pub ex_abs_m: f64,
    /// `|e_y|` of the observation, m.
    pub ey_abs_m: f64,
    /// The gains chosen.
    pub gains: Gains,
}

/// Passes the observations through to `inner` and records what it chose.
struct Recorder<'a> {
    inner: &'a mut dyn Controller,
    out: &'a mut Vec<GainSample>,
}

impl Controller for Recorder<'_> {
    fn gains(&mut self, observation: &[f64; 6]) -> Gains {
        let gains = self.inner.gains(observation);
        self.out.push(GainSample {
            ex_abs_m: observation[0].abs(),
            ey_abs_m: observation[4].abs(),
            gains,
        });
        gains
    }

    fn reset(&mut self) {
        self.inner.reset();
    }
}

/// The gains `make`'s controller chooses over the suite's trajectory flights (every noise
/// seed) and held-out steps, every step (for the gains-against-error figure), in flight order.
pub fn record_gains(
    spec: &SuiteSpec,
    params: &QuadParams,
    make: ControllerFactory<'_>,
) -> Vec<GainSample> {
    let mut flights: Vec<(Task, u32, u64)> = Vec::new();
    for task in Task::evaluation_set() {
        for seed in spec.seeds() {
            flights.push((task, task.eval_horizon_steps(), seed));
        }
    }
    for h in spec.heldout() {
        flights.push((h.task, HELDOUT_STEPS, h.seed));
    }
    let parts: Vec<Vec<GainSample>> = flights
        .par_iter()
        .map(|&(task, steps, seed)| {
            let mut c = make();
            let mut out = Vec::with_capacity(steps as usize);
            let mut r = Recorder {
                inner: c.as_mut(),
                out: &mut out,
            };
            fly_seeded(&mut r, params, task, steps, seed, None);
            out
        })
        .collect();
    parts.concat()
}

fn pct(value: f64, reference: f64) -> String {
    let p = 100.0 * (value - reference) / reference;
    if p.is_finite() {
        format!("{p:+.1} %").replace('-', "−")
    } else {
        "—".into()
    }
}

/// The suite table (markdown): per trajectory the mean ISE with its change against the
/// baseline (the row labelled `baseline`) and against the tuned static gains
/// (`tuned_static`), the held-out steps' mean ISE and divergences, and the safety envelope.
pub fn table(rows: &[SuiteReport]) -> String {
    let find = |label: &str| rows.iter().find(|r| r.controller == label);
    let (base, stat) = (find("baseline"), find("tuned_static"));
    let mut md = String::from("| controller |");
    let names: Vec<&str> = rows
        .first()
        .map(|r| r.trajectories.iter().map(|t| t.name.as_str()).collect())
        .unwrap_or_default();
    for n in &names {
        md += &format!(" {n} ISE (vs baseline / vs tuned static) |");
    }
    md += " mean vs baseline | mean vs tuned static | held-out ISE | held-out diverged | safety diverged |\n|---|";
    md += &"---|".repeat(names.len() + 5);
    md += "\n";
    let mean_change = |r: &SuiteReport, other: Option<&SuiteReport>| -> String {
        let Some(o) = other else { return "—".into() };
        let p: Vec<f64> = r
            .trajectories
            .iter()
            .zip(&o.trajectories)
            .map(|(a, b)| 100.0 * (a.ise - b.ise) / b.ise)
            .collect();
        let m = mean(&p);
        if m.is_finite() {
            format!("{m:+.1} %").replace('-', "−")
        } else {
            "—".into()
        }
    };
    for r in rows {
        md += &format!("| {} |", r.controller);
        for (i, t) in r.trajectories.iter().enumerate() {
            let vs = |o: Option<&SuiteReport>| {
                o.filter(|o| o.controller != r.controller)
                    .map_or("—".to_string(), |o| pct(t.ise, o.trajectories[i].ise))
            };
            md += &format!(" {:.4} ({} / {}) |", t.ise, vs(base), vs(stat));
        }
        let (own_base, own_stat) = (
            base.filter(|o| o.controller != r.controller),
            stat.filter(|o| o.controller != r.controller),
        );
        md += &format!(
            " {} | {} | {:.4} | {} of {} | {} of {} ({} of {} flights) |\n",
            mean_change(r, own_base),
            mean_change(r, own_stat),
            r.heldout.ise,
            r.heldout.diverged,
            r.heldout.steps,
            r.safety.diverged,
            r.safety.steps,
            r.safety.flights_diverged,
            r.safety.flights,
        );
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::StaticGains;
    use crate::eval::{evaluate, safety_divergences};
    use crate::tune::MixObjective;
    use quadgain_mdp::task::Profile;
    use quadgain_protocol::seed::sampler_seed;

    fn small() -> SuiteSpec {
        SuiteSpec {
            noise_seeds: 2,
            heldout_steps: 4,
        }
    }

    fn baseline() -> Box<dyn Controller> {
        Box::new(StaticGains::baseline())
    }

    fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a pool of 1 or 2 threads can be built")
            .install(f)
    }

    #[test]
    fn the_same_bytes_on_one_or_two_threads() {
        let p = QuadParams::REAL;
        let run = |n| {
            let r = in_pool(n, || {
                run_suite(&small(), &p, "baseline", &baseline).unwrap()
            });
            serde_json::to_string(&r).unwrap()
        };
        let one = run(1);
        assert_eq!(one, run(2));
        assert!(one.contains("\"ise_per_seed\""), "{one}");
    }

    #[test]
    fn in_order_the_same_bytes_and_each_flight_begins_after_the_last_ends() {
        use std::sync::{Arc, Mutex};
        type Log = Arc<Mutex<Vec<(usize, std::thread::ThreadId)>>>;
        /// Records which flight each decision belongs to and the thread that made it.
        struct Recorder(usize, Log);
        impl Controller for Recorder {
            fn gains(&mut self, _: &[f64; 6]) -> quadgain_mdp::gains::Gains {
                let id = std::thread::current().id();
                self.1.lock().unwrap().push((self.0, id));
                quadgain_mdp::gains::Gains::baseline()
            }
        }
        let p = QuadParams::REAL;
        let log = Log::default();
        let next = std::sync::atomic::AtomicUsize::new(0);
        let make = || -> Box<dyn Controller> {
            let flight = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            Box::new(Recorder(flight, Arc::clone(&log)))
        };
        let in_order = in_pool(2, || {
            run_suite_with(&small(), &p, "baseline", &make, FlightOrder::InOrder).unwrap()
        });
        let parallel = in_pool(2, || {
            run_suite(&small(), &p, "baseline", &baseline).unwrap()
        });
        assert_eq!(
            serde_json::to_string(&in_order).unwrap(),
            serde_json::to_string(&parallel).unwrap()
        );
        let log = log.lock().unwrap().clone();
        // Flights 0, 1, 2, … each whole before the next, all on one thread.
        let flights = next.into_inner();
        assert_eq!(flights, jobs(&small()).len());
        assert!(
            log.windows(2)
                .all(|w| w[1].0 == w[0].0 || w[1].0 == w[0].0 + 1)
        );
        assert_eq!(log.last().map(|l| l.0), Some(flights - 1));
        assert!(log.iter().all(|l| l.1 == log[0].1));
    }

    #[test]
    fn seed_zero_is_the_plain_evaluation_and_the_means_are_means() {
        let p = QuadParams::REAL;
        let r = run_suite(&small(), &p, "baseline", &baseline).unwrap();
        let plain = evaluate(&mut StaticGains::baseline(), &p, false);
        for (s, e) in r.trajectories.iter().zip(&plain.trajectories) {
            assert_eq!(s.name, e.name);
            assert_eq!(
                s.ise_per_seed[0], e.ise,
                "seed 0 = the plain evaluation's draws"
            );
            assert_ne!(
                s.ise_per_seed[1], e.ise,
                "seed 1 is another noise realisation"
            );
            assert_eq!(s.ise, (s.ise_per_seed[0] + s.ise_per_seed[1]) / 2.0);
        }
        // The safety envelope with K = 1 is the plain evaluation's (seed 0 for every step).
        let one = SuiteSpec {
            noise_seeds: 1,
            heldout_steps: 1,
        };
        let r1 = run_suite(&one, &p, "baseline", &baseline).unwrap();
        assert_eq!(
            r1.safety.diverged,
            safety_divergences(&mut StaticGains::baseline(), &p)
        );
        assert_eq!((r1.safety.steps, r1.safety.flights), (80, 80));
        // K = 2: a step diverges if either flight does; flights are counted one by one.
        assert_eq!(r.safety.flights, 160);
        assert!(r.safety.diverged >= r1.safety.diverged);
        assert!(r.safety.flights_diverged >= r.safety.diverged);
    }

    #[test]
    fn held_out_steps_are_seeded_steps_of_the_mix_step_family() {
        let h = SuiteSpec::default().heldout();
        assert_eq!(h.len(), 32);
        assert_eq!(
            h,
            SuiteSpec::default().heldout(),
            "fixed, not random per call"
        );
        // A prefix of a longer draw: H only adds steps.
        assert_eq!(h[..4], small().heldout()[..]);
        for s in &h {
            let Profile::Step { x_m, y_m } = s.task.profile else {
                panic!("{:?}", s.task)
            };
            let r = x_m.hypot(y_m);
            assert!((0.3 - 1e-12..=2.5 + 1e-12).contains(&r), "{r}");
            assert_eq!(s.task.start, (0.0, 0.0));
        }
        let seeds: std::collections::HashSet<u64> = h.iter().map(|s| s.seed).collect();
        assert_eq!(seeds.len(), 32, "every step its own noise draws");
    }

    #[test]
    fn held_out_steps_are_not_training_tasks() {
        // The first 4096 episode seeds of 4 actors of 4 run seeds (an actor's VecEnv resets
        // env i with s0 + i, then s0 + i + n, …: the episode seeds of an actor are s0, s0+1, …),
        // and the tuning's 64 + 1000 episodes: no mix task is a held-out step, and no episode
        // uses a held-out step's noise seed.
        let held = SuiteSpec {
            noise_seeds: 1,
            heldout_steps: 64,
        }
        .heldout();
        let goals: Vec<(f64, f64)> = held.iter().map(|h| h.task.goal()).collect();
        let held_seeds: Vec<u64> = held.iter().map(|h| h.seed).collect();
        let mut episode_seeds: Vec<u64> = Vec::new();
        for run_seed in 0..4u64 {
            for actor in 0..4u32 {
                let s0 = sampler_seed(run_seed, actor, u32::MAX);
                episode_seeds.extend((0..4096u64).map(|m| s0.wrapping_add(m)));
            }
        }
        let m = MixObjective {
            episodes: 1064,
            ..MixObjective::default()
        };
        episode_seeds.extend((0..m.episodes).map(|e| m.episode_seed(e)));
        let mut steps = 0;
        for &s in &episode_seeds {
            assert!(
                !held_seeds.contains(&s),
                "episode seed {s} is a held-out seed"
            );
            let t = quadgain_mdp::mix::mix_task(s);
            if let Profile::Step { .. } = t.profile {
                steps += 1;
                assert!(!goals.contains(&t.goal()), "seed {s}: {:?}", t.goal());
            }
        }
        assert!(
            steps > 20_000,
            "about a third of the episodes are steps: {steps}"
        );
    }

    #[test]
    fn a_diverging_controller_is_counted_and_left_out_of_the_mean() {
        // The SPEC 5.1 corner diverges on the large steps of the real plant.
        let corner = Gains::from_array([2.0, -0.5, 10.0, 10.0, 3.0, 15.0]);
        let make = || -> Box<dyn Controller> { Box::new(StaticGains(corner)) };
        let spec = SuiteSpec {
            noise_seeds: 1,
            heldout_steps: 8,
        };
        let r = run_suite(&spec, &QuadParams::REAL, "static", &make).unwrap();
        assert!(r.heldout.diverged > 0, "{:?}", r.heldout);
        let kept: Vec<f64> = r.heldout.ise_per_step.iter().flatten().copied().collect();
        assert_eq!(kept.len(), 8 - r.heldout.diverged);
        if !kept.is_empty() {
            assert_eq!(r.heldout.ise, kept.iter().sum::<f64>() / kept.len() as f64);
        }
        assert_eq!(
            r.safety.diverged, 69,
            "docs/environment.md: 69 of 80 on real"
        );
    }

    #[test]
    fn recorded_gains_are_what_the_controller_chose() {
        let s = crate::schedule::GainSchedule::try_new(
            Gains::baseline(),
            Gains::from_array([0.5, -0.1, 5.0, 10.0, 0.5, 5.0]),
            0.5,
            0.5,
        )
        .unwrap();
        let make = move || -> Box<dyn Controller> { Box::new(s) };
        let spec = SuiteSpec {
            noise_seeds: 1,
            heldout_steps: 2,
        };
        let rec = record_gains(&spec, &QuadParams::REAL, &make);
        let n: u32 = Task::evaluation_set()
            .iter()
            .map(|t| t.eval_horizon_steps())
            .sum::<u32>()
            + 2 * HELDOUT_STEPS;
        assert_eq!(rec.len(), n as usize);
        for r in rec.iter().step_by(97) {
            assert_eq!(r.gains, s.gains_at(r.ex_abs_m, r.ey_abs_m));
        }
    }

    #[test]
    fn the_table_compares_with_baseline_and_tuned_static() {
        let p = QuadParams::REAL;
        let spec = small();
        let b = run_suite(&spec, &p, "baseline", &baseline).unwrap();
        let mut st = b.clone();
        st.controller = "tuned_static".into();
        for t in &mut st.trajectories {
            t.ise /= 2.0;
        }
        let md = table(&[b, st]);
        assert!(md.contains("| tuned_static |"), "{md}");
        assert!(md.contains("(−50.0 % / —)"), "{md}");
        assert!(md.contains("| −50.0 % | — |"), "{md}");
        assert!(
            md.lines().nth(2).unwrap().starts_with("| baseline |"),
            "{md}"
        );
    }

    #[test]
    fn bad_specs_name_the_field() {
        let e = run_suite(
            &SuiteSpec {
                noise_seeds: 0,
                heldout_steps: 3,
            },
            &QuadParams::REAL,
            "baseline",
            &baseline,
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "suite setting noise_seeds = 0 is outside the allowed range [1, 1000]"
        );
    }
}
