//! The PPO update beside its arithmetic floor: the matrix products one minibatch step makes (the
//! update's own shapes), timed alone on one core and on two (one network per core, as the
//! update runs them), with quadgain's kernel and with matrixmultiply, in this one run; then the
//! update itself with either kernel, and against its products back to back. First it measures
//! how far apart the two cores run when both are busy (this VM's vCPUs differ by up to 2×),
//! which bounds every two-core figure. Prints one `floors:` line per figure for
//! `deploy/bench.sh`.
//!
//! `cargo bench --workspace --bench floors [-- --batch 512]` (default: the paper's 64).

use std::hint::black_box;
use std::time::{Duration, Instant};

use nalgebra::DMatrix;
use quadgain_learner::{Ppo, PpoConfig};
use quadgain_protocol::gemm::{gemm, set_own_kernel};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

mod common;
mod shapes;

use shapes::{H, IN, Product, products, time_of, view};

/// One network's operands for a minibatch of `n`: weights, activations and gradients with the
/// shapes and orientations the update uses (column-major; `ᵀ` views are strided, as there).
/// As in the update, each hidden layer's gradient takes the place of its activations.
struct Net {
    out: usize,
    w1: Vec<f32>,
    w2: Vec<f32>,
    w3: Vec<f32>,
    x: Vec<f32>,
    h1: DMatrix<f32>,
    h2: DMatrix<f32>,
    y: DMatrix<f32>,
    g3: DMatrix<f32>,
    gw1: DMatrix<f32>,
    gw2: DMatrix<f32>,
    gw3: DMatrix<f32>,
}

impl Net {
    fn new(out: usize, n: usize, rng: &mut ChaCha8Rng) -> Self {
        // Weights in [−1/8, 1/8): the activations, which the backward products overwrite
        // and the forward ones accumulate into, then stay bounded from step to step.
        let mut v =
            |len: usize| -> Vec<f32> { shapes::random(rng, len).iter().map(|x| x / 8.0).collect() };
        let (w1, w2, w3, x) = (v(H * IN), v(H * H), v(out * H), v(IN * n));
        let m = |r: usize, c: usize| DMatrix::<f32>::from_element(r, c, 0.5);
        Net {
            out,
            w1,
            w2,
            w3,
            x,
            h1: m(H, n),
            h2: m(H, n),
            y: m(out, n),
            g3: m(out, n),
            gw1: m(H, IN),
            gw2: m(H, H),
            gw3: m(out, H),
        }
    }

    /// The products of one forward and backward pass through `gemm` (the value head's one-row
    /// products are loops in the update and are left out here and in [`Net::flops`]).
    fn step(&mut self) {
        let n = self.x.len() / IN;
        gemm(
            &mut self.h1,
            &view(&self.w1, H, IN, false),
            &view(&self.x, IN, n, false),
            1.0,
        );
        gemm(
            &mut self.h2,
            &view(&self.w2, H, H, false),
            &self.h1.columns(0, n),
            1.0,
        );
        if self.out > 1 {
            gemm(
                &mut self.y,
                &view(&self.w3, self.out, H, false),
                &self.h2.columns(0, n),
                1.0,
            );
            gemm(
                &mut self.gw3,
                &self.g3.columns(0, n),
                &view(self.h2.as_slice(), n, H, true),
                0.0,
            );
            gemm(
                &mut self.h2,
                &view(&self.w3, H, self.out, true),
                &self.g3.columns(0, n),
                0.0,
            );
        }
        gemm(
            &mut self.gw2,
            &self.h2.columns(0, n),
            &view(self.h1.as_slice(), n, H, true),
            0.0,
        );
        gemm(
            &mut self.h1,
            &view(&self.w2, H, H, true),
            &self.h2.columns(0, n),
            0.0,
        );
        gemm(
            &mut self.gw1,
            &self.h1.columns(0, n),
            &view(&self.x, n, IN, true),
            0.0,
        );
    }

    /// Multiply-add FLOPs of [`Net::step`]: its [`products`].
    fn flops(&self) -> f64 {
        products(self.x.len() / IN)
            .iter()
            .filter(|p| self.out > 1 || !p.policy_head)
            .map(Product::flops)
            .sum()
    }
}

/// Rounds of each measurement; the kernels alternate round by round, so that both see the same
/// machine (a shared VM's speed drifts by tens of per cent), and the best round counts.
const ROUNDS: usize = 5;

