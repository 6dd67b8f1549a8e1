"""Issue 20's speed figures: steps/s of ``quadgain.QuadGainEnv`` and ``QuadGainVectorEnv`` from
Python beside a pure-Python implementation of the same MDP (SPEC 1, the paper's ideal plant and
unit step, written for this benchmark and checked here against a golden episode), and, when
Stable-Baselines3 is installed, SB3's rollout time on each. Run by ``deploy/python-speed.sh``.
"""

import csv
import math
import sys
import time
from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces

import quadgain

M, I, L, G, CDV, CDW = 2.5, 1.0, 1.0, 9.807, 0.25, 0.02255
DT = 0.01
LO = np.array([0.5, -0.5, 5.0, 10.0, 0.5, 5.0])
HI = np.array([2.0, -0.1, 10.0, 16.0, 3.0, 15.0])


class PurePythonQuadEnv(gymnasium.Env):
    """SPEC 1.1–1.5 for the training task (hover at (0, 0), reference (1, 1)), in Python."""

    def __init__(self, goal=(1.0, 1.0)):
        self.goal = goal
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float64)

    def _obs(self, k):
        px, py, th, vx, vy, w = self.s
        xr, yr = self.goal
        e_x, e_y = xr - px, yr - py
        e_vx = k[0] * e_x - vx
        e_vy = k[4] * e_y - vy
        th_cmd = min(max(k[1] * e_vx, -0.6), 0.6)
        e_th = th_cmd - th
        e_w = k[2] * e_th - w
        return [e_x, e_vx, e_th, e_w, e_y, e_vy]

    def _thrusts(self, k):
        e = self._obs(k)
        diff = k[3] * e[3]
        t = (M * G + k[5] * e[5]) / max(math.cos(self.s[2]), 0.5)
        t1 = min(max((t - diff) / 2, 0.0), M * G)
        t2 = min(max((t + diff) / 2, 0.0), M * G)
        return t1, t2

    @staticmethod
    def _deriv(s, t1, t2):
        px, py, th, vx, vy, w = s
        t = t1 + t2
        return (vx, vy, w, (-t * math.sin(th) - CDV * vx) / M, (t * math.cos(th) - CDV * vy) / M - G,
                ((t2 - t1) * L - CDW * w) / I)

    def _dist(self):
        return math.hypot(self.s[0] - self.goal[0], self.s[1] - self.goal[1])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.s = [0.0] * 6
        self.n, self.ise = 0, 0.0
        self.k = (LO + HI) / 2
        self.d = self._dist()
        return np.array(self._obs(self.k)), {}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        k = LO + (a + 1.0) / 2.0 * (HI - LO)
        t1, t2 = self._thrusts(k)
        s = self.s
        k1 = self._deriv(s, t1, t2)
        k2 = self._deriv([x + DT / 2 * d for x, d in zip(s, k1)], t1, t2)
        k3 = self._deriv([x + DT / 2 * d for x, d in zip(s, k2)], t1, t2)
        k4 = self._deriv([x + DT * d for x, d in zip(s, k3)], t1, t2)
        self.s = [x + DT / 6 * (a1 + 2 * a2 + 2 * a3 + a4) for x, a1, a2, a3, a4 in zip(s, k1, k2, k3, k4)]
        self.n += 1
        t = self.n * DT
        d_prev, d = self.d, self._dist()
        self.d = d
        self.ise += d * d * DT
        v = math.hypot(self.s[3], self.s[4])
        if d > 10.0:
            r, done = -5.0, True
        elif d < 0.1 and v < 0.25:
            r, done = 10.0 / max(self.ise, 1e-3), True
        elif t >= 1.2 * 5.0:
            r, done = -1.0, True
        else:
            r, done = 0.05 * min(d_prev / max(d, 1e-6) - 1.0, 2.0), False
        return np.array(self._obs(k)), r, done, False, {}


def check_against_golden():
    """The largest relative difference of the pure-Python env's observations from the golden
    step_wave episode (the Rust env meets 1e-9 on it)."""
    path = Path(__file__).resolve().parents[2] / "shared" / "golden" / "episode_step_wave.csv"
    rows = list(csv.DictReader(path.open()))
    env = PurePythonQuadEnv()
    env.reset()
    worst = 0.0
    cols = ["e_x", "e_vx", "e_theta", "e_omega", "e_y", "e_vy"]
    for row in rows[1:]:
        obs, r, *_ = env.step([float(row[f"a{i}"]) for i in range(6)])
        for k, c in enumerate(cols + ["reward"]):
            want = float(row[c])
            got = obs[k] if k < 6 else r
            worst = max(worst, abs(got - want) / max(abs(want), 1e-12))
    return worst


def steps_per_s(env, steps):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps, 6))
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def vec_steps_per_s(n, steps):
    venv = quadgain.QuadGainVectorEnv(n)
    venv.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, n, 6))
    t0 = time.perf_counter()
    for a in actions:
        venv.step(a)
    return n * steps / (time.perf_counter() - t0)


def sb3_rollout_s(env_fn):
    """SB3's time to collect one rollout of SPEC 2 (3 envs × 2048 steps) on ``env_fn``'s envs."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    class Timer(BaseCallback):
        def _on_rollout_start(self):
            self.t0 = time.perf_counter()

        def _on_rollout_end(self):
            self.spent = time.perf_counter() - self.t0

        def _on_step(self):
            return True

    timer = Timer()
    model = PPO("MlpPolicy", make_vec_env(env_fn, n_envs=3, seed=0), n_steps=2048, batch_size=64, seed=0, device="cpu")
    model.learn(total_timesteps=6144, callback=timer)
    return timer.spent


def main():
    print(f"pure-Python env against the golden step_wave episode: largest relative difference {check_against_golden():.1e}")
    one = steps_per_s(quadgain.QuadGainEnv(), 20_000)
    pure = steps_per_s(PurePythonQuadEnv(), 20_000)
    print("| environment, stepped from Python | steps/s | vs pure Python |")
    print("|---|---|---|")
    print(f"| pure-Python implementation of SPEC 1 | {pure:,.0f} | 1.00× |")
    print(f"| `QuadGainEnv` (one env, one Rust call per step) | {one:,.0f} | {one / pure:.1f}× |")
    for n in (3, 64, 1024):
        v = vec_steps_per_s(n, max(200, 60_000 // n))
        print(f"| `QuadGainVectorEnv`, {n} envs (one Rust call for all) | {v:,.0f} | {v / pure:.1f}× |")
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        print("(Stable-Baselines3 is not installed: no rollout times; deploy/python-speed.sh --sb3 installs it)")
        return 0
    rust = sb3_rollout_s(quadgain.QuadGainEnv)
    py = sb3_rollout_s(PurePythonQuadEnv)
    print(f"\nSB3 rollout of 3 × 2048 steps: {rust:.2f} s on QuadGainEnv, {py:.2f} s on the pure-Python env ({py / rust:.2f}×)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
