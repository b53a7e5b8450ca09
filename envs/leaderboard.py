"""The baseline leaderboard of the task family: task x controller, scored over seeds.

Every task of :data:`envs.tasks.TASKS` (default) is run with every controller of
:data:`CONTROLLERS` (doing nothing, and the baselines of :mod:`envs.baselines`: IFF, the
Wiener filter verified on a randomised task's plant range, the nominal Wiener filter that
is not, and the cautious Wiener filter) for
the same seeds, so within a task each controller meets the same disturbance record and,
on a randomised task, the same plant variant (common random numbers: the differences
between controllers are not seed noise).

Score
-----
The episode score is the mean reward per step over the episode's scored part (reward
``reward_poi + reward_ctrl``, :class:`envs.isolation.IsolationEnv`): ``-1`` is the
uncontrolled platform's stationary weighted POI power (the reward scale), so higher is
better. An episode starts from rest under an already stationary disturbance, so its
first ``settle`` seconds (:data:`DEFAULT_SETTLE`) are run with the controller acting but
not scored; even so the scored half second is not a stationary average (the cold plate's
envelope), so compare with the zero-action column rather than with ``-1``.
The mean, not the return, so that an episode cut short by a runaway does not score
better for having fewer steps. A table cell is the mean and the sample standard
deviation over the seeds.

Instability
-----------
An episode counts as *unstable* when either

- the env terminated it (a stack over its stroke, or the simulation ran away:
  ``|qpos - qpos_eq| > max_excursion`` or NaN), or
- the controller's own state overflowed (a non-finite action: an IMC controller is often
  unstable itself, and with its commands clipped the plant stays bounded while the
  controller winds up), which also ends the episode, or
- the linear loop of the controller with the *episode's* plant (the drawn payload,
  roving mass and table, :func:`cvip_sim.sim.linearize.linearize` with the signal chain)
  has a pole on or outside the unit circle (spectral radius ``>= 1``,
  :func:`envs.baselines.loop_spectral_radius`).

The second criterion catches a design that diverges slowly: a loop pole at
``|z| = 1.0005`` needs several seconds to leave the runaway bound, longer than a short
episode. The saturation of the stacks is not a criterion: the baselines clip to the
action range and a clipped but bounded episode is scored as it is.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = [
    "CONTROLLERS",
    "DEFAULT_DURATION",
    "DEFAULT_SEEDS",
    "DEFAULT_SETTLE",
    "Cell",
    "EpisodeScore",
    "Leaderboard",
    "default_tasks",
    "render_text",
    "run_leaderboard",
]

#: Controllers of the table, in column order: ``"zero"`` (action 0) and the baselines.
CONTROLLERS: tuple[str, ...] = ("zero", "iff", "wiener", "nominal_wiener", "cautious_wiener")
#: Column headings of :func:`render_text`.
LABELS: dict[str, str] = {
    "zero": "zero action",
    "iff": "IFF",
    "wiener": "Wiener",
    "nominal_wiener": "nominal Wiener",
    "cautious_wiener": "cautious Wiener",
}
#: Default seeds (``cvip-sim env-bench``): three per cell.
DEFAULT_SEEDS: tuple[int, ...] = (0, 1, 2)
#: Default fixed-payload rows of each randomised task (:func:`run_leaderboard`).
DEFAULT_EXTREMES: tuple[float, ...] = (0.8, 1.2)
#: Default scored part of an episode, s (500 steps at 1 kHz): with :data:`DEFAULT_SETTLE`
#: the default table (16 rows x 5 controllers x 3 seeds, the nominal Wiener's episodes
#: copied where it is the Wiener design) runs in 131 s from a cold design cache on this
#: machine (designs 82 s, episodes 44 s).
DEFAULT_DURATION: float = 0.5
#: Default unscored start of an episode, s. An episode starts from rest while the
#: disturbance is already stationary, so the platform rings up first: zero action on
#: ``cvip/IsolationColdPlate-v1`` (seed 0) gives a mean reward per step of -186 over the
#: first 0.1 s, -7.1 over 0.1-0.25 s, -3.4 over 0.25-0.5 s, -1.6 over 0.5-2 s and -1.0
#: over 2-4 s (the cold plate's envelope modulates it); the shaker noise -1.7, -1.1, -1.2,
#: -1.1/-1.0, -1.0. Scored from the start, the cold-plate rows measured this start-up
#: (-47 for zero action) rather than isolation.
DEFAULT_SETTLE: float = 0.5


def default_tasks() -> tuple[str, ...]:
    """Every registered task of the v1 family (:data:`envs.tasks.TASKS`), in table order."""
    from envs.tasks import TASKS

    return tuple(TASKS)


@dataclass(frozen=True)
class EpisodeScore:
    """One episode of one controller on one task.

    Attributes
    ----------
    task, controller : str
        Row label (the Gymnasium id, with `` x0.8`` for a fixed-payload row, see
        :func:`run_leaderboard`) and :data:`CONTROLLERS` name.
    seed : int
        The reset seed.
    score : float
        Mean reward per step (module docstring).
    steps : int
        Steps taken (fewer than the episode length when it terminated).
    terminated : bool
        The env ended the episode (runaway or over-stroke).
    diverged : bool
        The controller's action went non-finite (its state overflowed); episode ended.
    loop_radius : float
        Spectral radius of the linear loop on the episode's plant; NaN for zero action.
    variant : dict or None
        The episode's plant variant (``payload_scale``, ``roving_mass``, ``table``) on a
        randomised task, else ``None``.
    """

    task: str
    controller: str
    seed: int
    score: float
    steps: int
    terminated: bool
    diverged: bool
    loop_radius: float
    variant: dict[str, Any] | None

    @property
    def unstable(self) -> bool:
        """Terminated, diverged, or a linear loop pole on or outside the unit circle."""
        return (
            self.terminated
            or self.diverged
            or (not math.isnan(self.loop_radius) and self.loop_radius >= 1)
        )


@dataclass(frozen=True)
class Cell:
    """A table cell: ``n`` episodes of one controller on one task.

    Attributes
    ----------
    mean, spread : float
        Mean and sample standard deviation (``ddof=1``; 0 for one seed) of the scores.
    n, unstable : int
        Episodes, and how many of them were unstable (module docstring).
    """

    task: str
    controller: str
    mean: float
    spread: float
    n: int
    unstable: int


@dataclass(frozen=True)
class Leaderboard:
    """The measured table (:func:`run_leaderboard`).

    Attributes
    ----------
    tasks, controllers : tuple of str
        Row labels (task ids, and the fixed-payload rows ``"<id> x0.8"``) and columns.
    seeds : tuple of int
    duration : float
        Scored part of each episode, s.
    episodes : tuple of EpisodeScore
    design_seconds, episode_seconds, radius_seconds : float
        Wall time spent designing the baselines, running the episodes, and linearising
        the episodes' plants for the loop radius (not part of ``episode_seconds``).
    settle : float
        Unscored start of each episode, s (:func:`run_leaderboard`).
    """

    tasks: tuple[str, ...]
    controllers: tuple[str, ...]
    seeds: tuple[int, ...]
    duration: float
    episodes: tuple[EpisodeScore, ...]
    design_seconds: float
    episode_seconds: float
    radius_seconds: float = 0.0
    settle: float = 0.0

    def cell(self, task: str, controller: str) -> Cell:
        """The cell of ``task`` x ``controller`` (KeyError naming them if absent)."""
        eps = [e for e in self.episodes if e.task == task and e.controller == controller]
        if not eps:
            raise KeyError(f"no episodes of controller {controller!r} on task {task!r}")
        scores = np.array([e.score for e in eps])
        spread = float(np.std(scores, ddof=1)) if len(scores) > 1 else 0.0
        return Cell(
            task,
            controller,
            float(np.mean(scores)),
            spread,
            len(eps),
            sum(e.unstable for e in eps),
        )

    def beats_zero(self, controller: str) -> dict[str, bool]:
        """Per task: the controller's mean score is above zero action's."""
        return {t: self.cell(t, controller).mean > self.cell(t, "zero").mean for t in self.tasks}

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready form: settings, the cells and every episode."""
        return {
            "tasks": list(self.tasks),
            "controllers": list(self.controllers),
            "seeds": list(self.seeds),
            "duration": self.duration,
            "settle": self.settle,
            "design_seconds": self.design_seconds,
            "episode_seconds": self.episode_seconds,
            "radius_seconds": self.radius_seconds,
            "cells": [asdict(self.cell(t, c)) for t in self.tasks for c in self.controllers],
            "episodes": [{**asdict(e), "unstable": e.unstable} for e in self.episodes],
        }