/// `measure()` with quadgain's kernel and with matrixmultiply, alternated for [`ROUNDS`]
/// rounds, keeping the `better` of each kernel's rounds: `[quadgain, matrixmultiply]`. Leaves
/// quadgain's kernel on.
fn alternated<T: Copy>(mut measure: impl FnMut() -> T, better: impl Fn(T, T) -> T) -> [T; 2] {
    let mut best: [Option<T>; 2] = [None, None];
    for _ in 0..ROUNDS {
        for (b, own) in best.iter_mut().zip([true, false]) {
            set_own_kernel(own);
            let x = measure();
            *b = Some(b.map_or(x, |y| better(y, x)));
        }
    }
    set_own_kernel(true);
    best.map(|b| b.expect("ROUNDS > 0"))
}

/// The policy and the value network's operands for a minibatch of `n`, their products' FLOPs
/// per minibatch step, and the steps per timed call.
fn both_nets(n: usize) -> (Net, Net, f64, u32) {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (pi, v) = (Net::new(IN, n, &mut rng), Net::new(1, n, &mut rng));
    let flops = pi.flops() + v.flops();
    (pi, v, flops, (64 * 200 / n).max(20) as u32)
}

/// GFLOP/s of the products alone: both networks on one core, and one network per core.
fn product_rates(n: usize) -> (f64, f64) {
    let (mut pi, mut v, flops, reps) = both_nets(n);
    let one = time_of(
        || {
            for _ in 0..reps {
                pi.step();
                v.step();
            }
            reps
        },
        Duration::from_millis(300),
    );
    let two = two_core_time(&mut pi, &mut v, reps, Duration::from_millis(300));
    black_box((&pi.y, &v.gw1));
    (flops / one / 1e9, flops / two / 1e9)
}

/// GFLOP/s of the products on two cores alone (one network per core), over `min`.
fn two_core_rate(n: usize, min: Duration) -> f64 {
    let (mut pi, mut v, flops, reps) = both_nets(n);
    let two = two_core_time(&mut pi, &mut v, reps, min);
    black_box((&pi.y, &v.gw1));
    flops / two / 1e9
}

/// Seconds per minibatch step of both networks' products, one network per core.
fn two_core_time(pi: &mut Net, v: &mut Net, reps: u32, min: Duration) -> f64 {
    time_of(
        || {
            std::thread::scope(|s| {
                s.spawn(|| {
                    for _ in 0..reps {
                        pi.step();
                    }
                });
                for _ in 0..reps {
                    v.step();
                }
            });
            reps
        },
        min,
    )
}

/// GFLOP/s of one product alone on one core.
fn product_rate(p: &Product) -> f64 {
    let (a, b, mut c) = shapes::operands(p);
    let (av, bv) = (view(&a, p.m, p.k, p.a_t), view(&b, p.k, p.n, p.b_t));
    let reps = shapes::reps(p);
    let t = time_of(
        || {
            for _ in 0..reps {
                gemm(&mut c, black_box(&av), black_box(&bv), p.beta);
            }
            reps
        },
        Duration::from_millis(100),
    );
    black_box(&c);
    p.flops() / t / 1e9
}

fn main() {
    let batch = shapes::batch_arg();
    core_speeds(batch);
    for p in products(batch) {
        let r = alternated(|| product_rate(&p), f64::max);
        println!(
            "floors: {} ({}×{}·{}×{}): {:.1} GFLOP/s quadgain kernel, {:.1} matrixmultiply, one core",
            p.what, p.m, p.k, p.k, p.n, r[0], r[1]
        );
    }
    let rates = alternated(
        || product_rates(batch),
        |(a1, a2), (b1, b2)| (a1.max(b1), a2.max(b2)),
    );
    let kernel = |own: bool| if own { "quadgain" } else { "matrixmultiply" };
    for (own, (one, two)) in [true, false].into_iter().zip(&rates) {
        println!(
            "floors: products of a minibatch step (batch {batch}), {} kernel: {one:.1} GFLOP/s on one core, {two:.1} on two ({:.2}×)",
            kernel(own),
            two / one
        );
    }
    // The update itself, the two kernels alternated so that both see the same machine.
    let config = PpoConfig {
        batch_size: batch,
        ..PpoConfig::default()
    };
    let flops = (config.rollout_size() * config.n_epochs) as f64 * common::FLOPS_PER_SAMPLE as f64;
    let n_updates = config.n_updates() as f64;
    println!(
        "floors: the {n_updates} updates of PpoConfig's default run (batch {batch}): {:.2} GFLOP each; the products alone take {:.2} s on one core, {:.2} s on two",
        flops / 1e9,
        n_updates * flops / (rates[0].0 * 1e9),
        n_updates * flops / (rates[0].1 * 1e9),
    );
    let mut ppo = Ppo::new(config).expect("SPEC defaults with a valid batch size");
    let buffer = common::synthetic_rollout(&ppo);
    for threads in [1usize, 2] {
        ppo.set_threads(threads);
        let t = alternated(
            || {
                let t0 = Instant::now();
                black_box(ppo.update(&buffer));
                t0.elapsed().as_secs_f64()
            },
            f64::min,
        );
        let floor = if threads == 1 { rates[0].0 } else { rates[0].1 };
        println!(
            "floors: update (batch {batch}, {threads} thread(s)): {:.1} ms quadgain kernel, {:.1} ms matrixmultiply ({:.2}× faster); {:.1} GFLOP/s = {:.2} of the products' {floor:.1} GFLOP/s on {threads} core(s)",
            t[0] * 1e3,
            t[1] * 1e3,
            t[1] / t[0],
            flops / t[0] / 1e9,
            flops / t[0] / 1e9 / floor
        );
    }
    paired_ratio(&mut ppo, &buffer, batch, flops);
}

