//! The update's matrix products as the kernel benchmarks see them (`floors`, `kernel_crates`):
//! their shapes and orientations, the views they are read through, and a timer.

use std::time::{Duration, Instant};

use nalgebra::{DMatrix, Dyn, MatrixView};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Hidden width of both networks.
pub const H: usize = 64;
/// Observation width (the first layer's input).
pub const IN: usize = 6;

/// A strided `f32` view (a column-major matrix or the transpose of one).
pub type View<'a> = MatrixView<'a, f32, Dyn, Dyn, Dyn, Dyn>;

/// `rows × cols` column-major data, or its transpose when `t`.
pub fn view(data: &[f32], rows: usize, cols: usize, t: bool) -> View<'_> {
    if t {
        MatrixView::from_slice_with_strides_generic(data, Dyn(rows), Dyn(cols), Dyn(cols), Dyn(1))
    } else {
        MatrixView::from_slice_with_strides_generic(data, Dyn(rows), Dyn(cols), Dyn(1), Dyn(rows))
    }
}

/// `len` values uniform in [−1, 1) from `rng`.
pub fn random(rng: &mut ChaCha8Rng, len: usize) -> Vec<f32> {
    (0..len).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// Operands for timing `p`: A and B as [`random`] draws them from seed 4, C all 0.5.
pub fn operands(p: &Product) -> (Vec<f32>, Vec<f32>, DMatrix<f32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let a = random(&mut rng, p.m * p.k);
    let b = random(&mut rng, p.k * p.n);
    (a, b, DMatrix::from_element(p.m, p.n, 0.5))
}

/// Calls of `p` per timed batch: about 2²² multiply-adds.
pub fn reps(p: &Product) -> u32 {
    ((1 << 22) / (p.m * p.k * p.n).max(1) + 1) as u32
}

/// The `--batch N` argument (default: the paper's minibatch of 64).
pub fn batch_arg() -> usize {
    std::env::args()
        .skip_while(|a| a != "--batch")
        .nth(1)
        .map(|a| {
            a.parse()
                .expect("--batch takes a minibatch size (2..=6144)")
        })
        .unwrap_or(64)
}

/// Seconds per call of `f` over at least `min` (after one call to warm up); `f` returns how
/// many calls it made.
pub fn time_of(mut f: impl FnMut() -> u32, min: Duration) -> f64 {
    f();
    let t0 = Instant::now();
    let mut calls = 0u32;
    while t0.elapsed() < min {
        calls += f();
    }
    t0.elapsed().as_secs_f64() / f64::from(calls)
}

/// One product of the update, `C(m×n) ← A(m×k)·B(k×n) + β·C`, with A or B read transposed.
pub struct Product {
    /// What the update computes with it.
    pub what: &'static str,
    pub m: usize,
    pub k: usize,
    pub n: usize,
    /// A is read transposed (a strided view of `Aᵀ` stored column-major).
    pub a_t: bool,
    /// B likewise.
    pub b_t: bool,
    /// 0 or 1.
    pub beta: f32,
    /// One of the policy head's products: the value network's one-row head does these as
    /// loops, not products.
    pub policy_head: bool,
}

impl Product {
    /// Multiply-add FLOPs, `2·m·k·n`.
    pub fn flops(&self) -> f64 {
        (2 * self.m * self.k * self.n) as f64
    }
}

/// The policy network's products for a minibatch of `n` (the value network's are the same
/// without the three `policy_head` ones), in the order a minibatch step makes them.
pub fn products(n: usize) -> [Product; 8] {
    let p = |what, m, k, nn, a_t, b_t, beta, policy_head| Product {
        what,
        m,
        k,
        n: nn,
        a_t,
        b_t,
        beta,
        policy_head,
    };
    [
        p("layer 1: W1·X + b1", H, IN, n, false, false, 1.0, false),
        p("layer 2: W2·H1 + b2", H, H, n, false, false, 1.0, false),
        p("head: W3·H2 + b3", IN, H, n, false, false, 1.0, true),
        p("∂W3 = G3·H2ᵀ", IN, n, H, false, true, 0.0, true),
        p("∂H2 = W3ᵀ·G3", H, IN, n, true, false, 0.0, true),
        p("∂W2 = G2·H1ᵀ", H, n, H, false, true, 0.0, false),
        p("∂H1 = W2ᵀ·G2", H, H, n, true, false, 0.0, false),
        p("∂W1 = G1·Xᵀ", H, n, IN, false, true, 0.0, false),
    ]
}