def _run_episode(
    env, policy, seed: int, options, settle_steps: int = 0
) -> tuple[float, int, bool, bool]:
    """Mean reward per step after the first ``settle_steps``, steps, terminated, diverged
    (non-finite action). An episode that ends while settling is scored on all its steps."""
    obs, _ = env.reset(seed=seed, options=options)
    if policy is not None:
        policy.reset()
    zero = np.zeros(env.action_space.shape, env.action_space.dtype)
    rewards: list[float] = []

    def score() -> float:
        kept = rewards[settle_steps:] or rewards
        return sum(kept) / max(len(kept), 1)

    # A diverging controller overflows before its action goes non-finite: expected here.
    with np.errstate(over="ignore", invalid="ignore"):
        while True:
            a = zero if policy is None else policy(obs)
            if not np.all(np.isfinite(a)):
                return score(), len(rewards), False, True
            obs, r, term, trunc, _ = env.step(a)
            rewards.append(float(r))
            if term or trunc:
                return score(), len(rewards), bool(term), False


def _same(a, b) -> bool:
    """Whether two baseline policies run the same controller (matrices and sample time)."""
    ka, kb = a.controller, b.controller
    if ka is kb:
        return True
    mats = ((ka.A, kb.A), (ka.B, kb.B), (ka.C, kb.C), (ka.D, kb.D))
    return ka.dt == kb.dt and all(np.array_equal(x, y) for x, y in mats)


