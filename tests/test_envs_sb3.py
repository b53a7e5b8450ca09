"""Stable-Baselines3's own env checker on every registered cvip id (where SB3 is installed).

SB3 is not a dependency of the package (the optional ``sb3`` extra); without it these
tests skip. ``check_env`` warns (``UserWarning``) where an env departs from what SB3's
algorithms assume (float64 spaces, unbounded boxes, a wrong ``reset`` signature, ...);
here every such warning is a failure.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import pytest

import envs  # noqa: F401  (registers the ids)
from envs.tasks import TASKS

env_checker = pytest.importorskip("stable_baselines3.common.env_checker")

IDS = ["cvip/Isolation-v0", *TASKS]


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env_passes_without_warnings(env_id):
    # Short episodes: the checker steps a few times and resets; the env itself is the same.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # v0 is kept, but out of date
        env = gym.make(env_id, duration=0.1, max_episode_steps=100)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env_checker.check_env(env, warn=True, skip_render_check=True)
    sb3 = [str(w.message) for w in caught if "stable_baselines3" in (w.filename or "")]
    assert not sb3, sb3
    env.close()


def test_sb3_trains_and_predicts_in_the_action_space():
    # The README's example in small: PPO steps the env through SB3's vector wrapper.
    from stable_baselines3 import PPO

    env = gym.make("cvip/Isolation-v1", duration=0.1, max_episode_steps=100)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=64)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(env.action_space.dtype))
    env.step(action)


def test_the_readme_example_runs(capsys):
    # The README's SB3 snippet (the ```py block), with fewer training steps.
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    (code,) = re.findall(r"^```py\n(.*?)^```", readme, flags=re.S | re.M)
    assert "TOTAL_TIMESTEPS = 5000" in code
    code = code.replace("TOTAL_TIMESTEPS = 5000", "TOTAL_TIMESTEPS = 1000")
    exec(compile(code, "README.md SB3 snippet", "exec"), {})
    out = capsys.readouterr().out
    for name in ("PPO", "IFF", "zero"):
        assert re.search(rf"^{name} +-?\d+$", out, flags=re.M), out
