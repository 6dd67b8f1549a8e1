//! Two-core fork/join for the PPO update: one persistent helper thread that spins briefly, then blocks.
//!
//! Why not `rayon::join`: rayon's idle workers spin with `thread::yield_now()` before they
//! sleep. A yield hands the core to any runnable thread, however low its priority — the live
//! evaluator's `SCHED_IDLE` scorer included — and a thread that yielded is still runnable, so
//! the scheduler gives the core back only at its next tick (wake-up preemption never fires for
//! a thread that did not sleep). Every fork/join of the update could lose up to a tick that
//! way (measured: docs/performance.md). Here both sides wait by spinning with
//! [`std::hint::spin_loop`] (the core stays ours, nothing is yielded) for at most
//! [`SPIN`], then block in the kernel (`thread::park`, a futex): a blocked thread that is
//! woken preempts a `SCHED_IDLE` one at once. No busy polling beyond the short spin, and
//! nothing is allocated per fork.
//!
//! As in rayon, the forking thread never waits for a job the helper has not claimed: when
//! its own half is done it takes the other half back and runs it itself. So a helper that is
//! not running (the machine's other core busy with another process) costs nothing but the
//! serial time, instead of a spin and a wake-up per fork. And neither side spins for a
//! partner that last ran on its own CPU (`sched_getcpu`): the two cannot run at once there, so
//! it blocks at once and hands the core over.

use std::cell::UnsafeCell;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::thread::{self, JoinHandle, Thread};
use std::time::{Duration, Instant};

/// How long a side spins for the other before it blocks: longer than the serial gaps between
/// two forks of a minibatch (gradient norm, gather: ~10–20 µs) and the imbalance of the two
/// halves, far shorter than anything else the learner waits for.
pub const SPIN: Duration = Duration::from_micros(50); // polling-ok: bounds the spin before a park (docs/performance.md)

/// No job posted (the forking thread may write the job cells).
const IDLE: u32 = 0;
/// A job is posted and not claimed.
const READY: u32 = 1;
/// The helper claimed the job and runs it.
const TAKEN: u32 = 2;
/// The helper finished the job (its result is stored).
const DONE: u32 = 3;
/// The helper is to end.
const EXIT: u32 = 4;

/// A type-erased pointer to a [`StackJob`] on the forking thread's stack and its runner.
#[derive(Clone, Copy)]
struct JobRef {
    data: *const (),
    run: unsafe fn(*const ()),
}

/// What the forking thread and the helper share. `job` and `waiter` are written only by the
/// forking thread while `state` is `IDLE`, and read by the helper only after it claimed the
/// job (`READY` → `TAKEN`; release/acquire on `state` orders them).
struct Shared {
    state: AtomicU32,
    /// CPU the forking thread posted the last job from, the helper's when it claimed it
    /// ([`current_cpu`]; a hint for whether spinning can pay, nothing depends on it).
    owner_cpu: AtomicU32,
    helper_cpu: AtomicU32,
    job: UnsafeCell<Option<JobRef>>,
    waiter: UnsafeCell<Option<Thread>>,
}

// SAFETY: the cells are accessed by one thread at a time, handed over through `state` (see
// above); the job pointer is valid until the helper stores `DONE` (the forking thread waits
// for it before the job leaves its stack).
unsafe impl Sync for Shared {}
// SAFETY: as above.
unsafe impl Send for Shared {}

/// The second closure of a fork, kept on the forking thread's stack, and its result.
struct StackJob<F, R> {
    f: UnsafeCell<Option<F>>,
    result: UnsafeCell<Option<thread::Result<R>>>,
}

impl<F: FnOnce() -> R, R> StackJob<F, R> {
    /// # Safety
    /// `p` points to a live `StackJob<F, R>` whose closure has not run, and no other thread
    /// touches it until this returns.
    unsafe fn run(p: *const ()) {
        // SAFETY: the caller's contract.
        let job = unsafe { &*(p as *const Self) };
        // SAFETY: the helper is the only one accessing the job while it runs.
        let f = unsafe { (*job.f.get()).take() };
        let r = catch_unwind(AssertUnwindSafe(|| (f.expect("a fork's job runs once"))()));
        // SAFETY: as above.
        unsafe { *job.result.get() = Some(r) };
    }
}

/// The CPU the calling thread runs on (`u32::MAX` if unknown).
fn current_cpu() -> u32 {
    // SAFETY: sched_getcpu takes no arguments and only reads the thread's CPU (vDSO).
    let cpu = unsafe { libc::sched_getcpu() };
    u32::try_from(cpu).unwrap_or(u32::MAX)
}

