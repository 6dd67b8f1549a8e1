//! The evaluation job (SPEC 1.5) and the safety envelope (SPEC 5.1), for any gain controller.

use crate::controller::{Controller, StaticGains};
use quadgain_mdp::env::QuadEnv;
use quadgain_mdp::gains::Gains;
use quadgain_mdp::params::QuadParams;
use quadgain_mdp::task::Task;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Which controller an evaluation runs.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerChoice {
    /// The baseline static gains.
    Baseline,
    /// User-given static gains (validated).
    Static(Gains),
    /// Static gains found by the search of [`crate::tune`] (from a `static.json`, validated).
    TunedStatic(Gains),
    /// A trained policy (its flat parameter vector, from a verified checkpoint).
    Policy(Vec<f32>),
    /// An error-magnitude gain schedule (SPEC 5.4; from a `schedule.json`, validated).
    Schedule(crate::schedule::GainSchedule),
}

impl ControllerChoice {
    /// Label in reports and `eval.json`: `baseline`, `static`, `tuned_static`, `policy` or
    /// `tuned_schedule`.
    pub fn label(&self) -> &'static str {
        match self {
            ControllerChoice::Baseline => "baseline",
            ControllerChoice::Static(_) => "static",
            ControllerChoice::TunedStatic(_) => "tuned_static",
            ControllerChoice::Policy(_) => "policy",
            ControllerChoice::Schedule(_) => "tuned_schedule",
        }
    }

    /// The controller to drive.
    pub fn build(&self) -> Box<dyn Controller> {
        match self {
            ControllerChoice::Baseline => Box::new(StaticGains::baseline()),
            ControllerChoice::Static(g) | ControllerChoice::TunedStatic(g) => {
                Box::new(StaticGains(*g))
            }
            ControllerChoice::Policy(p) => Box::new(
                crate::policy::PolicyController::new(p.clone())
                    .expect("ControllerChoice::Policy holds a vector checked against the layout"),
            ),
            ControllerChoice::Schedule(s) => Box::new(*s),
        }
    }
}

/// Per-step record of one flight, for plots: entry `k` is after step `k + 1`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// Time after the step, s.
    pub t: Vec<f64>,
    /// Flown x, m.
    pub px: Vec<f64>,
    /// Flown y, m.
    pub py: Vec<f64>,
    /// Reference x at `t`, m.
    pub x_ref: Vec<f64>,
    /// Reference y at `t`, m.
    pub y_ref: Vec<f64>,
    /// Gains used on the step, action order `[Kpx, KpVx, Kpθ, Kpω, Kpy, KpVy]`.
    pub gains: Vec<[f64; 6]>,
}

/// Score of one controller on one trajectory, against the baseline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryScore {
    /// `waypoints`, `circle` or `figure_eight`.
    pub name: String,
    /// Steps flown (horizon `T + 3 s`).
    pub steps: u32,
    /// Controller's `Σ d²·dt`, m²·s.
    pub ise: f64,
    /// Controller's `Σ t·d²·dt`, m²·s².
    pub itse: f64,
    /// Baseline's ISE, m²·s.
    pub baseline_ise: f64,
    /// Baseline's ITSE, m²·s².
    pub baseline_itse: f64,
    /// `100·(ise − baseline_ise)/baseline_ise`, % (negative = better).
    pub ise_change_pct: f64,
    /// `100·(itse − baseline_itse)/baseline_itse`, %.
    pub itse_change_pct: f64,
    /// The controller's flight, when recorded.
    #[serde(skip)]
    pub trace: Option<Trace>,
}

/// Result of [`evaluate`]; serialised, the document `quadgain-eval --json` writes (`eval.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Controller label (`baseline`, `static`, `tuned_static`, `policy`), set by the caller.
    pub controller: String,
    /// One score per evaluation trajectory, in the table order.
    pub trajectories: Vec<TrajectoryScore>,
    /// The controller's safety envelope (SPEC 5.1), when measured ([`evaluate`] leaves it
    /// `None`; [`safety`] fills it). In JSON: `"safety": {"diverged": n, "steps": 80}`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<Safety>,
}

