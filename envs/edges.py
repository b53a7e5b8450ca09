"""Gymnasium edges of ``cvip/Isolation-v0``: names, ``Dict`` observations, reset options,
pickling.

What the single and the vectorised env share beyond :class:`envs.core.IsolationCore`:

- observation names (dm_control's named access): one name per observation entry and the
  groups of the ``Dict`` observation (``piezo``, ``triad``, ``qpos``, ``qvel``);
- the reset options (:data:`RESET_OPTIONS`), checked once here so that a misspelt key is
  an error naming the known ones, never silently ignored;
- the plant's construction record (:func:`plant_record`, :func:`rebuild_plant`): the
  compiled ``MjModel`` and the parameters pickle, the ``mujoco.rollout.Rollout`` and the
  signal chain's filter closures do not, so an env pickles its construction arguments and
  rebuilds the MuJoCo objects on unpickle.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import control
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from cvip_sim.sim.plant import Plant

__all__ = [
    "RESET_OPTIONS",
    "CoreObservations",
    "check_option_keys",
    "check_reset_options",
    "dict_space",
    "generator_from_state",
    "observation_groups",
    "observation_names",
    "picklable_spec",
    "plant_record",
    "rebuild_plant",
    "split_observation",
    "ss_rebuild",
    "ss_record",
]

#: Reset options: key -> what it does (documented in IsolationEnv's docstring).
RESET_OPTIONS: dict[str, str] = {
    "disturbance_seed": "int: seed of this episode's disturbance record (default: drawn "
    "from the episode seed)",
    "noise_seed": "int: seed of this episode's sensor noise (default: drawn from the "
    "episode seed)",
    "disturbance": "array (steps, 3): coil currents (A) to replay instead of a drawn record",
}


def check_option_keys(options: dict | None) -> dict[str, Any]:
    """``options`` as a dict (empty for None) whose keys are all in :data:`RESET_OPTIONS`.

    Raises
    ------
    ValueError
        A key outside :data:`RESET_OPTIONS`, named with the known keys.
    TypeError
        ``options`` is not a dict.
    """
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
    unknown = sorted(set(options) - set(RESET_OPTIONS), key=str)
    if unknown:
        raise ValueError(
            f"unknown reset option {unknown[0]!r}; known options are {sorted(RESET_OPTIONS)}"
        )
    return dict(options)


def check_reset_options(options: dict | None) -> dict[str, Any]:
    """Validate ``reset(options=...)``: a dict whose keys are in :data:`RESET_OPTIONS`.

    Parameters
    ----------
    options : dict or None
        As passed to ``reset``.

    Returns
    -------
    dict
        The options (empty for None), seeds as Python ints.

    Raises
    ------
    ValueError
        A key outside :data:`RESET_OPTIONS` (named with the known keys), or a seed that is
        not a non-negative int.
    TypeError
        ``options`` is not a dict.
    """
    out = check_option_keys(options)
    for key in ("disturbance_seed", "noise_seed"):
        if key in out:
            value = out[key]
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f"reset option {key!r} must be an int >= 0, got {value!r}")
            out[key] = int(value)
    return out


def observation_groups(observation: str, model: mujoco.MjModel) -> dict[str, list[str]]:
    """The ``Dict`` observation's groups and each group's entry names, in vector order.

    ``piezo`` (``piezo_1..3``, V), ``triad`` (``acc_1_x/y/z``, m/s^2), ``qpos``
    (``qpos_<joint>``, deviation from equilibrium, m or rad) and ``qvel``
    (``qvel_<joint>``); which groups appear follows ``observation``.
    """
    joints = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    if model.nq != model.njnt or model.nv != model.njnt:
        # Only slide and hinge joints have one qpos and one qvel entry each.
        raise ValueError("observation names need one-DOF joints (slide or hinge) only")
    groups = {"piezo": [f"piezo_{i}" for i in (1, 2, 3)]}
    if observation in ("piezo_triad", "full"):
        groups["triad"] = [f"acc_1_{c}" for c in "xyz"]
    if observation == "full":
        groups["qpos"] = [f"qpos_{j}" for j in joints]
        groups["qvel"] = [f"qvel_{j}" for j in joints]
    return groups


def observation_names(groups: dict[str, list[str]]) -> tuple[str, ...]:
    """One name per entry of the flat observation vector."""
    return tuple(name for names in groups.values() for name in names)


def dict_space(groups: dict[str, list[str]], box: spaces.Box) -> spaces.Dict:
    """The ``Dict`` space of the groups, each a slice of the flat ``box``'s bounds."""
    out, k = {}, 0
    for key, names in groups.items():
        m = len(names)
        out[key] = spaces.Box(box.low[k : k + m], box.high[k : k + m], dtype=box.dtype)
        k += m
    return spaces.Dict(out)