def run_leaderboard(
    tasks: Sequence[str] | None = None,
    controllers: Sequence[str] = CONTROLLERS,
    seeds: Sequence[int] = DEFAULT_SEEDS,
    *,
    duration: float = DEFAULT_DURATION,
    settle: float = DEFAULT_SETTLE,
    extremes: Sequence[float] = DEFAULT_EXTREMES,
    design_cache: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> Leaderboard:
    """Score every controller on every task over ``seeds`` (module docstring).

    Parameters
    ----------
    tasks : sequence of str, optional
        Registered ids; default :func:`default_tasks`.
    controllers : sequence of str
        Names from :data:`CONTROLLERS`.
    seeds : sequence of int
        Reset seeds, the same for every controller.
    duration : float
        Scored part of the episode, s (``> 0``; ``round(duration * 1000)`` steps).
    settle : float
        Steps run before the scored part, s (``>= 0``): the episode is ``settle +
        duration`` long, the controller acts throughout, the stability criteria cover
        all of it, and the score is the mean reward over the last ``duration``
        (:data:`DEFAULT_SETTLE`).
    extremes : sequence of float
        Payload factors of extra rows for every randomised task: the task with
        ``reset(options={"payload_scale": p, "roving_mass": 0.0, "table": "tightened"})``,
        labelled ``"<id> x<p>"``. The random draws seldom reach the ends of the payload
        range, where a nominal design is most likely to go unstable; these rows put
        every seed there.
    design_cache : path-like, optional
        Directory of the on-disk design cache (:func:`envs.baselines.design_for`);
        ``None`` designs in the process only.
    progress : callable, optional
        Called with one line of text per design and per task.

    Returns
    -------
    Leaderboard
        A column whose controller equals an earlier column's on a task (the nominal
        Wiener filter on a task that does not randomise: the Wiener filter itself) is not
        run again; its episodes are that column's, relabelled (an episode is a function
        of the task, the seed, the options and the controller).

    Raises
    ------
    ValueError
        Unknown controller or task, empty seeds, non-integer seeds, or a bad duration or
        settle time.
    """
    import gymnasium as gym

    import envs  # noqa: F401  (registers the ids)
    from envs import baselines

    tasks = default_tasks() if tasks is None else tuple(tasks)
    controllers = tuple(controllers)
    seeds = tuple(seeds)
    bad = [c for c in controllers if c not in CONTROLLERS]
    if bad or not controllers:
        raise ValueError(f"controllers must be a non-empty subset of {CONTROLLERS}, got {bad}")
    unknown = [t for t in tasks if t not in gym.registry]
    if unknown or not tasks:
        raise ValueError(f"tasks must be registered ids (see envs.tasks.TASKS), got {unknown}")
    if not seeds or not all(isinstance(s, (int, np.integer)) and s >= 0 for s in seeds):
        raise ValueError(f"seeds must be a non-empty sequence of ints >= 0, got {seeds!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be finite and > 0 s, got {duration!r}")
    if not (math.isfinite(settle) and settle >= 0):
        raise ValueError(f"settle must be finite and >= 0 s, got {settle!r}")
    extremes = tuple(extremes)
    if not all(isinstance(p, (int, float)) and math.isfinite(p) and p > 0 for p in extremes):
        raise ValueError(f"extremes must be payload factors > 0, got {extremes!r}")
    say = progress or (lambda _line: None)
    steps = max(1, round(duration * 1000))
    settle_steps = round(settle * 1000)
    episodes: list[EpisodeScore] = []
    design_s = episode_s = radius_s = 0.0
    rows: list[str] = []
    for task in tasks:
        total = settle_steps + steps
        env = gym.make(task, duration=total / 1000, max_episode_steps=total)
        policies = {}
        for name in controllers:
            if name == "zero":
                policies[name] = None
                continue
            t0 = time.perf_counter()
            policies[name] = getattr(baselines, name)(env, cache_dir=design_cache)
            dt = time.perf_counter() - t0
            design_s += dt
            say(f"{task}: {name} designed in {dt:.1f} s")
        # A baseline whose design equals an earlier column's (the nominal Wiener where the
        # task does not randomise, or where the verified one stopped at the nominal
        # design) meets the same seeds and variants: its episodes are that column's.
        same: dict[str, str] = {}
        for name, policy in policies.items():
            for other in policies:
                if other == name:
                    break
                theirs = policies[other]
                if policy is not None and theirs is not None and _same(policy, theirs):
                    same[name] = other
                    break
        setups: list[tuple[str, dict | None]] = [(task, None)]
        if getattr(env.unwrapped, "randomisation", None) is not None:
            setups += [
                (f"{task} x{p:g}", {"payload_scale": p, "roving_mass": 0.0, "table": "tightened"})
                for p in extremes
            ]
        t0, r0 = time.perf_counter(), radius_s
        for row, options in setups:
            rows.append(row)
            for name, policy in policies.items():
                if name in same:
                    episodes += [
                        dataclasses.replace(e, controller=name)
                        for e in episodes
                        if e.task == row and e.controller == same[name]
                    ]
                    continue
                for seed in seeds:
                    score, n, term, div = _run_episode(
                        env, policy, int(seed), options, settle_steps
                    )
                    variant = getattr(env.unwrapped, "variant", None)
                    radius = math.nan
                    if policy is not None:
                        # Memoised per plant and controller content: a variant is
                        # linearised once for every controller and task that meets it.
                        t1 = time.perf_counter()
                        radius = baselines.loop_spectral_radius(
                            env.unwrapped.plant, policy.controller
                        )
                        radius_s += time.perf_counter() - t1
                    episodes.append(
                        EpisodeScore(
                            row,
                            name,
                            int(seed),
                            score,
                            n,
                            term,
                            div,
                            float(radius),
                            None if variant is None else variant.as_dict(),
                        )
                    )
        dt = time.perf_counter() - t0 - (radius_s - r0)
        episode_s += dt
        say(
            f"{task}: {len(setups) * len(policies) * len(seeds)} episodes in {dt:.1f} s, "
            f"loop radii {radius_s - r0:.1f} s"
        )
        env.close()
    return Leaderboard(
        tuple(rows),
        controllers,
        seeds,
        steps / 1000,
        tuple(episodes),
        design_s,
        episode_s,
        radius_s,
        settle_steps / 1000,
    )


def render_text(board: Leaderboard) -> str:
    """The leaderboard as a text table: ``mean +- spread`` per cell, unstable episodes marked.

    A cell reads ``-1234 +- 56`` and, where episodes were unstable, ``[k/n unstable]``.
    Below the table: which baselines beat zero action on every task, the unstable counts
    per controller, and the wall times.
    """
    cols = board.controllers
    width = max(len(t) for t in board.tasks)
    cells = {(t, c): board.cell(t, c) for t in board.tasks for c in cols}
    text = {}
    for (t, c), cell in cells.items():
        s = f"{cell.mean:.3f} +- {cell.spread:.3f}"
        if cell.unstable:
            s += f" [{cell.unstable}/{cell.n} unstable]"
        text[t, c] = s
    colw = {c: max(len(LABELS[c]), *(len(text[t, c]) for t in board.tasks)) for c in cols}
    head = "  ".join([f"{'task':<{width}}", *(f"{LABELS[c]:>{colw[c]}}" for c in cols)])
    lines = [
        f"Mean reward per step over seeds {list(board.seeds)}, the last {board.duration:g} s "
        f"of {board.settle + board.duration:g} s episodes (higher is better; the zero-action "
        "column is the uncontrolled platform)",
        head,
        "-" * len(head),
    ]
    for t in board.tasks:
        lines.append("  ".join([f"{t:<{width}}", *(f"{text[t, c]:>{colw[c]}}" for c in cols)]))
    lines.append("")
    if "zero" in cols:
        for c in cols:
            if c == "zero":
                continue
            won = board.beats_zero(c)
            lines.append(
                f"{LABELS[c]} beats zero action on {sum(won.values())}/{len(won)} tasks"
                + ("" if all(won.values()) else f" (not: {[t for t, w in won.items() if not w]})")
            )
    for c in cols:
        n = sum(cells[t, c].unstable for t in board.tasks)
        total = sum(cells[t, c].n for t in board.tasks)
        lines.append(f"{LABELS[c]}: {n}/{total} episodes unstable")
    lines.append(
        "unstable = terminated by the env, controller state overflowed, or a linear-loop "
        "pole |z| >= 1 on the episode's plant"
    )
    lines.append(
        f"design {board.design_seconds:.1f} s, episodes {board.episode_seconds:.1f} s, "
        f"loop radii {board.radius_seconds:.1f} s"
    )
    return "\n".join(lines)
