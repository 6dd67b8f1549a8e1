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
import math
import operator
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

#: The package's version (the Rust crates' version it was built from).
__version__: str = _core.__version__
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


def _seed(name: str, value) -> int:
    """``value`` as a seed (an int, NumPy's too, in 0..2**64), or an error naming ``name``."""
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: expected an int, got bool")
    try:
        seed = operator.index(value)
    except TypeError:
        raise TypeError(f"{name}: expected an int, got {type(value).__name__}") from None
    if not 0 <= seed < 2**64:
        raise ValueError(f"{name}: {seed} is out of range: 0..2**64")
    return seed


def _env_value(key, value):
    """``env_config[key]`` as JSON carries it to the Rust side (which checks its range): a
    NumPy scalar as its Python value; a non-finite number or a value JSON cannot carry is an
    error naming the key."""
    if not isinstance(key, str):
        raise TypeError(f"env_config: keys are strings, got {type(key).__name__} {key!r}")
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"env_config: {key} = {value} is not finite")
    if value is not None and not isinstance(value, (str, int, float)):
        raise TypeError(f"env_config: {key}: expected a number, got {type(value).__name__}")
    return value


def _config_json(
    plant: str,
    task: str,
    reward: str,
    env_config: dict | None,
    arguments: tuple[str, ...] = ("plant", "task", "reward"),
) -> str:
    """The run configuration's ``[env]`` table as JSON; the Rust side checks every value.
    ``arguments``: which of plant, task and reward the caller takes as arguments (the others
    are fixed by what it does)."""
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
        for key, value in env_config.items():
            if key in table and key in arguments:
                raise ValueError(f"env_config: give {key!r} as the argument {key}=, not here")
            if key in table:
                raise ValueError(
                    f"env_config: {key!r} cannot be set here: the evaluation flies the paper's "
                    "trajectories (SPEC 1.5) and scores them by ISE and ITSE"
                )
            table[key] = _env_value(key, value)
    return json.dumps(table, allow_nan=False)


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
        if goal is not None:
            try:
                goal = tuple(float(x) for x in goal)
            except (TypeError, ValueError):
                raise TypeError(f"goal: expected two numbers (x, y) in m, got {goal!r}") from None
            if len(goal) != 2:
                raise ValueError(f"goal: {len(goal)} values, expected 2: (x, y) in m")
        self._core = _core.Env(_config_json(plant, task, reward, env_config), goal)
        self.action_space = _action_space()
        self.observation_space = _observation_space()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode: with ``seed`` (an int in 0..2**64) the Rust environment's
        ``reset(seed)`` exactly; without, a seed drawn from this environment's generator."""
        if seed is not None:
            seed = _seed("seed", seed)
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, _SEED_BOUND))
        obs = self._core.reset(seed)
        return obs, {"seed": seed}

    def step(self, action):
        """One control step (0.01 s) with ``action``, six values clipped to [-1, 1] (a NaN
        counts as 0, that gain's baseline value). After the episode has ended (``terminated``
        or ``truncated``) the plant flies on and the ending is reported again at each step:
        call ``reset``."""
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
        if isinstance(num_envs, (bool, np.bool_)):
            raise TypeError("num_envs: expected an int, got bool")
        try:
            num_envs = operator.index(num_envs)
        except TypeError:
            raise TypeError(f"num_envs: expected an int, got {type(num_envs).__name__}") from None
        if not 1 <= num_envs <= 65536:
            raise ValueError(f"num_envs: {num_envs} is out of range: 1..=65536")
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
        """New episodes for every env: ``seed`` an int ``s`` (env ``i`` gets ``s + i``,
        wrapping at 2**64), one int per env, or ``None`` (drawn from this env's generator
        and reported in ``info["seed"]``)."""
        n = self.num_envs
        info: dict[str, Any] = {}
        if isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != n:
                raise ValueError(f"seed: {len(seed)} seeds, expected {n}")
            seeds = np.array([_seed(f"seed[{i}]", s) for i, s in enumerate(seed)], dtype=np.uint64)
            super().reset(seed=int(seeds[0]))
        else:
            if seed is not None:
                seed = _seed("seed", seed)
            super().reset(seed=seed)
            if seed is None:
                seed = int(self.np_random.integers(0, _SEED_BOUND))
                info["seed"] = seed
            seeds = (np.uint64(seed) + np.arange(n, dtype=np.uint64)).astype(np.uint64)
        self._core.reset(np.ascontiguousarray(seeds), self._obs)
        return self._obs.copy(), info

    def step(self, actions):
        """One control step of every env with its row of ``actions`` (``num_envs × 6``,
        clipped to [-1, 1]); an env whose episode ended starts its next one in the same step
        (``info["final_obs"]`` holds where it ended)."""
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
    ``bytes`` or ``os.PathLike``) or a callable ``obs -> action`` (6 values in [-1, 1],
    clipped; a NaN counts as 0, the baseline's value); plant and env_config as for
    ``QuadGainEnv``.

    A callable is called from this thread, one flight after another, and, if it has a
    ``reset()`` method, that is called before each flight, so a controller with state (an
    integrator, a filter, a recurrent policy) sees one flight at a time. An exception it
    raises, or Ctrl-C, ends its calls: the flights left fly the baseline gains and then the
    exception is raised.
    """
    if not isinstance(suite, bool):
        raise TypeError(f"suite: expected a bool, got {type(suite).__name__}")
    config = _config_json(plant, "paper", "paper", env_config, arguments=("plant",))
    if controller is None or (isinstance(controller, str) and controller == "baseline"):
        text = _core.evaluate_baseline(config, suite)
    elif isinstance(controller, (str, bytes, os.PathLike)):
        text = _core.evaluate_checkpoint(os.fsdecode(controller), config, suite)
    elif isinstance(controller, Checkpoint):
        raise TypeError(
            "controller: give a Checkpoint as its file's path, or its predict method as a callable"
        )
    elif callable(controller):
        def action(obs, f=controller):
            a = np.ascontiguousarray(f(obs), dtype=np.float64)
            if a.shape != (ACT_DIM,):
                raise ValueError(f"controller: the callable returned shape {a.shape}, expected ({ACT_DIM},)")
            return a

        reset = getattr(controller, "reset", None)
        reset = reset if callable(reset) else None
        text = _core.evaluate_callable(action, "callable", config, suite, reset)
    else:
        try:
            gains = [float(g) for g in controller]
        except (TypeError, ValueError):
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
        computed in f32 exactly as the evaluation's controller computes it. An observation
        that is not finite in f32 (NaN, ±inf, beyond ±3.4e38) can give NaN actions."""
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
