"""quadgain: the planar-quadrotor gain-scheduling MDP of SPEC 1 (and the realistic plant and
"mix" tasks of SPEC 5) as a Gymnasium environment, simulated by the project's Rust crates.

>>> import gymnasium, quadgain
>>> env = gymnasium.make("quadgain/QuadGain-v0", plant="ideal", task="paper")
>>> obs, info = env.reset(seed=0)

``QuadGainEnv`` is one environment; ``QuadGainVectorEnv`` steps ``num_envs`` of them in one
Rust call on NumPy arrays (same-step auto-reset, as Stable-Baselines3's VecEnv).
"""

from __future__ import annotations

import json
import os
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _core

__all__ = [
    "QuadGainEnv",
    "QuadGainVectorEnv",
    "evaluate",
    "load_checkpoint",
    "Checkpoint",
    "OBS_DIM",
    "ACT_DIM",
    "DT_S",
    "OUTCOMES",
]

OBS_DIM: int = _core.OBS_DIM
ACT_DIM: int = _core.ACT_DIM
#: The control step, s.
DT_S: float = _core.DT_S
#: Outcome names by their code (``QuadGainVectorEnv``'s ``info["outcome"]``).
OUTCOMES = ("none", "success", "deviation", "timeout")

_SEED_BOUND = 2**63
#: The allowed values of ``plant``, ``task`` and ``reward`` (SPEC 1 and 5).
PLANTS = ("ideal", "real")
TASKS = ("paper", "mix")
REWARDS = ("paper", "baseline_normalised")


def _config_json(plant: str, task: str, reward: str, env_config: dict | None) -> str:
    """The run configuration's ``[env]`` table as JSON; the Rust side checks every value."""
    for name, value, allowed in (
        ("plant", plant, PLANTS),
        ("task", task, TASKS),
        ("reward", reward, REWARDS),
    ):
        if not isinstance(value, str):
            raise TypeError(f"{name}: expected a string, got {type(value).__name__}")
        if value not in allowed:
            raise ValueError(f"{name}: {value!r} is not one of {', '.join(allowed)}")
    table: dict[str, Any] = {"plant": plant, "task": task, "reward": reward}
    if env_config is not None:
        if not isinstance(env_config, dict):
            raise TypeError(f"env_config: expected a dict, got {type(env_config).__name__}")
        for key in env_config:
            if key in table:
                raise ValueError(f"env_config: give {key!r} as the argument {key}=, not here")
        table.update(env_config)
    return json.dumps(table)


def _action_space() -> spaces.Box:
    return spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float64)


def _observation_space() -> spaces.Box:
    return spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float64)


class QuadGainEnv(gymnasium.Env):
    """One quadrotor whose six controller gains are the action (SPEC 1.3).

    plant: ``"ideal"`` (SPEC 1.1) or ``"real"`` (SPEC 5.2); task: ``"paper"`` (the unit step
    of SPEC 1.5) or ``"mix"`` (SPEC 5.3); reward: ``"paper"`` (SPEC 1.4) or
    ``"baseline_normalised"`` (SPEC 5.3, needs ``task="mix"``); env_config: overrides of the
    plant options (the keys of a run configuration's ``[env]`` table, e.g. ``rotor_tau_s``);
    goal: the unit step's goal (m) instead of (1, 1), with ``task="paper"``.

    ``terminated`` is SPEC 1.4's ending (success, deviation, time-out: all terminations on the
    paper's tasks); ``truncated`` is the "mix" tasks' time limit (SPEC 5.3). ``info`` holds
    ``outcome`` (``none``, ``success``, ``deviation`` or ``timeout``) and, after ``reset``,
    the ``seed`` the episode was drawn with.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        plant: str = "ideal",
        task: str = "paper",
        reward: str = "paper",
        env_config: dict | None = None,
        goal: tuple[float, float] | None = None,
    ):
        super().__init__()
        self._core = _core.Env(_config_json(plant, task, reward, env_config), goal)
        self.action_space = _action_space()
        self.observation_space = _observation_space()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode: with ``seed`` the Rust environment's ``reset(seed)`` exactly;
        without, a seed drawn from this environment's generator."""
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, _SEED_BOUND))
        elif not 0 <= seed < 2**64:
            raise ValueError(f"seed: {seed} is out of range: 0..2**64")
        obs = self._core.reset(seed)
        return obs, {"seed": seed}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACT_DIM,):
            raise ValueError(f"action: shape {a.shape}, expected ({ACT_DIM},)")
        obs, reward, terminated, truncated, outcome = self._core.step(np.ascontiguousarray(a))
        return obs, reward, terminated, truncated, {"outcome": outcome}

    def state(self) -> np.ndarray:
        """The true state ``[p_x, p_y, θ, v_x, v_y, ω]``."""
        return self._core.state()

    @property
    def time_s(self) -> float:
        """Time since the reset, s."""
        return self._core.time_s