/// The paper's learning criterion: the policy lowers ISE **and** ITSE by at least this much on
/// every evaluation trajectory, % of the baseline.
pub const PAPER_REDUCTION_PCT: f64 = 40.0;

impl EvalReport {
    /// The least improvement over the trajectories: the largest of their ISE and ITSE changes,
    /// % (−57.1 means every ISE and ITSE is at least 57.1 % below the baseline's). NaN with no
    /// trajectory, or if any change is NaN.
    pub fn worst_change_pct(&self) -> f64 {
        if self.trajectories.is_empty() {
            return f64::NAN;
        }
        self.trajectories
            .iter()
            .flat_map(|t| [t.ise_change_pct, t.itse_change_pct])
            .fold(f64::NEG_INFINITY, |w, c| {
                if w.is_nan() || c.is_nan() {
                    f64::NAN
                } else {
                    w.max(c)
                }
            })
    }

    /// Whether the report meets the paper's criterion ([`PAPER_REDUCTION_PCT`] on every
    /// trajectory, ISE and ITSE).
    pub fn meets_paper_criterion(&self) -> bool {
        self.worst_change_pct() <= -PAPER_REDUCTION_PCT
    }
}

/// A controller's safety envelope (SPEC 5.1): on how many of the setpoint steps it diverges.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Safety {
    /// Steps on which `d > 10 m` at some time (or the state went non-finite).
    pub diverged: usize,
    /// Steps flown: 80.
    pub steps: usize,
}

/// Errors of one fixed-horizon flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flight {
    /// Steps flown.
    pub steps: u32,
    /// `Σ d²·dt`, m²·s.
    pub ise: f64,
    /// `Σ t·d²·dt`, m²·s².
    pub itse: f64,
    /// Largest `d` seen after any step, m (NaN if the state went non-finite).
    pub max_distance_m: f64,
}

/// Fly `task` for exactly `steps` steps from its reset, ignoring terminations; optionally
/// record a [`Trace`].
pub fn fly(
    ctrl: &mut dyn Controller,
    params: &QuadParams,
    task: Task,
    steps: u32,
    trace: Option<&mut Trace>,
) -> Flight {
    fly_seeded(ctrl, params, task, steps, 0, trace)
}

/// [`fly`] from a reset with `seed` (the noise and gust draws of a realistic plant; on the
/// ideal plant the seed changes nothing). `fly` is `fly_seeded(.., 0, ..)`.
pub fn fly_seeded(
    ctrl: &mut dyn Controller,
    params: &QuadParams,
    task: Task,
    steps: u32,
    seed: u64,
    mut trace: Option<&mut Trace>,
) -> Flight {
    ctrl.reset();
    let mut env = QuadEnv::new(*params, task);
    let mut obs = env.reset(seed);
    let mut max_d: f64 = 0.0;
    for _ in 0..steps {
        let g = ctrl.gains(&obs);
        obs = env.step_gains(&g).observation;
        let d = env.distance_m();
        // NaN is sticky: `f64::max` would drop it.
        max_d = if d.is_nan() || max_d.is_nan() {
            f64::NAN
        } else {
            max_d.max(d)
        };
        if let Some(tr) = trace.as_deref_mut() {
            tr.t.push(env.time_s());
            tr.px.push(env.state().px);
            tr.py.push(env.state().py);
            tr.x_ref.push(env.reference().x_m);
            tr.y_ref.push(env.reference().y_m);
            tr.gains.push(g.to_array());
        }
    }
    Flight {
        steps,
        ise: env.ise(),
        itse: env.itse(),
        max_distance_m: max_d,
    }
}

fn change_pct(value: f64, baseline: f64) -> f64 {
    100.0 * (value - baseline) / baseline
}

