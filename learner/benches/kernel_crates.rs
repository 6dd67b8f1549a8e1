//! The update's products with three kernels, one core, alternated round by round so that all
//! see the same machine: quadgain's (`quadgain_protocol::gemm`, the update's), matrixmultiply
//! (nalgebra's `gemm`, the update's before it) and the `gemm` crate (faer's kernel), the
//! candidate issue 19 asks to measure. The `gemm` crate sums in its own order, so the update
//! could take it only by redrawing every seed; this measures whether that could pay.
//!
//! `cargo bench --workspace --bench kernel_crates --features quadgain-learner/kernel-crates
//! [-- --batch 512]`. The feature pulls in the `gemm` crate for this bench alone.

use std::hint::black_box;
use std::time::Duration;

use nalgebra::DMatrix;
use quadgain_protocol::gemm::{gemm, set_own_kernel};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

mod shapes;

use shapes::{Product, products, time_of, view};

/// Rounds per product; each kernel's best counts.
const ROUNDS: usize = 5;

/// The kernels compared, in the order of the printed figures.
#[derive(Clone, Copy)]
enum Kernel {
    Quadgain,
    Matrixmultiply,
    GemmCrate,
}

const KERNELS: [Kernel; 3] = [Kernel::Quadgain, Kernel::Matrixmultiply, Kernel::GemmCrate];

/// `C ← A·B + β·C` through `kernel`.
fn product(kernel: Kernel, p: &Product, a: &[f32], b: &[f32], c: &mut DMatrix<f32>) {
    match kernel {
        Kernel::Quadgain | Kernel::Matrixmultiply => {
            let (av, bv) = (view(a, p.m, p.k, p.a_t), view(b, p.k, p.n, p.b_t));
            gemm(c, black_box(&av), black_box(&bv), p.beta);
        }
        Kernel::GemmCrate => {
            // Column and row strides of A (m × k) and B (k × n), as `view` lays them out.
            let (a_cs, a_rs) = if p.a_t { (1, p.k) } else { (p.m, 1) };
            let (b_cs, b_rs) = if p.b_t { (1, p.n) } else { (p.k, 1) };
            let dst = c.as_mut_slice();
            assert!(a.len() >= p.m * p.k && b.len() >= p.k * p.n && dst.len() >= p.m * p.n);
            // SAFETY: the pointers address m × k, k × n and m × n matrices with these strides
            // (checked lengths just above); `dst` is borrowed uniquely.
            unsafe {
                gemm::gemm(
                    p.m,
                    p.n,
                    p.k,
                    dst.as_mut_ptr(),
                    p.m as isize,
                    1,
                    p.beta != 0.0,
                    black_box(a).as_ptr(),
                    a_cs as isize,
                    a_rs as isize,
                    black_box(b).as_ptr(),
                    b_cs as isize,
                    b_rs as isize,
                    1.0,
                    1.0,
                    false,
                    false,
                    false,
                    gemm::Parallelism::None,
                );
            }
        }
    }
}

/// Seconds per call of `p` through `kernel`, over 100 ms.
fn seconds(kernel: Kernel, p: &Product) -> f64 {
    let (a, b, mut c) = shapes::operands(p);
    set_own_kernel(matches!(kernel, Kernel::Quadgain));
    let reps = shapes::reps(p);
    let t = time_of(
        || {
            for _ in 0..reps {
                product(kernel, p, &a, &b, &mut c);
            }
            reps
        },
        Duration::from_millis(100),
    );
    set_own_kernel(true);
    black_box(&c);
    t
}

/// The `gemm` crate's result against nalgebra's for `p`: the largest absolute difference
/// (they sum in different orders, so not the same bits), which must be rounding-sized.
fn gemm_crate_error(p: &Product) -> f32 {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut v = |len: usize| shapes::random(&mut rng, len);
    let (a, b, c0) = (v(p.m * p.k), v(p.k * p.n), v(p.m * p.n));
    let mut want = DMatrix::from_column_slice(p.m, p.n, &c0);
    let mut got = want.clone();
    product(Kernel::Matrixmultiply, p, &a, &b, &mut want);
    product(Kernel::GemmCrate, p, &a, &b, &mut got);
    (want - got).amax()
}

fn main() {
    let batch = shapes::batch_arg();
    let ps = products(batch);
    // Per kernel: the best seconds of each product, and of the step's sum (policy network
    // and value network, whose one-row head makes no products here).
    let mut best = [[f64::INFINITY; 8]; 3];
    for _ in 0..ROUNDS {
        for (i, p) in ps.iter().enumerate() {
            for (k, &kernel) in KERNELS.iter().enumerate() {
                best[k][i] = best[k][i].min(seconds(kernel, p));
            }
        }
    }
    for (i, p) in ps.iter().enumerate() {
        let err = gemm_crate_error(p);
        assert!(err < 1e-4, "{}: the gemm crate is off by {err}", p.what);
        let rate = |k: usize| p.flops() / best[k][i] / 1e9;
        println!(
            "crates: {} ({}×{}·{}×{}, batch {batch}): {:.1} GFLOP/s quadgain, {:.1} matrixmultiply, {:.1} gemm crate ({:.2}× quadgain's time); gemm crate vs nalgebra max |Δ| {err:.1e}",
            p.what,
            p.m,
            p.k,
            p.k,
            p.n,
            rate(0),
            rate(1),
            rate(2),
            best[2][i] / best[0][i],
        );
    }
    // A minibatch step's products: the policy network's eight and the value network's five.
    let step = |k: usize| -> (f64, f64) {
        ps.iter()
            .zip(&best[k])
            .map(|(p, &s)| {
                let nets = if p.policy_head { 1.0 } else { 2.0 };
                (nets * p.flops(), nets * s)
            })
            .fold((0.0, 0.0), |(f, t), (pf, pt)| (f + pf, t + pt))
    };
    let (flops, t_q) = step(0);
    let (t_m, t_g) = (step(1).1, step(2).1);
    println!(
        "crates: a minibatch step's products (batch {batch}, both networks), one core: {:.1} µs quadgain ({:.1} GFLOP/s), {:.1} µs matrixmultiply ({:.2}×), {:.1} µs gemm crate ({:.2}×)",
        t_q * 1e6,
        flops / t_q / 1e9,
        t_m * 1e6,
        t_m / t_q,
        t_g * 1e6,
        t_g / t_q,
    );
}