class QuadGainVectorEnv(VectorEnv):
    """``num_envs`` QuadGainEnvs stepped together in one Rust call.

    Same-step auto-reset (``metadata["autoreset_mode"]``): where an episode ended, ``obs`` is
    the next episode's first observation and ``info["final_obs"][i]`` (with the mask
    ``info["_final_obs"]``) the observation it ended at. ``info["outcome"]`` holds each
    env's outcome code (``OUTCOMES``). Seeds: ``reset(seed=s)`` gives env ``i`` seed
    ``s + i``; its later episodes continue in steps of ``num_envs``.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        plant: str = "ideal",
        task: str = "paper",
        reward: str = "paper",
        env_config: dict | None = None,
    ):
        if not isinstance(num_envs, int) or isinstance(num_envs, bool):
            raise TypeError(f"num_envs: expected an int, got {type(num_envs).__name__}")
        self._core = _core.VecEnv(num_envs, _config_json(plant, task, reward, env_config))
        self.num_envs = num_envs
        self.single_action_space = _action_space()
        self.single_observation_space = _observation_space()
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        n = num_envs
        self._obs = np.zeros((n, OBS_DIM))
        self._final_obs = np.zeros((n, OBS_DIM))
        self._reward = np.zeros(n)
        self._terminated = np.zeros(n, dtype=bool)
        self._truncated = np.zeros(n, dtype=bool)
        self._outcome = np.zeros(n, dtype=np.uint8)

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        n = self.num_envs
        if isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != n:
                raise ValueError(f"seed: {len(seed)} seeds, expected {n}")
            seeds = np.asarray(seed, dtype=np.uint64)
            super().reset(seed=int(seeds[0]))
        else:
            super().reset(seed=seed)
            if seed is None:
                seed = int(self.np_random.integers(0, _SEED_BOUND))
            elif not 0 <= seed < 2**64:
                raise ValueError(f"seed: {seed} is out of range: 0..2**64")
            seeds = (np.uint64(seed) + np.arange(n, dtype=np.uint64)).astype(np.uint64)
        self._core.reset(np.ascontiguousarray(seeds), self._obs)
        return self._obs.copy(), {}

    def step(self, actions):
        a = np.ascontiguousarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, ACT_DIM):
            raise ValueError(f"actions: shape {a.shape}, expected ({self.num_envs}, {ACT_DIM})")
        self._core.step(
            a,
            self._obs,
            self._final_obs,
            self._reward,
            self._terminated,
            self._truncated,
            self._outcome,
        )
        ended = self._terminated | self._truncated
        info: dict[str, Any] = {"outcome": self._outcome.copy()}
        if ended.any():
            info["final_obs"] = self._final_obs.copy()
            info["_final_obs"] = ended
        return (
            self._obs.copy(),
            self._reward.copy(),
            self._terminated.copy(),
            self._truncated.copy(),
            info,
        )


def evaluate(controller=None, plant: str = "ideal", env_config: dict | None = None, suite: bool = False) -> dict:
    """Score a controller as ``quadgain-eval --json`` does: the three SPEC 1.5 trajectories
    against the baseline (ISE, ITSE and their changes) and the safety envelope (SPEC 5.1), as
    the same dict. With ``suite=True``, the evaluation suite of SPEC 5.4 instead (the
    trajectories × 5 noise seeds, 32 held-out steps, the safety envelope × 5 noise seeds): the
    dict of this controller's entry in ``quadgain-eval --suite --json``'s ``controllers``.

    controller: ``None`` or ``"baseline"`` (the baseline gains), six static gains
    ``[Kpx, KpVx, Kpθ, Kpω, Kpy, KpVy]`` within SPEC 1.3's ranges, a checkpoint path (``str``
    or ``os.PathLike``) or a callable ``obs -> action`` (6 values in [-1, 1], clipped); plant
    and env_config as for ``QuadGainEnv``.
    """
    if not isinstance(suite, bool):
        raise TypeError(f"suite: expected a bool, got {type(suite).__name__}")
    config = _config_json(plant, "paper", "paper", env_config)
    if controller is None or (isinstance(controller, str) and controller == "baseline"):
        text = _core.evaluate_baseline(config, suite)
    elif isinstance(controller, (str, os.PathLike)):
        text = _core.evaluate_checkpoint(os.fspath(controller), config, suite)
    elif callable(controller):
        def action(obs, f=controller):
            return np.ascontiguousarray(np.asarray(f(obs), dtype=np.float64).reshape(-1))

        text = _core.evaluate_callable(action, "callable", config, suite)
    else:
        try:
            gains = [float(g) for g in controller]
        except TypeError:
            raise TypeError(
                "controller: expected None, 'baseline', six gains, a checkpoint path or a callable"
            ) from None
        if len(gains) != ACT_DIM:
            raise ValueError(f"controller: {len(gains)} gains, expected {ACT_DIM}")
        text = _core.evaluate_gains(gains, config, suite)
    return json.loads(text)


class Checkpoint:
    """A checkpoint's policy: ``params`` (each group by name, weights as ``out × in``
    ``float32`` arrays, torch's ``nn.Linear.weight`` orientation), ``flat_params``,
    ``run_config`` (dict), ``policy_version``, and ``predict(obs)``, the deterministic action
    equal to the Rust forward pass."""

    def __init__(self, path):
        self._core = _core.Policy(os.fspath(path))
        self.flat_params: np.ndarray = self._core.flat_params()
        self.params: dict[str, np.ndarray] = {}
        for name, offset, rows, cols in _core.layout():
            flat = self.flat_params[offset : offset + rows * cols]
            # Column-major in the flat vector (quadgain_protocol::layout).
            self.params[name] = flat.reshape(cols, rows).T.copy() if cols > 1 else flat.copy()
        self.run_config: dict = json.loads(self._core.run_config)
        self.policy_version: int = self._core.policy_version

    def predict(self, obs) -> np.ndarray:
        """The Gaussian's mean clipped to [-1, 1] for ``obs`` (6 values, or ``n × 6``),
        computed in f32 exactly as the evaluation's controller computes it."""
        o = np.asarray(obs, dtype=np.float64)
        single = o.ndim == 1
        o2 = np.ascontiguousarray(o.reshape(1, -1) if single else o)
        if o2.ndim != 2 or o2.shape[1] != OBS_DIM:
            raise ValueError(f"obs: shape {o.shape}, expected ({OBS_DIM},) or (n, {OBS_DIM})")
        a = self._core.predict(o2)
        return a[0] if single else a


def load_checkpoint(path) -> Checkpoint:
    """The checkpoint at ``path`` (verified on load: a damaged or foreign file raises
    ``ValueError`` naming it)."""
    return Checkpoint(path)


gymnasium.register(
    id="quadgain/QuadGain-v0",
    entry_point="quadgain:QuadGainEnv",
    vector_entry_point="quadgain:QuadGainVectorEnv",
)