def split_observation(groups: dict[str, list[str]], obs: np.ndarray) -> dict[str, np.ndarray]:
    """The flat observation ``(..., n)`` as a dict of its groups (copies, last axis split)."""
    out, k = {}, 0
    for key, names in groups.items():
        m = len(names)
        out[key] = obs[..., k : k + m].copy()
        k += m
    return out


class CoreObservations:
    """What an env over an :class:`envs.core.IsolationCore` (one env or a batch)
    says of its observation: the names of its entries and the observation as returned
    (``dtype``, flat or the ``Dict`` of its groups)."""

    core: Any
    dtype: Any
    dict_observation: bool

    @property
    def observation_names(self) -> tuple[str, ...]:
        """One name per entry of the (flat) observation, e.g. ``piezo_1`` or ``qvel_ring_z``."""
        return self.core.observation_names

    def _out(self, obs: np.ndarray):
        obs = obs.astype(self.dtype)
        return split_observation(self.core.groups, obs) if self.dict_observation else obs


def plant_record(plant: Plant) -> dict[str, Any]:
    """What rebuilds ``plant``: its compiled model and construction parameters (picklable)."""
    return {
        "model": plant.model,
        "params": plant.params,
        "roving_position": plant.roving_position,
        "chain": plant.chain,
        "max_excursion": plant.max_excursion,
        "chunk_steps": plant.chunk_samples * plant.steps_per_sample,
        "overlap_chunks": plant.overlap_chunks,
        "table": plant.table,
    }


def rebuild_plant(record: dict[str, Any]) -> Plant:
    """The plant of :func:`plant_record` again (equilibrium solved anew from the model)."""
    rec = dict(record)
    table = rec.pop("table")
    model = rec.pop("model")
    plant = Plant.from_model(model, **rec)
    plant.table = table
    return plant


def ss_record(sys: control.StateSpace | None) -> dict[str, Any] | None:
    """A picklable record of a ``control.StateSpace`` (its update/output lambdas do not
    pickle): the matrices, ``dt``, the signal labels and the name."""
    if sys is None:
        return None
    return {
        "A": sys.A,
        "B": sys.B,
        "C": sys.C,
        "D": sys.D,
        "dt": sys.dt,
        "inputs": list(sys.input_labels),
        "outputs": list(sys.output_labels),
        "states": list(sys.state_labels),
        "name": sys.name,
    }


def ss_rebuild(record: dict[str, Any] | None) -> control.StateSpace | None:
    """The ``control.StateSpace`` of :func:`ss_record` again."""
    if record is None:
        return None
    r = record
    return control.ss(
        r["A"],
        r["B"],
        r["C"],
        r["D"],
        r["dt"],
        inputs=r["inputs"],
        outputs=r["outputs"],
        states=r["states"],
        name=r["name"],
    )


def generator_from_state(state: dict[str, Any]) -> np.random.Generator:
    """A generator in the bit-generator ``state`` (as ``bit_generator.state`` gives it)."""
    bit = getattr(np.random, state["bit_generator"])()
    bit.state = state
    return np.random.Generator(bit)


def picklable_spec(spec: EnvSpec | None) -> EnvSpec | None:
    """``spec`` without a ``plant`` argument (a Plant does not pickle; its record does)."""
    if spec is None or "plant" not in spec.kwargs:
        return spec
    return dataclasses.replace(spec, kwargs={k: v for k, v in spec.kwargs.items() if k != "plant"})