/// Whether to spin for a partner that last ran on `partner_cpu`: not if that is this CPU.
fn worth_spinning(partner_cpu: &AtomicU32) -> bool {
    let here = current_cpu();
    here == u32::MAX || here != partner_cpu.load(Ordering::Relaxed)
}

/// Spin for up to [`SPIN`] (none unless `spin`) until `done()`, then block
/// (`thread::park`) until it is; whoever makes it true unparks this thread afterwards.
#[inline]
fn wait(done: impl Fn() -> bool, spin: bool) {
    if done() {
        return;
    }
    let start = Instant::now();
    let mut spins = 0u32;
    while !done() {
        spins = spins.wrapping_add(1);
        if !spin || (spins.is_multiple_of(64) && start.elapsed() >= SPIN) {
            // Spurious returns and stale unpark tokens are harmless: the condition decides.
            while !done() {
                thread::park();
            }
            return;
        }
        std::hint::spin_loop(); // polling-ok: at most SPIN (50 µs) before it parks; measured in docs/performance.md
    }
}

fn helper_loop(shared: &Shared) {
    loop {
        wait(
            || matches!(shared.state.load(Ordering::Acquire), READY | EXIT),
            worth_spinning(&shared.owner_cpu),
        );
        if shared.state.load(Ordering::Acquire) == EXIT {
            return;
        }
        // Claim the job; the forking thread may have taken it back meanwhile.
        if shared
            .state
            .compare_exchange(READY, TAKEN, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
        {
            continue;
        }
        shared.helper_cpu.store(current_cpu(), Ordering::Relaxed);
        // SAFETY: the job was claimed (acquire on READY): the forking thread wrote both cells
        // before READY and touches neither until DONE.
        let (job, waiter) = unsafe {
            (
                (*shared.job.get()).expect("a job is posted before READY"),
                (*shared.waiter.get())
                    .clone()
                    .expect("the waiter is posted before READY"),
            )
        };
        // SAFETY: `job` points to the forking thread's live StackJob (it waits for DONE).
        unsafe { (job.run)(job.data) };
        // After this store the job may be gone: only the cloned waiter is used below.
        shared.state.store(DONE, Ordering::Release);
        waiter.unpark();
    }
}

struct Helper {
    shared: Arc<Shared>,
    thread: Thread,
    handle: Option<JoinHandle<()>>,
}

/// A fork/join over two cores: [`TwoCore::join`] runs one closure on the calling thread and
/// the other on a persistent helper thread, started at the first join. Cloning gives a new,
/// not yet started helper (each owner has its own).
#[derive(Default)]
pub struct TwoCore {
    helper: Option<Helper>,
    /// The helper could not be started: joins run both closures on the calling thread.
    serial: bool,
}

impl Clone for TwoCore {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl std::fmt::Debug for TwoCore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TwoCore")
            .field("started", &self.helper.is_some())
            .field("serial", &self.serial)
            .finish()
    }
}

impl TwoCore {
    fn start(&mut self) -> Option<&Helper> {
        if self.helper.is_none() && !self.serial {
            let shared = Arc::new(Shared {
                state: AtomicU32::new(IDLE),
                owner_cpu: AtomicU32::new(u32::MAX),
                helper_cpu: AtomicU32::new(u32::MAX),
                job: UnsafeCell::new(None),
                waiter: UnsafeCell::new(None),
            });
            let s = Arc::clone(&shared);
            match thread::Builder::new()
                .name("ppo-update-2".into())
                .spawn(move || helper_loop(&s))
            {
                Ok(handle) => {
                    self.helper = Some(Helper {
                        shared,
                        thread: handle.thread().clone(),
                        handle: Some(handle),
                    });
                }
                Err(e) => {
                    tracing::warn!("cannot start the update's second thread ({e}); one core");
                    self.serial = true;
                }
            }
        }
        self.helper.as_ref()
    }

