//! The guard of the update: Stable-Baselines3's own first update of the paper run
//! (`golden/sb3_update_seed0.json`, SPEC 4) replayed through ours. Its rollout and GAE inputs
//! go into a `RolloutBuffer`, its parameters into a fresh learner, its ten permutations order
//! the minibatches; then GAE must match SB3's advantages and returns to 1e-6, the parameters
//! after all 960 Adam steps to 1e-6 absolute (SB3 itself moves 1.5e-7 when one weight moves one
//! ulp), and the logged stats to 1e-5 relative.
//!
//! Location: `$QUADGAIN_GOLDEN_DIR` if set, else `<CARGO_MANIFEST_DIR>/../../shared/golden`.

use std::path::PathBuf;

use quadgain_learner::{Ppo, PpoConfig, RolloutBuffer};
use quadgain_protocol::layout::{Group, LAYOUT};
use serde_json::Value;

fn golden() -> Value {
    let dir = std::env::var_os("QUADGAIN_GOLDEN_DIR").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/golden"),
        PathBuf::from,
    );
    let path = dir.join("sb3_update_seed0.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (set QUADGAIN_GOLDEN_DIR)", path.display()));
    serde_json::from_str(&text).expect("the golden file is JSON")
}

fn numbers(v: &Value) -> Vec<f64> {
    let flat = |x: &Value| -> Vec<f64> {
        match x {
            Value::Array(a) => a.iter().flat_map(numbers).collect(),
            Value::Bool(b) => vec![f64::from(u8::from(*b))],
            other => vec![other.as_f64().expect("a number")],
        }
    };
    flat(v)
}

/// Torch's parameter of `name` ([out, in] row-major) for each group of our layout.
const TORCH_NAMES: [(&str, Group); 13] = [
    ("mlp_extractor.policy_net.0.weight", LAYOUT.policy.w1),
    ("mlp_extractor.policy_net.0.bias", LAYOUT.policy.b1),
    ("mlp_extractor.policy_net.2.weight", LAYOUT.policy.w2),
    ("mlp_extractor.policy_net.2.bias", LAYOUT.policy.b2),
    ("action_net.weight", LAYOUT.policy.w3),
    ("action_net.bias", LAYOUT.policy.b3),
    ("log_std", LAYOUT.log_std),
    ("mlp_extractor.value_net.0.weight", LAYOUT.value.w1),
    ("mlp_extractor.value_net.0.bias", LAYOUT.value.b1),
    ("mlp_extractor.value_net.2.weight", LAYOUT.value.w2),
    ("mlp_extractor.value_net.2.bias", LAYOUT.value.b2),
    ("value_net.weight", LAYOUT.value.w3),
    ("value_net.bias", LAYOUT.value.b3),
];

/// SB3's parameters in our flat layout (column-major weights).
fn flat_params(params: &Value, n: usize) -> Vec<f32> {
    let mut flat = vec![f32::NAN; n];
    for (name, g) in TORCH_NAMES {
        let p = &params[name];
        let shape: Vec<usize> = numbers(&p["shape"]).iter().map(|&x| x as usize).collect();
        let values = numbers(&p["values"]);
        assert_eq!(values.len(), g.len(), "{name}");
        let (rows, cols) = (g.rows, g.cols);
        assert_eq!(
            shape.iter().product::<usize>(),
            rows * cols,
            "{name}: {shape:?}"
        );
        for i in 0..rows {
            for j in 0..cols {
                flat[g.offset + i + j * rows] = values[i * cols + j] as f32;
            }
        }
    }
    assert!(flat.iter().all(|x| x.is_finite()), "every parameter is set");
    flat
}

