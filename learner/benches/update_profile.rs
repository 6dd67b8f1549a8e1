//! One PPO update of the paper's shape on a synthetic rollout, for profilers and for checking
//! that a speed-up changed no bit: prints a CRC-32 of the parameters and Adam moments after it.
//!
//! `valgrind --tool=callgrind --toggle-collect='*Ppo::update*' target/release/deps/update_profile-*`
//! counts the instructions of the update alone (repeatable, unlike wall time on a shared
//! machine). Arguments: `[updates] [threads] [batch]` (defaults 1, 1 and the paper's minibatch
//! of 64; `deploy/real-mix.toml` trains with 512), and `--matrixmultiply` to
//! run the products through nalgebra/matrixmultiply and the element-wise passes apart instead
//! of `quadgain_protocol::gemm` (the CRC must not change).

use quadgain_learner::{Ppo, PpoConfig};

mod common;

fn main() {
    let mut args = std::env::args().skip(1).filter(|a| !a.starts_with("--"));
    let updates: u32 = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let threads: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let batch: Option<usize> = args.next().and_then(|a| a.parse().ok());
    if std::env::args().any(|a| a == "--matrixmultiply") {
        quadgain_protocol::gemm::set_own_kernel(false);
    }
    let mut config = PpoConfig::default();
    if let Some(b) = batch {
        config.batch_size = b;
    }
    let mut ppo = Ppo::new(config).expect("SPEC defaults with a minibatch dividing the rollout");
    ppo.set_threads(threads);
    let buffer = common::synthetic_rollout(&ppo);
    for _ in 0..updates {
        std::hint::black_box(ppo.update(&buffer));
    }
    let mut h = crc32fast::Hasher::new();
    for x in ppo
        .params()
        .iter()
        .chain(&ppo.adam().state().m)
        .chain(&ppo.adam().state().v)
    {
        h.update(&x.to_bits().to_le_bytes());
    }
    println!(
        "{updates} update(s) on {threads} thread(s), minibatch {}: state crc32 {:08x}",
        ppo.config().batch_size,
        h.finalize()
    );
}
