//! Proves with a counting global allocator that the PPO update and rollout collection do not
//! allocate per minibatch / per step.
//!
//! On a CPU with AVX2 and FMA the update's products run on `quadgain_protocol::gemm`'s kernel,
//! which allocates nothing: the update then makes no allocation at all. Elsewhere they go to
//! matrixmultiply, which allocates one SIMD-aligned packing buffer per call and frees it before
//! returning; those requests are recognisable by their alignment (≥ 32 bytes: AVX/AVX-512
//! kernels), must number exactly one per `gemm` call and all be freed. Every other allocation
//! (Vec, Box, String: alignment ≤ 16) must be absent either way.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use quadgain_learner::{Ppo, PpoConfig, RolloutBuffer};
use quadgain_study::inproc::InprocTrainer;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static PLAIN: AtomicUsize = AtomicUsize::new(0);
static ALIGNED: AtomicUsize = AtomicUsize::new(0);
static ALIGNED_FREED: AtomicUsize = AtomicUsize::new(0);

const SIMD_ALIGN: usize = 32;

fn counting() -> bool {
    COUNTING.try_with(Cell::get).unwrap_or(false)
}

fn note_alloc(layout: Layout) {
    if counting() {
        if layout.align() >= SIMD_ALIGN {
            ALIGNED.fetch_add(1, Ordering::Relaxed);
        } else {
            PLAIN.fetch_add(1, Ordering::Relaxed);
        }
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_alloc(layout);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_alloc(layout);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if counting() && layout.align() >= SIMD_ALIGN {
            ALIGNED_FREED.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_alloc(layout);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

struct Counts {
    plain: usize,
    aligned: usize,
    aligned_freed: usize,
}

fn measure(f: impl FnOnce()) -> Counts {
    PLAIN.store(0, Ordering::Relaxed);
    ALIGNED.store(0, Ordering::Relaxed);
    ALIGNED_FREED.store(0, Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    Counts {
        plain: PLAIN.load(Ordering::Relaxed),
        aligned: ALIGNED.load(Ordering::Relaxed),
        aligned_freed: ALIGNED_FREED.load(Ordering::Relaxed),
    }
}

fn synthetic_rollout(ppo: &Ppo, rng: &mut ChaCha8Rng) -> RolloutBuffer {
    quadgain_learner::synthetic::synthetic_rollout(ppo, rng, 100, |_, rng| {
        rng.sample(StandardNormal)
    })
}

/// matrix products per minibatch (matrixmultiply calls where it runs them): forward policy 3 (all layers), value 2 (the one-row
/// head is a dot product); backward policy 5 (∂W3, ∂h2, ∂W2, ∂h1, ∂W1), value 3 (∂W2, ∂h1, ∂W1).
const GEMMS_PER_MINIBATCH: usize = 3 + 2 + 5 + 3;

#[test]
fn update_and_rollout_do_not_allocate() {
    // The counter itself works: one Vec is one ordinary allocation.
    let c = measure(|| {
        std::hint::black_box(vec![1u8; 10]);
    });
    assert_eq!((c.plain, c.aligned), (1, 0), "allocation counter is broken");

    let config = PpoConfig::default();
    let minibatches = config.n_epochs * config.rollout_size().div_ceil(config.batch_size);
    let mut ppo = Ppo::new(config.clone()).expect("SPEC defaults are valid");
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let buffer = synthetic_rollout(&ppo, &mut rng);
    // Warm-up: thread-locals and lazily initialised state (CPU feature detection).
    ppo.update(&buffer);

    let c = measure(|| {
        ppo.update(&buffer);
    });
    assert_eq!(
        c.plain, 0,
        "the PPO update made {} ordinary allocations ({minibatches} minibatches)",
        c.plain
    );
    let packing = if quadgain_protocol::gemm::fma_kernel_available() {
        0
    } else {
        GEMMS_PER_MINIBATCH * minibatches
    };
    assert_eq!(
        c.aligned, packing,
        "aligned allocations: none with quadgain's kernel, else matrixmultiply's one packing \
         buffer per gemm"
    );
    assert_eq!(
        c.aligned_freed, c.aligned,
        "packing buffers must all be freed"
    );
    println!(
        "update: {} minibatches, 0 ordinary allocations, {} transient packing buffers",
        minibatches, c.aligned
    );

    // Rollout collection: single-observation inference and VecEnv stepping, no gemm at all.
    let mut trainer = InprocTrainer::new(PpoConfig {
        n_steps: 512,
        ..config
    })
    .expect("valid config");
    trainer.collect_rollout();
    let c = measure(|| trainer.collect_rollout());
    assert_eq!(
        (c.plain, c.aligned),
        (0, 0),
        "collecting a rollout allocated ({} ordinary, {} aligned)",
        c.plain,
        c.aligned
    );
}