#[test]
fn our_update_reproduces_stable_baselines3s_first_update() {
    let g = golden();
    let config = PpoConfig::default();
    assert_eq!(
        (config.n_envs, config.n_steps, config.batch_size),
        (3, 2048, 64)
    );
    let (n_envs, n_steps) = (config.n_envs, config.n_steps);

    // A fresh learner holding SB3's initial parameters (fresh Adam moments, as SB3's).
    let fresh = Ppo::new(config.clone()).expect("the paper's config is valid");
    let mut ckpt = fresh.checkpoint(0);
    ckpt.params = flat_params(&g["params_before"], ckpt.params.len());
    let mut ppo = Ppo::from_checkpoint(&ckpt).expect("a fresh checkpoint loads");

    // SB3's flattened rollout: sample = env·2048 + step, as our buffer stores it.
    let r = &g["rollout"];
    let col = |key: &str| numbers(&r[key]);
    let (obs, actions) = (col("observations"), col("actions"));
    let (log_probs, values, rewards) = (col("log_probs"), col("values"), col("rewards"));
    let starts = col("episode_starts");
    let last_dones = numbers(&g["gae_inputs"]["last_dones"]);
    let last_values = numbers(&g["gae_inputs"]["last_values"]);
    let mut buffer = RolloutBuffer::new(n_envs, n_steps);
    for env in 0..n_envs {
        for t in 0..n_steps {
            let k = env * n_steps + t;
            // Step t ended its episode iff step t + 1 starts one; the last step's flag is
            // SB3's `last_dones`.
            let done = if t + 1 < n_steps {
                starts[k + 1] != 0.0
            } else {
                last_dones[env] != 0.0
            };
            let o: [f32; 6] = std::array::from_fn(|i| obs[k * 6 + i] as f32);
            let a: [f32; 6] = std::array::from_fn(|i| actions[k * 6 + i] as f32);
            buffer.store(
                env,
                t,
                &o,
                &a,
                log_probs[k] as f32,
                values[k] as f32,
                rewards[k] as f32,
                done,
            );
        }
        buffer.bootstrap_values[env] = last_values[env] as f32;
    }
    buffer.compute_returns_and_advantages(config.gamma, config.gae_lambda);
    for (key, ours) in [
        ("advantages", &buffer.advantages),
        ("returns", &buffer.returns),
    ] {
        let theirs = col(key);
        let worst = ours
            .iter()
            .zip(&theirs)
            .map(|(&a, &b)| (f64::from(a) - b).abs() / b.abs().max(1.0))
            .fold(0.0, f64::max);
        eprintln!("{key}: worst relative difference from SB3 {worst:e}");
        assert!(worst <= 1e-6, "{key}: worst difference {worst:e}");
    }

    let perms: Vec<Vec<usize>> = g["permutations"]
        .as_array()
        .expect("permutations are a list")
        .iter()
        .map(|p| numbers(p).iter().map(|&x| x as usize).collect())
        .collect();
    let stats = ppo.update_with_permutations(&buffer, &perms);
    assert_eq!(
        g["optimizer_steps"].as_u64(),
        Some((n_envs * n_steps / 64 * 10) as u64)
    );

    let want = flat_params(&g["params_after_update"], ckpt.params.len());
    let (worst, at) = ppo
        .params()
        .iter()
        .zip(&want)
        .enumerate()
        .map(|(i, (&a, &b))| ((a - b).abs(), i))
        .fold((0.0f32, 0), |m, x| if x.0 > m.0 { x } else { m });
    eprintln!("parameters after 960 steps: worst absolute difference from SB3 {worst:e} (#{at})");
    assert!(
        worst <= 1e-6,
        "parameter {at} differs by {worst:e} from SB3's after 960 steps"
    );

    let s = &g["train_stats"];
    let want = |k: &str| {
        s[k].as_f64()
            .unwrap_or_else(|| panic!("{k} in train_stats"))
    };
    for (key, ours) in [
        ("train/entropy_loss", stats.entropy_loss),
        ("train/policy_gradient_loss", stats.policy_gradient_loss),
        ("train/value_loss", stats.value_loss),
        ("train/approx_kl", stats.approx_kl),
        ("train/clip_fraction", stats.clip_fraction),
        ("train/loss", stats.loss),
        ("train/explained_variance", stats.explained_variance),
        ("train/std", stats.std),
        ("train/learning_rate", stats.learning_rate),
        ("train/n_updates", stats.n_updates as f64),
    ] {
        let theirs = want(key);
        assert!(
            (ours - theirs).abs() <= 1e-5 * theirs.abs(),
            "{key}: ours {ours}, SB3 {theirs}"
        );
    }
}