/// SPEC 1.5: fly `ctrl` and the baseline on the three trajectories for `T + 3 s` each.
/// `record` keeps the controller's [`Trace`]. The report's `controller` label is empty.
pub fn evaluate(ctrl: &mut dyn Controller, params: &QuadParams, record: bool) -> EvalReport {
    let trajectories = Task::evaluation_set()
        .into_iter()
        .map(|task| {
            let steps = task.eval_horizon_steps();
            let base = fly(&mut StaticGains::baseline(), params, task, steps, None);
            let mut trace = record.then(Trace::default);
            let own = fly(ctrl, params, task, steps, trace.as_mut());
            TrajectoryScore {
                name: task.name.to_string(),
                steps,
                ise: own.ise,
                itse: own.itse,
                baseline_ise: base.ise,
                baseline_itse: base.itse,
                ise_change_pct: change_pct(own.ise, base.ise),
                itse_change_pct: change_pct(own.itse, base.itse),
                trace,
            }
        })
        .collect();
    EvalReport {
        controller: String::new(),
        trajectories,
        safety: None,
    }
}

/// Step sizes of the safety envelope, m.
pub const SAFETY_DISTANCES_M: [f64; 5] = [0.5, 1.0, 1.5, 2.0, 2.5];
/// Directions of the safety envelope (angles `2πj/16`).
pub const SAFETY_DIRECTIONS: usize = 16;
/// Steps each safety setpoint is flown (5 s, no early end).
pub const SAFETY_STEPS: u32 = 500;
/// A flight diverges if `d` exceeds this at any step, m.
pub const SAFETY_DIVERGENCE_M: f64 = 10.0;

/// The 80 setpoint steps of SPEC 5.1, distance-major: `(distance, angle 2πj/16)`.
pub fn safety_tasks() -> impl Iterator<Item = Task> {
    SAFETY_DISTANCES_M.into_iter().flat_map(|r| {
        (0..SAFETY_DIRECTIONS).map(move |j| {
            let a = 2.0 * PI * j as f64 / SAFETY_DIRECTIONS as f64;
            Task::step_to(r * a.cos(), r * a.sin())
        })
    })
}

/// Total number of safety-envelope steps (80).
pub fn safety_task_count() -> usize {
    SAFETY_DISTANCES_M.len() * SAFETY_DIRECTIONS
}

/// Whether `ctrl` diverges on the setpoint step `task` within [`SAFETY_STEPS`]: `d > 10 m`
/// after some step, or a non-finite distance. Stops flying at the first such step (the rest
/// of the flight cannot undo a divergence).
pub fn diverges_on(ctrl: &mut dyn Controller, params: &QuadParams, task: Task) -> bool {
    diverges_on_seeded(ctrl, params, task, 0, SAFETY_STEPS)
}

/// Whether `ctrl` diverges (`d > 10 m` or a non-finite distance) within `steps` steps of
/// `task` flown from a reset with `seed`; stops at the first such step. [`diverges_on`] is
/// `diverges_on_seeded(.., 0, SAFETY_STEPS)`.
pub fn diverges_on_seeded(
    ctrl: &mut dyn Controller,
    params: &QuadParams,
    task: Task,
    seed: u64,
    steps: u32,
) -> bool {
    exceeds_distance(ctrl, params, task, seed, steps, SAFETY_DIVERGENCE_M)
}

/// Whether `d > limit_m` (or a non-finite distance) after some step of the flight of
/// [`diverges_on_seeded`]; it is this with `limit_m = 10 m`. Stops at the first such step.
pub fn exceeds_distance(
    ctrl: &mut dyn Controller,
    params: &QuadParams,
    task: Task,
    seed: u64,
    steps: u32,
    limit_m: f64,
) -> bool {
    ise_within(ctrl, params, task, seed, steps, limit_m).is_none()
}

