//! Stepping allocates nothing: a counting global allocator watches `QuadEnv::step`,
//! `QuadEnv::step_gains` and `VecEnv::step` (with auto-resets) on this thread, on the ideal
//! plant, the `real` one and one with every plant option on.
//!
//! Its own test binary, so the counting allocator affects no other test.

use quadgain_mdp::{Gains, QuadEnv, QuadParams, Task, VecEnv, VecStep};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    // Const-initialised, no destructor: touching it never allocates.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

struct Counting;

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}

fn note() {
    // `try_with`: during thread teardown the slots may be gone; then nothing is counted.
    let _ = COUNTING.try_with(|on| {
        if on.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> u64 {
    COUNT.with(|c| c.set(0));
    COUNTING.with(|on| on.set(true));
    f();
    COUNTING.with(|on| on.set(false));
    COUNT.with(|c| c.get())
}

#[test]
fn the_counter_sees_allocations() {
    let n = allocations(|| {
        let v: Vec<u8> = Vec::with_capacity(std::hint::black_box(16));
        std::hint::black_box(v);
    });
    assert_eq!(n, 1);
}

/// Every plant option on: lag, thrust limit, noise (the `real` preset) plus mass/inertia
/// factors, a payload change and gusty wind.
fn everything_on() -> QuadParams {
    let mut p = QuadParams::REAL;
    p.plant.mass_factor = 1.1;
    p.plant.inertia_factor = 0.9;
    p.plant.payload.at_s = 0.5;
    p.plant.payload.mass_factor = 1.1;
    p.plant.wind.mean_x_m_s = 1.0;
    p.plant.wind.gust_sigma_m_s = 0.5;
    p
}

#[test]
fn quad_env_step_allocates_nothing() {
    quad_env_steps_allocate_nothing(QuadParams::default());
}

#[test]
fn quad_env_step_on_the_real_plant_allocates_nothing() {
    quad_env_steps_allocate_nothing(QuadParams::REAL);
    quad_env_steps_allocate_nothing(everything_on());
}

fn quad_env_steps_allocate_nothing(params: QuadParams) {
    let mut env = QuadEnv::new(params, Task::training());
    let mut episodes = 0;
    let n = allocations(|| {
        for k in 0..20_000u32 {
            let a = [((k % 7) as f64 - 3.0) / 2.0; 6];
            let r = if k % 2 == 0 {
                env.step(&a)
            } else {
                env.step_gains(&Gains::from_action(&a))
            };
            if r.terminated {
                env.reset(u64::from(k));
                episodes += 1;
            }
        }
    });
    assert_eq!(n, 0, "allocations during 20 000 QuadEnv steps");
    assert!(
        episodes > 10,
        "the loop should cross many resets, saw {episodes}"
    );
}

#[test]
fn vec_env_step_allocates_nothing_across_auto_resets() {
    vec_env_steps_allocate_nothing(QuadParams::default());
}

#[test]
fn vec_env_step_on_the_real_plant_allocates_nothing() {
    vec_env_steps_allocate_nothing(everything_on());
}

fn vec_env_steps_allocate_nothing(params: QuadParams) {
    let k = 16;
    let mut venv = VecEnv::new(k, params, Task::training());
    let mut out = VecStep::new(k);
    let mut actions = vec![0.0; k * 6];
    let mut obs = vec![0.0; k * 6];
    let mut finished = 0u32;
    let n = allocations(|| {
        venv.reset(3, &mut obs);
        for step in 0..2_000usize {
            for (i, a) in actions.iter_mut().enumerate() {
                // Unclipped values, different per env, so episodes end at different times.
                *a = ((i * 31 + step) % 9) as f64 / 2.0 - 2.0;
            }
            venv.step(&actions, &mut out);
            finished += out.terminated.iter().filter(|&&t| t).count() as u32;
        }
    });
    assert_eq!(n, 0, "allocations during 2 000 VecEnv steps of 16 envs");
    assert!(
        finished > 20,
        "auto-resets must be exercised, saw {finished}"
    );
}
