"""envs.wrappers.RerunRecording: one .rrd per episode with the model, motion and signals."""

from __future__ import annotations

import numpy as np
import pytest
from rerun.chunk import RrdReader

from envs.isolation import IsolationEnv
from envs.wrappers import RerunRecording


def entities(path) -> set[str]:
    return {chunk.entity_path for chunk in RrdReader(path).stream()}


def test_records_each_episode_to_its_own_file(tmp_path):
    env = RerunRecording(IsolationEnv(duration=0.02, reward_scale=0.1), tmp_path)
    for seed in (0, 1):
        env.reset(seed=seed)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(np.array([0.5, 0.0, -0.5]))
            done = term or trunc
    env.close()
    assert [p.name for p in env.paths] == ["episode_0000.rrd", "episode_0001.rrd"]
    found = entities(env.paths[0])
    for fragment in ("inputs", "reference", "ground_truth/poi", "ground_truth/table", "payload"):
        assert any(fragment in e for e in found), (fragment, sorted(found))
    assert not list(tmp_path.glob("*.tmp"))  # atomic writes


def test_every_and_bad_arguments(tmp_path):
    env = RerunRecording(IsolationEnv(duration=0.005, reward_scale=0.1), tmp_path, every=2)
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(5):
            env.step(np.zeros(3))
    env.close()
    assert [p.name for p in env.paths] == ["episode_0000.rrd", "episode_0002.rrd"]
    with pytest.raises(FileNotFoundError):
        RerunRecording(IsolationEnv(duration=0.005, reward_scale=0.1), tmp_path / "missing")
    with pytest.raises(ValueError, match="every"):
        RerunRecording(IsolationEnv(duration=0.005, reward_scale=0.1), tmp_path, every=0)