/// The ISE (m²·s) of `steps` steps of `task` flown from reset `seed`, or `None` as soon as
/// `d > limit_m` (or a non-finite distance) after some step.
pub fn ise_within(
    ctrl: &mut dyn Controller,
    params: &QuadParams,
    task: Task,
    seed: u64,
    steps: u32,
    limit_m: f64,
) -> Option<f64> {
    ctrl.reset();
    let mut env = QuadEnv::new(*params, task);
    let mut obs = env.reset(seed);
    for _ in 0..steps {
        let g = ctrl.gains(&obs);
        obs = env.step_gains(&g).observation;
        let d = env.distance_m();
        if d.is_nan() || d > limit_m {
            return None;
        }
    }
    Some(env.ise())
}

/// SPEC 5.1: on how many of the 80 setpoint steps `ctrl` diverges (`d > 10 m` at any step
/// of the 5 s, or a non-finite state).
pub fn safety_divergences(ctrl: &mut dyn Controller, params: &QuadParams) -> usize {
    safety_tasks()
        .filter(|&task| diverges_on(ctrl, params, task))
        .count()
}

/// [`safety_divergences`] with the number of steps flown, as reports carry it.
pub fn safety(ctrl: &mut dyn Controller, params: &QuadParams) -> Safety {
    Safety {
        diverged: safety_divergences(ctrl, params),
        steps: safety_task_count(),
    }
}