/// Rounds of [`core_speeds`].
const SPEED_ROUNDS: usize = 7;

/// How far apart the two cores run when both are busy: in each of [`SPEED_ROUNDS`] rounds two
/// threads make the same products (one policy network's minibatch steps, 100 ms worth) at the
/// same time, each timing its own; prints each round's slower / faster time and their median.
/// On a VM whose vCPUs drift apart, every two-core figure of this bench is bound by the slower.
fn core_speeds(n: usize) {
    let reps = (64 * 400 / n).max(40);
    let ratios: Vec<f64> = (0..SPEED_ROUNDS)
        .map(|round| {
            let time_one = || {
                let mut rng = ChaCha8Rng::seed_from_u64(5 + round as u64);
                let mut net = Net::new(IN, n, &mut rng);
                net.step();
                let t0 = Instant::now();
                for _ in 0..reps {
                    net.step();
                }
                black_box(&net.gw1);
                t0.elapsed().as_secs_f64()
            };
            let (a, b) = std::thread::scope(|s| {
                let other = s.spawn(time_one);
                let here = time_one();
                (
                    here,
                    other.join().expect("the timing thread does not panic"),
                )
            });
            a.max(b) / a.min(b)
        })
        .collect();
    let (each, median) = rounds_and_median(ratios);
    println!(
        "floors: the two cores at once, the same products on each (batch {n}), slower / faster time in {SPEED_ROUNDS} rounds: {each}; median {median:.2}"
    );
}

/// Each round's figure in order ("1.21, 1.06, …") and the rounds' median.
fn rounds_and_median(mut rounds: Vec<f64>) -> (String, f64) {
    let each: Vec<String> = rounds.iter().map(|r| format!("{r:.2}")).collect();
    rounds.sort_by(f64::total_cmp);
    (each.join(", "), rounds[rounds.len() / 2])
}

/// Rounds of [`paired_ratio`].
const PAIRED_ROUNDS: usize = 7;

/// The two-thread update's rate against its products' two-core rate, the two measured back to
/// back in each of [`PAIRED_ROUNDS`] rounds (quadgain's kernel): this VM's two vCPUs drift in
/// speed apart from each other for seconds at a time, and a ratio of two bests taken seconds
/// apart reads that drift as much as the update (docs/update-kernels.md, "2026-12-24, night").
/// Prints each round's ratio and their median, the figure issue 19's target reads.
fn paired_ratio(ppo: &mut Ppo, buffer: &quadgain_learner::RolloutBuffer, batch: usize, flops: f64) {
    set_own_kernel(true);
    ppo.set_threads(2);
    let ratios: Vec<f64> = (0..PAIRED_ROUNDS)
        .map(|_| {
            let products = two_core_rate(batch, Duration::from_millis(200));
            let t = (0..3)
                .map(|_| {
                    let t0 = Instant::now();
                    black_box(ppo.update(buffer));
                    t0.elapsed().as_secs_f64()
                })
                .fold(f64::INFINITY, f64::min);
            flops / t / 1e9 / products
        })
        .collect();
    let (each, median) = rounds_and_median(ratios);
    println!(
        "floors: update (batch {batch}, 2 thread(s)) beside its products on two cores, back to back in {PAIRED_ROUNDS} rounds (fastest of 3 updates against 200 ms of products each): ratios {each}; median {median:.2}"
    );
}
