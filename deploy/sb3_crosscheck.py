"""Issue 20's cross-check: Stable-Baselines3's PPO with SPEC 2's settings trained on
``quadgain.QuadGainEnv`` (the Rust MDP) for the full 245 760 steps, then scored with
``quadgain.evaluate``; SPEC 4's figures for SB3 on its Python model of the same MDP are printed
beside. Run by ``deploy/sb3-crosscheck.sh [SEED]`` (its own venv with SB3 and CPU torch).
"""

import json
import sys
import time

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

import quadgain

#: SPEC 4's ΔISE of SB3 on the Python model, seeds 0, 1, 2: waypoints, circle, figure_eight.
SPEC4 = {0: (-61.5, -63.8, -67.6), 1: (-47.1, -49.8, -53.7), 2: (-45.8, -45.2, -50.2)}


def main() -> int:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    seed = int(args[0]) if args else 0
    # --spec4-init: start from SPEC 4's initial parameters (golden/sb3_update_seed0.json,
    # seed 0), so that torch's orthogonal initialisation of this version is out of the picture.
    spec4_init = "--spec4-init" in sys.argv
    check_env(quadgain.QuadGainEnv())
    env = make_vec_env(quadgain.QuadGainEnv, n_envs=3, seed=seed, vec_env_cls=DummyVecEnv)
    # SPEC 2: 3 envs × 2048 steps, minibatch 64, γ 0.99, lr 3e-4; the rest SB3's defaults
    # (10 epochs, clip 0.2, λ 0.95, vf 0.5, ent 0, grad clip 0.5, separate 64-64 tanh MLPs,
    # orthogonal init, log_std 0).
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=2048,
        batch_size=64,
        gamma=0.99,
        learning_rate=3e-4,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    if spec4_init:
        from pathlib import Path

        golden = Path(__file__).resolve().parents[2] / "shared" / "golden" / "sb3_update_seed0.json"
        state = model.policy.state_dict()
        for name, ref in json.loads(golden.read_text())["params_before"].items():
            state[name] = torch.tensor(np.asarray(ref["values"], dtype=np.float32).reshape(ref["shape"]))
        model.policy.load_state_dict(state)
    t0 = time.perf_counter()
    model.learn(total_timesteps=240_000)
    train_s = time.perf_counter() - t0
    report = quadgain.evaluate(lambda obs: model.predict(obs, deterministic=True)[0])
    print(f"SB3 {__import__('stable_baselines3').__version__}, torch {torch.__version__}, seed {seed}"
          f"{' from SPEC 4 initial parameters' if spec4_init else ''}: "
          f"{model.num_timesteps} steps in {train_s:.1f} s")
    print("| trajectory | ΔISE % here | SPEC 4 (Python model) | ΔITSE % here |")
    print("|---|---|---|---|")
    for k, t in enumerate(report["trajectories"]):
        spec = SPEC4.get(seed, (float("nan"),) * 3)[k]
        print(f"| {t['name']} | {t['ise_change_pct']:.1f} | {spec:.1f} | {t['itse_change_pct']:.1f} |")
    print(json.dumps({"seed": seed, "train_s": train_s, "report": report}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
