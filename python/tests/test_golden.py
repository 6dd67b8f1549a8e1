"""Every golden episode of shared/golden replays from Python to 1e-9 (SPEC 1 through the
Rust MDP): state, observation, time, reward, termination and outcome, row by row.

Row 0 of an episode is the reset; row n holds the action of step n and what followed it. The
task is not stored: row 0's observation is the error to the goal of a unit step from (0, 0),
so its ``e_x``, ``e_y`` are the goal (as the Rust golden test infers it).
"""

import csv

import numpy as np
import pytest

import quadgain
from conftest import close, golden_dir

STATE = ["px", "py", "theta", "vx", "vy", "omega"]
OBS = ["e_x", "e_vx", "e_theta", "e_omega", "e_y", "e_vy"]
ACT = [f"a{i}" for i in range(6)]

EPISODES = sorted(golden_dir().glob("episode_*.csv"))


def test_the_golden_episodes_are_there():
    # Four files today; a missing directory must fail, not skip.
    assert len(EPISODES) >= 4, f"no golden episodes in {golden_dir()}"


@pytest.mark.parametrize("path", EPISODES, ids=lambda p: p.name)
def test_a_golden_episode_replays_to_1e_9(path):
    with path.open() as f:
        rows = list(csv.DictReader(f))
    goal = (float(rows[0]["e_x"]), float(rows[0]["e_y"]))
    env = quadgain.QuadGainEnv(goal=goal)
    obs, _ = env.reset(seed=0)
    errors = []

    def check(row, name, got):
        expected = float(rows[row][name])
        if not close(expected, float(got)):
            errors.append(f"{path.name} row {row} {name}: expected {expected!r}, got {got!r}")

    for k, name in enumerate(STATE):
        check(0, name, env.state()[k])
    for k, name in enumerate(OBS):
        check(0, name, obs[k])
    for row in range(1, len(rows)):
        action = np.array([float(rows[row][a]) for a in ACT])
        obs, reward, terminated, truncated, info = env.step(action)
        check(row, "t", env.time_s)
        for k, name in enumerate(STATE):
            check(row, name, env.state()[k])
        for k, name in enumerate(OBS):
            check(row, name, obs[k])
        check(row, "reward", reward)
        if terminated != (rows[row]["terminated"] == "1"):
            errors.append(f"{path.name} row {row}: terminated {terminated}")
        if info["outcome"] != (rows[row]["outcome"] or "none"):
            errors.append(f"{path.name} row {row}: outcome {info['outcome']}")
        assert not truncated, "the paper's tasks never truncate (SPEC 1.4)"
    assert rows[-1]["terminated"] == "1" or len(rows) > 1
    assert not errors, "\n".join(errors[:20])