    /// `(a(), b())`, with `a` on this thread and `b` on the helper at the same time — or
    /// after `a` on this thread, if the helper has not claimed it by then. A panic in either
    /// is re-raised here once both have finished.
    pub fn join<A, B, RA, RB>(&mut self, a: A, b: B) -> (RA, RB)
    where
        A: FnOnce() -> RA,
        B: FnOnce() -> RB + Send,
        RB: Send,
    {
        let Some(h) = self.start() else {
            return (a(), b());
        };
        let job = StackJob {
            f: UnsafeCell::new(Some(b)),
            result: UnsafeCell::new(None),
        };
        let shared = &*h.shared;
        // SAFETY: the state is IDLE (joins are sequential: `&mut self`), so the helper does
        // not read the cells now.
        unsafe {
            *shared.job.get() = Some(JobRef {
                data: &job as *const StackJob<B, RB> as *const (),
                run: StackJob::<B, RB>::run,
            });
            *shared.waiter.get() = Some(thread::current());
        }
        shared.owner_cpu.store(current_cpu(), Ordering::Relaxed);
        shared.state.store(READY, Ordering::Release);
        h.thread.unpark();
        let ra = catch_unwind(AssertUnwindSafe(a));
        if shared
            .state
            .compare_exchange(READY, IDLE, Ordering::Relaxed, Ordering::Relaxed)
            .is_ok()
        {
            // Not claimed: run it here (the helper does not touch the job any more).
            // SAFETY: `job` is live and its closure has not run.
            unsafe { StackJob::<B, RB>::run(&job as *const StackJob<B, RB> as *const ()) };
        } else {
            // Claimed: `job` must outlive the helper's use of it, whatever `a` did.
            wait(
                || shared.state.load(Ordering::Acquire) == DONE,
                worth_spinning(&shared.helper_cpu),
            );
            shared.state.store(IDLE, Ordering::Relaxed);
        }
        // SAFETY: the job ran, here or on the helper (DONE seen with acquire), and nothing
        // else touches it now.
        let rb = unsafe { (*job.result.get()).take() }.expect("the helper stores a result");
        match (ra, rb) {
            (Ok(ra), Ok(rb)) => (ra, rb),
            (Err(p), _) | (_, Err(p)) => resume_unwind(p),
        }
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        self.shared.state.store(EXIT, Ordering::Release);
        self.thread.unpark();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joins_run_both_sides_and_return_both_results() {
        use std::sync::atomic::AtomicBool;
        let mut tc = TwoCore::default();
        let mut left = vec![0u64; 1000];
        let mut right = vec![0u64; 1000];
        let mut on_helper = 0;
        for round in 0..2000u64 {
            // Every 100th round `a` waits (up to 5 s) for `b` to start, so `b` must have been
            // claimed by the helper; the other rounds may run `b` either place.
            let started = AtomicBool::new(false);
            let (_, b_thread) = tc.join(
                || {
                    left.iter_mut().for_each(|x| *x += round);
                    let t0 = Instant::now();
                    while round % 100 == 0
                        && !started.load(Ordering::Acquire)
                        && t0.elapsed() < Duration::from_secs(5)
                    {
                        std::hint::spin_loop(); // polling-ok: bounded start-up handshake of the second core (5 s cap), measured in docs/performance.md
                    }
                },
                || {
                    started.store(true, Ordering::Release);
                    right.iter_mut().for_each(|x| *x += 2 * round);
                    thread::current().id()
                },
            );
            if b_thread != thread::current().id() {
                on_helper += 1;
            }
            if round % 500 == 0 {
                // Long enough for the helper to block: the wake-up path.
                thread::sleep(SPIN * 4);
            }
        }
        // Σ round for round < 2000 = 1 999 000.
        assert!(left.iter().all(|&x| x == 1_999_000));
        assert!(right.iter().all(|&x| x == 3_998_000));
        assert!(
            on_helper >= 20,
            "{on_helper} of 2000 jobs ran on the helper"
        );
    }

    #[test]
    fn a_panic_on_either_side_reaches_the_caller_and_the_helper_survives() {
        let mut tc = TwoCore::default();
        let r = catch_unwind(AssertUnwindSafe(|| {
            tc.join(|| 1, || panic!("on the helper"))
        }));
        assert!(r.is_err());
        let r = catch_unwind(AssertUnwindSafe(|| {
            tc.join(|| panic!("here"), || thread::sleep(SPIN * 4))
        }));
        assert!(r.is_err());
        assert_eq!(tc.join(|| 2, || 3), (2, 3));
    }

    #[test]
    fn a_clone_has_its_own_helper() {
        let mut a = TwoCore::default();
        let _ = a.join(|| (), || ());
        let mut b = a.clone();
        assert_eq!(b.join(|| 5, || 6), (5, 6));
        assert_eq!(a.join(|| 7, || 8), (7, 8));
    }
}
