"""Where SB3 on ``quadgain.QuadGainEnv`` parts from SPEC 4's SB3 run on the Python model:
compares our run's initial parameters, first rollout and first update against
``shared/golden/sb3_update_seed0.json`` (SPEC 4: SB3's own first update of seed 0). Run in
deploy/sb3-crosscheck.sh's venv: ``target/sb3-venv/bin/python deploy/sb3_first_update.py``.
"""

import json
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

import quadgain

GOLDEN = Path(__file__).resolve().parents[2] / "shared" / "golden" / "sb3_update_seed0.json"


def params_of(model):
    return {k: v.detach().cpu().numpy().copy() for k, v in model.policy.state_dict().items()}


def worst(a, b):
    a, b = np.asarray(a, dtype=np.float64).ravel(), np.asarray(b, dtype=np.float64).ravel()
    return float(np.max(np.abs(a - b))) if a.size == b.size else float("inf")


def main():
    g = json.loads(GOLDEN.read_text())
    env = make_vec_env(quadgain.QuadGainEnv, n_envs=3, seed=0, vec_env_cls=DummyVecEnv)
    model = PPO("MlpPolicy", env, n_steps=2048, batch_size=64, gamma=0.99, learning_rate=3e-4, seed=0, device="cpu")
    before = params_of(model)
    print("initial parameters against SPEC 4's (largest |difference|):")
    for name, ref in g["params_before"].items():
        print(f"  {name}: {worst(before[name], ref['values']):.3g}")

    grabbed = {}

    class Grab(BaseCallback):
        def _on_rollout_end(self):
            b = self.model.rollout_buffer
            # SB3's RolloutBuffer is (n_steps, n_envs, ...); the golden flattens env-major.
            flat = lambda x: np.swapaxes(x, 0, 1).reshape(-1, *x.shape[2:])  # noqa: E731
            grabbed.update(
                observations=flat(b.observations), actions=flat(b.actions), rewards=flat(b.rewards),
                log_probs=flat(b.log_probs), values=flat(b.values), advantages=flat(b.advantages),
            )

        def _on_step(self):
            return True

    model.learn(total_timesteps=6144, callback=Grab())
    r = g["rollout"]
    print("first rollout against SPEC 4's (largest |difference|, first sample that differs by > 1e-6):")
    for key in ("observations", "actions", "rewards", "log_probs", "values", "advantages"):
        ours = np.asarray(grabbed[key], dtype=np.float64).reshape(len(r[key]), -1)
        ref = np.asarray(r[key], dtype=np.float64).reshape(len(r[key]), -1)
        diff = np.abs(ours - ref).max(axis=1)
        first = int(np.argmax(diff > 1e-6)) if (diff > 1e-6).any() else None
        print(f"  {key}: {diff.max():.3g}, first at sample {first}")
    after = params_of(model)
    print("parameters after the first update against SPEC 4's:")
    for name, ref in g["params_after_update"].items() if "params_after_update" in g else []:
        print(f"  {name}: {worst(after[name], ref['values']):.3g}")
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}")

    # The same, started from SPEC 4's initial parameters: what is left is the rollout's
    # sampling and the update's arithmetic.
    env = make_vec_env(quadgain.QuadGainEnv, n_envs=3, seed=0, vec_env_cls=DummyVecEnv)
    model = PPO("MlpPolicy", env, n_steps=2048, batch_size=64, gamma=0.99, learning_rate=3e-4, seed=0, device="cpu")
    state = model.policy.state_dict()
    for name, ref in g["params_before"].items():
        state[name] = torch.tensor(np.asarray(ref["values"], dtype=np.float32).reshape(ref["shape"]))
    model.policy.load_state_dict(state)
    grabbed.clear()
    model.learn(total_timesteps=6144, callback=Grab())
    print("started from SPEC 4's initial parameters: first rollout (largest |difference|):")
    for key in ("observations", "actions", "rewards", "values"):
        ours = np.asarray(grabbed[key], dtype=np.float64).reshape(len(r[key]), -1)
        ref = np.asarray(r[key], dtype=np.float64).reshape(len(r[key]), -1)
        print(f"  {key}: {np.abs(ours - ref).max():.3g}")
    after = params_of(model)
    print("  parameters after the first update: largest |difference| "
          f"{max(worst(after[n], v['values']) for n, v in g['params_after_update'].items()):.3g}")


if __name__ == "__main__":
    main()
