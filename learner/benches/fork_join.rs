//! The update's fork/join pattern (per minibatch: two 40 µs halves, 10 µs serial, two 5 µs
//! halves, 2 µs serial; 960 minibatches = one update of the paper's shape) on
//! [`TwoCore`] and on `rayon::join`, alone and beside two busy threads at `SCHED_IDLE` (what
//! the live evaluator's scorer is). Prints the median time of one update in each case and the
//! ratio beside/alone: rayon's idle workers yield, and a yield hands the core to the idle
//! thread until the next tick; `TwoCore` spins without yielding, then blocks.
//!
//! `cargo bench --workspace --bench fork_join [-- REPS]` (default 7 alternated reps).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use quadgain_learner::two_core::TwoCore;

/// Busy work for `us` microseconds.
fn work(us: u64) {
    let t = Instant::now();
    while t.elapsed() < Duration::from_micros(us) {
        std::hint::spin_loop();
    }
}

fn update(join: &mut dyn FnMut(u64)) {
    for _ in 0..960 {
        join(40);
        work(10);
        join(5);
        work(2);
    }
}

/// Median ms of one update for TwoCore and rayon, alternated `reps` times.
fn measure(reps: usize, tc: &mut TwoCore) -> (f64, f64) {
    let (mut two, mut ray) = (Vec::new(), Vec::new());
    for _ in 0..reps {
        let t = Instant::now();
        update(&mut |us| {
            tc.join(|| work(us), || work(us));
        });
        two.push(t.elapsed().as_secs_f64() * 1e3);
        std::thread::sleep(Duration::from_millis(5));
        let t = Instant::now();
        // As the learner did: the whole update on a pool thread, rayon::join per fork.
        rayon::scope(|_| {
            update(&mut |us| {
                rayon::join(|| work(us), || work(us));
            })
        });
        ray.push(t.elapsed().as_secs_f64() * 1e3);
        std::thread::sleep(Duration::from_millis(5));
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    (median(two), median(ray))
}

/// Two threads that lower themselves to SCHED_IDLE and spin until `stop`.
fn idle_spinners(stop: &Arc<AtomicBool>) -> Vec<std::thread::JoinHandle<()>> {
    (0..2)
        .map(|_| {
            let stop = Arc::clone(stop);
            std::thread::spawn(move || {
                let param = libc::sched_param { sched_priority: 0 };
                // SAFETY: sched_setscheduler on the calling thread with a valid policy.
                let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
                assert_eq!(rc, 0, "SCHED_IDLE: {}", std::io::Error::last_os_error());
                while !stop.load(Ordering::Relaxed) {
                    std::hint::spin_loop();
                }
            })
        })
        .collect()
}

fn main() {
    let reps: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(7);
    let mut tc = TwoCore::default();
    let serial = 960.0 * (2.0 * 40.0 + 10.0 + 2.0 * 5.0 + 2.0) / 1e3;
    let ideal = 960.0 * (40.0 + 10.0 + 5.0 + 2.0) / 1e3;
    let (two_alone, ray_alone) = measure(reps, &mut tc);
    let stop = Arc::new(AtomicBool::new(false));
    let spinners = idle_spinners(&stop);
    std::thread::sleep(Duration::from_millis(50));
    let (two_idle, ray_idle) = measure(reps, &mut tc);
    stop.store(true, Ordering::Relaxed);
    for s in spinners {
        s.join().expect("a spinner thread does not panic");
    }
    println!(
        "fork/join of one update ({reps} reps, medians; serial {serial:.1} ms, ideal on 2 cores \
         {ideal:.1} ms):\n  TwoCore: alone {two_alone:.1} ms, beside 2 SCHED_IDLE spinners \
         {two_idle:.1} ms ({:.2}×)\n  rayon:   alone {ray_alone:.1} ms, beside 2 SCHED_IDLE \
         spinners {ray_idle:.1} ms ({:.2}×)",
        two_idle / two_alone,
        ray_idle / ray_alone
    );
}
