"""``cvip-sim env-bench`` and :mod:`envs.leaderboard`: the baseline table and its counts.

Short episodes (0.05-0.1 s) and IFF only, whose design takes about a second: what is
tested is the table's bookkeeping, the instability counting and the command, not the
scores (those are measured by the command itself, see the report in the module).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys

import control
import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the ids)
from cvip_sim.cli import COMMAND_MODULES, main, plugin_modules
from envs import baselines, leaderboard
from envs.leaderboard import EpisodeScore, render_text, run_leaderboard

RANDOMISED = "cvip/IsolationRandomised-v1"


@pytest.fixture(scope="module")
def board():
    return run_leaderboard(
        [RANDOMISED], ("zero", "iff"), (0, 1), duration=0.1, settle=0.05, extremes=(0.8,)
    )


def test_every_row_controller_and_seed_is_scored(board):
    assert board.tasks == (RANDOMISED, f"{RANDOMISED} x0.8")
    assert len(board.episodes) == 2 * 2 * 2
    for e in board.episodes:
        assert e.steps == 150 and not e.terminated and not e.diverged  # settle + scored
        assert np.isfinite(e.score) and e.score < 0  # mean reward per step
    cell = board.cell(RANDOMISED, "iff")
    scores = [e.score for e in board.episodes if e.task == RANDOMISED and e.controller == "iff"]
    assert cell.n == 2 and cell.mean == pytest.approx(np.mean(scores))
    assert cell.spread == pytest.approx(np.std(scores, ddof=1))


def test_controllers_meet_the_same_plant_variant_per_seed(board):
    # Common random numbers: the draw depends on the seed, not on the controller.
    by = {(e.task, e.controller, e.seed): e for e in board.episodes}
    for seed in (0, 1):
        assert by[RANDOMISED, "zero", seed].variant == by[RANDOMISED, "iff", seed].variant
    assert by[RANDOMISED, "iff", 0].variant != by[RANDOMISED, "iff", 1].variant
    fixed = by[f"{RANDOMISED} x0.8", "iff", 0].variant
    assert fixed == {"payload_scale": 0.8, "roving_mass": 0.0, "table": "tightened"}


def test_loop_radius_is_measured_on_the_episode_plant(board):
    for e in board.episodes:
        if e.controller == "zero":
            assert math.isnan(e.loop_radius) and not e.unstable
        else:
            assert 0.0 < e.loop_radius < 1.0 and not e.unstable


def test_instability_is_termination_divergence_or_a_loop_pole_outside_the_unit_circle():
    base = dict(task="t", controller="iff", seed=0, score=-1.0, steps=10, variant=None)
    calm = dict(terminated=False, diverged=False)
    assert not EpisodeScore(**calm, loop_radius=0.999, **base).unstable
    assert EpisodeScore(**calm, loop_radius=1.001, **base).unstable
    assert EpisodeScore(terminated=True, diverged=False, loop_radius=0.5, **base).unstable
    assert EpisodeScore(terminated=False, diverged=True, loop_radius=0.5, **base).unstable
    assert EpisodeScore(terminated=True, diverged=False, loop_radius=math.nan, **base).unstable


class _WindUp:
    """A policy whose state overflows after a few steps (an unstable controller, clipped)."""

    def __init__(self, env):
        self.shape, self.dtype, self.k = env.action_space.shape, env.action_space.dtype, 0

    def reset(self):
        self.k = 0

    def __call__(self, obs):
        self.k += 1
        return np.full(self.shape, np.nan if self.k > 5 else 0.5, self.dtype)


def test_a_controller_that_overflows_ends_the_episode_as_diverged():
    env = gym.make("cvip/Isolation-v1", duration=0.05, max_episode_steps=50)
    score, steps, term, diverged = leaderboard._run_episode(env, _WindUp(env), 0, None)
    assert (steps, term, diverged) == (5, False, True)
    assert np.isfinite(score) and score < 0  # mean reward of the steps taken


def test_the_score_leaves_out_the_settling_start():
    # From rest the platform rings up under the disturbance: the cold plate's zero action
    # scores -186 per step over the first 0.1 s and -1.6 after 0.5 s (DEFAULT_SETTLE).
    env = gym.make("cvip/IsolationColdPlate-v1", duration=0.05, max_episode_steps=50)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, env.action_space.dtype)
    rewards = [env.step(zero)[1] for _ in range(50)]
    settled, steps, term, div = leaderboard._run_episode(env, None, 0, None, settle_steps=20)
    assert (steps, term, div) == (50, False, False)
    assert settled == pytest.approx(np.mean(rewards[20:]), rel=1e-12)
    whole = leaderboard._run_episode(env, None, 0, None)[0]
    assert whole == pytest.approx(np.mean(rewards), rel=1e-12)
    assert settled > whole  # the start-up transient is what the settling leaves out


def test_loop_spectral_radius_sees_a_destabilising_controller():
    env = gym.make("cvip/Isolation-v1", duration=0.05, max_episode_steps=50)
    plant = env.unwrapped.plant
    ports = dict(inputs=[f"piezo_{i}" for i in (1, 2, 3)], outputs=[f"pz_{i}" for i in (1, 2, 3)])
    ok = baselines.loop_spectral_radius(
        plant, control.ss([], [], [], np.zeros((3, 3)), 1e-3, **ports)
    )
    assert ok < 1.0
    # Positive feedback of the piezo sensor voltage with a large gain pushes a pole out.
    bad = baselines.loop_spectral_radius(
        plant, control.ss([], [], [], 1e4 * np.eye(3), 1e-3, **ports)
    )
    assert bad > 1.0


def test_text_table_and_json(board):
    text = render_text(board)
    assert f"{RANDOMISED} x0.8" in text and "IFF" in text and "zero action" in text
    assert "IFF beats zero action on" in text
    assert "episodes unstable" in text
    d = json.loads(json.dumps(board.to_dict()))
    assert len(d["episodes"]) == 8 and len(d["cells"]) == 4
    assert (d["duration"], d["settle"]) == (0.1, 0.05)
    assert "the last 0.1 s of 0.15 s episodes" in text
    assert {c["controller"] for c in d["cells"]} == {"zero", "iff"}


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="controllers"):
        run_leaderboard([RANDOMISED], ("zero", "lqg"), (0,))
    with pytest.raises(ValueError, match="tasks"):
        run_leaderboard(["cvip/Nope-v1"], ("zero",), (0,))
    with pytest.raises(ValueError, match="seeds"):
        run_leaderboard([RANDOMISED], ("zero",), ())
    with pytest.raises(ValueError, match="duration"):
        run_leaderboard([RANDOMISED], ("zero",), (0,), duration=0.0)
    with pytest.raises(ValueError, match="settle"):
        run_leaderboard([RANDOMISED], ("zero",), (0,), settle=-0.1)


def test_command_prints_the_table_and_writes_json_and_the_design_cache(tmp_path, capsys):
    out = tmp_path / "board.json"
    cache = tmp_path / "designs"
    argv = [
        "env-bench",
        "--tasks",
        "cvip/Isolation-v1",
        "--controllers",
        "zero",
        "iff",
        "--seeds",
        "0",
        "--duration",
        "0.05",
        "--settle",
        "0.02",
        "--json",
        str(out),
        "--design-cache",
        str(cache),
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "cvip/Isolation-v1" in text and "IFF beats zero action on" in text
    d = json.loads(out.read_text())
    assert d["tasks"] == ["cvip/Isolation-v1"] and len(d["episodes"]) == 2
    assert d["settle"] == 0.02 and all(e["steps"] == 70 for e in d["episodes"])
    files = list(cache.glob("iff-*.npz"))
    assert len(files) == 1
    # A second run loads the design from disk: same episodes, bit for bit.
    assert main([*argv[:-4], "--json", "-", "--design-cache", str(cache)]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["episodes"] == d["episodes"]


def test_the_command_comes_from_the_entry_point_group_not_from_cvip_sim_cli():
    # cvip_sim.cli never names envs (tests/test_layout.py checks its imports; here its
    # module list): envs adds env-bench through the entry-point group.
    assert not any(name.startswith("envs") for name in COMMAND_MODULES)
    assert "envs.cli_bench" in plugin_modules()


def test_command_input_error_is_one_line(capsys):
    argv = ["env-bench", "--tasks", "cvip/Nope-v1", "--controllers", "zero", "--no-design-cache"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cvip-sim env-bench: error: tasks must be")


def test_each_plant_variant_is_linearised_once_for_every_task_and_controller(monkeypatch):
    # The x0.8 row of two randomised tasks is one plant, met by IFF on both; so is each
    # seed's draw when both tasks draw it. Linearised once each (and the design plant).
    import cvip_sim.sim.linearize as lz

    other = "cvip/IsolationFeedforwardRandomised-v1"
    for t in (RANDOMISED, other):  # build (and calibrate) the tasks before counting
        gym.make(t, duration=0.01, max_episode_steps=10).close()
    baselines._linear_memo.cache_clear()
    baselines._radius_memo.cache_clear()
    baselines._design.cache_clear()
    calls = []
    real = lz.linearize

    def counted(plant, **kw):
        # Only the baselines' linearisations (the env's construction makes its own).
        calls.append(sys._getframe(1).f_globals["__name__"])
        return real(plant, **kw)

    monkeypatch.setattr(lz, "linearize", counted)
    b = run_leaderboard(
        [RANDOMISED, other], ("zero", "iff"), (0,), duration=0.01, settle=0.0, extremes=(0.8,)
    )
    met = [e for e in b.episodes if e.controller == "iff"]
    distinct = {tuple(sorted(e.variant.items())) for e in met}
    assert len(met) == 4 and len(distinct) < len(met)
    assert calls.count("envs.baselines") == 1 + len(distinct)


def test_a_column_with_an_earlier_columns_controller_is_not_run_again(monkeypatch):
    # The nominal Wiener on a task that does not randomise is the Wiener design itself:
    # same seeds, same plant, same controller, so its episodes are copied, not re-run.
    monkeypatch.setattr(
        baselines, "wiener", lambda env, cache_dir=None: baselines.iff(env, cache_dir=cache_dir)
    )
    runs = []
    real = leaderboard._run_episode

    def counted(env, policy, *args):
        runs.append(policy)
        return real(env, policy, *args)

    monkeypatch.setattr(leaderboard, "_run_episode", counted)
    b = run_leaderboard(
        [RANDOMISED], ("zero", "iff", "wiener"), (0, 1), duration=0.02, settle=0.0, extremes=(0.8,)
    )
    assert len(runs) == 2 * 2 * 2  # zero and IFF on two rows, two seeds each
    by = {(e.task, e.controller, e.seed): e for e in b.episodes}
    for row in b.tasks:
        for seed in (0, 1):
            copied = by[row, "wiener", seed]
            assert copied == dataclasses.replace(by[row, "iff", seed], controller="wiener")
    assert b.cell(RANDOMISED, "wiener") == dataclasses.replace(
        b.cell(RANDOMISED, "iff"), controller="wiener"
    )