/// Whether `ctrl` diverges on none of the 80 steps; tries the largest steps first and stops
/// at the first divergence (a quick test for searches that disqualify unsafe candidates).
pub fn is_safe(ctrl: &mut dyn Controller, params: &QuadParams) -> bool {
    let tasks: Vec<Task> = safety_tasks().collect();
    !tasks
        .into_iter()
        .rev()
        .any(|task| diverges_on(ctrl, params, task))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report_with(changes: &[(f64, f64)]) -> EvalReport {
        EvalReport {
            controller: "policy".into(),
            trajectories: changes
                .iter()
                .map(|&(ise, itse)| TrajectoryScore {
                    name: "t".into(),
                    steps: 1,
                    ise: 1.0,
                    itse: 1.0,
                    baseline_ise: 1.0,
                    baseline_itse: 1.0,
                    ise_change_pct: ise,
                    itse_change_pct: itse,
                    trace: None,
                })
                .collect(),
            safety: None,
        }
    }

    #[test]
    fn the_paper_criterion_judges_the_worst_ise_or_itse_change() {
        // Seed 1 of the paper run: waypoints −39.1 / −40.1 % misses, the rest pass.
        let seed1 = report_with(&[(-39.1, -40.1), (-43.7, -43.6), (-53.0, -52.8)]);
        assert_eq!(seed1.worst_change_pct(), -39.1);
        assert!(!seed1.meets_paper_criterion());
        // The ITSE alone can fail it, and exactly −40 % passes.
        let itse = report_with(&[(-57.1, -39.9), (-59.6, -61.5)]);
        assert_eq!(itse.worst_change_pct(), -39.9);
        assert!(!itse.meets_paper_criterion());
        assert!(report_with(&[(-40.0, -40.0), (-66.8, -68.3)]).meets_paper_criterion());
        // Nothing to judge, or a NaN, never passes.
        assert!(report_with(&[]).worst_change_pct().is_nan());
        assert!(!report_with(&[]).meets_paper_criterion());
        assert!(!report_with(&[(-50.0, f64::NAN), (-60.0, -60.0)]).meets_paper_criterion());
        assert!(!report_with(&[(f64::NAN, -50.0)]).meets_paper_criterion());
    }

    #[test]
    fn baseline_against_itself_changes_nothing() {
        let r = evaluate(&mut StaticGains::baseline(), &QuadParams::default(), false);
        let names: Vec<_> = r.trajectories.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(names, ["waypoints", "circle", "figure_eight"]);
        for t in &r.trajectories {
            assert_eq!((t.ise, t.itse), (t.baseline_ise, t.baseline_itse));
            assert_eq!((t.ise_change_pct, t.itse_change_pct), (0.0, 0.0));
            assert!(t.trace.is_none());
        }
    }

    #[test]
    fn trace_has_one_entry_per_step() {
        let mut c = StaticGains(Gains::from_action(&[0.2; 6]));
        let r = evaluate(&mut c, &QuadParams::default(), true);
        for t in &r.trajectories {
            let tr = t.trace.as_ref().expect("record = true keeps the trace");
            assert_eq!(tr.t.len(), t.steps as usize);
            assert_eq!(tr.gains.len(), t.steps as usize);
            assert_eq!(tr.gains[0], c.0.to_array());
            assert_eq!(*tr.t.last().unwrap(), t.steps as f64 * 0.01);
        }
    }

    #[test]
    fn safety_envelope_of_spec_5_1() {
        let p = QuadParams::default();
        assert_eq!(safety_divergences(&mut StaticGains::baseline(), &p), 0);
        let corner = Gains::try_new(
            [2.0, -0.5, 10.0, 10.0, 3.0, 15.0],
            &quadgain_mdp::GainRanges::SPEC,
        )
        .expect("the corner is inside the SPEC ranges (inclusive)");
        assert_eq!(safety_divergences(&mut StaticGains(corner), &p), 12);
        assert_eq!(
            safety(&mut StaticGains(corner), &p),
            Safety {
                diverged: 12,
                steps: 80
            }
        );
        assert!(is_safe(&mut StaticGains::baseline(), &p));
        assert!(!is_safe(&mut StaticGains(corner), &p));
    }

    #[test]
    fn early_stop_agrees_with_the_full_flight() {
        // For every step of the envelope, stopping at the first d > 10 m gives the verdict of
        // the full 500-step flight's largest distance.
        let p = QuadParams::default();
        let corner = Gains::from_array([2.0, -0.5, 10.0, 10.0, 3.0, 15.0]);
        for task in safety_tasks() {
            let full = fly(&mut StaticGains(corner), &p, task, SAFETY_STEPS, None);
            let diverged = full.max_distance_m.is_nan() || full.max_distance_m > 10.0;
            assert_eq!(diverges_on(&mut StaticGains(corner), &p, task), diverged);
        }
    }

    #[test]
    fn safety_is_serialised_as_an_object() {
        let mut r = evaluate(&mut StaticGains::baseline(), &QuadParams::default(), false);
        let plain = serde_json::to_value(&r).unwrap();
        assert!(
            plain.get("safety").is_none(),
            "unmeasured safety is left out"
        );
        r.safety = Some(Safety {
            diverged: 3,
            steps: 80,
        });
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["safety"], serde_json::json!({"diverged": 3, "steps": 80}));
        let back: EvalReport = serde_json::from_value(v).unwrap();
        assert_eq!(back.safety, r.safety);
    }

    #[test]
    fn non_finite_flight_counts_as_divergence() {
        let nan = Gains {
            kpw: f64::NAN,
            ..Gains::baseline()
        };
        let f = fly(
            &mut StaticGains(nan),
            &QuadParams::default(),
            Task::step_to(1.0, 0.0),
            50,
            None,
        );
        assert!(f.max_distance_m.is_nan());
        assert_eq!(
            safety_divergences(&mut StaticGains(nan), &QuadParams::default()),
            80
        );
    }

    #[test]
    fn safety_grid_is_80_steps() {
        let tasks: Vec<Task> = safety_tasks().collect();
        assert_eq!(tasks.len(), 80);
        assert_eq!(safety_task_count(), 80);
        assert_eq!(tasks[0].goal(), (0.5, 0.0));
        let (x, y) = tasks[79].goal(); // 2.5 m at angle 2π·15/16
        assert!(
            (x - 2.5 * (PI / 8.0).cos()).abs() < 1e-12
                && (y + 2.5 * (PI / 8.0).sin()).abs() < 1e-12
        );
    }
}
