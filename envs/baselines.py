"""Baseline policies one line away: ``iff(env)``, ``wiener(env)``, ``cautious_wiener(env)``.

Each returns a :class:`BaselinePolicy`: the recipe of
:func:`cvip_sim.control.design.design_controller` (``"iff"``, ``"wiener"``,
``"cautious"``; thesis 3: IFF, the nominal Wiener filter of Eqs. 3-3 .. 3-9 and the cautious
Wiener filter of Eq. 3-19) designed for the env's plant and disturbance, run in the env loop
by :class:`envs.policy.StateSpacePolicy` (volts / ``env.unwrapped.core.voltage_scale`` =
action).

Which plant
-----------
The design plant is the env's *nominal* plant: ``env.unwrapped._nominal`` for a task of the
``cvip/...-v1`` family (the plant passed to or built by the constructor: payload x1.0, no
roving mass, the constructor's table), ``env.unwrapped.plant`` for ``cvip/Isolation-v0``.
A randomised task's episode variant is never used: a design does not know the payload it
meets (thesis 3), which is what the randomised tasks test. The linear model is
:func:`cvip_sim.sim.linearize.linearize` of that plant (signal chain included), the
measurement noise :func:`cvip_sim.control.design.sensor_noise_model` of it (zero for
ideal sensors), the disturbance model ``C_vc`` the env's own shaping filter
(``core.disturbance.shaping``: the band-pass of the shaker noise, or the cold-plate
``C_vc``), and the cautious variants the nominal plant with payload x0.8 and x1.2.

Designs are memoised per content (plant parameters, table, chain, disturbance filter)
for the process (:func:`functools.lru_cache`, 16 entries): a Wiener design takes seconds.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from typing import Any

import control
import numpy as np

from envs.policy import StateSpacePolicy

__all__ = ["BASELINES", "BaselinePolicy", "cautious_wiener", "design_for", "iff", "wiener"]

#: Baseline name -> :func:`cvip_sim.control.design.design_controller` kind.
BASELINES: dict[str, str] = {"iff": "iff", "wiener": "wiener", "cautious_wiener": "cautious"}
#: Payload-mass factors of the cautious design's variants (thesis 3: -20 % .. +20 %).
CAUTIOUS_PAYLOADS: tuple[float, float] = (0.8, 1.2)


class _DesignKey:
    """A hashable handle on (plant, disturbance filter): equal when their contents are.

    ``lru_cache`` keys on it; the objects ride along so the cached function can design.
    """

    def __init__(self, plant, shaping: tuple[np.ndarray, ...]) -> None:
        self.plant = plant
        self.shaping = shaping
        h = hashlib.sha256()
        parts = (plant.params, plant.table, plant.roving_position, plant.chain)
        h.update(repr(parts).encode())
        h.update(repr(float(plant.control_rate)).encode())
        for m in shaping:
            m = np.ascontiguousarray(m, dtype=float)
            h.update(repr(m.shape).encode())
            h.update(m.tobytes())
        self._digest = h.hexdigest()

    def __hash__(self) -> int:
        return hash(self._digest)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _DesignKey) and other._digest == self._digest


def _nominal_plant(env: Any):
    """The plant a baseline is designed for (module docstring): never an episode variant."""
    core = getattr(env.unwrapped, "core", None)
    if core is None or not hasattr(core, "voltage_scale"):
        raise TypeError(
            f"env must be a cvip isolation env (cvip/Isolation-v0 or a cvip/...-v1 task), "
            f"got {type(env.unwrapped).__name__}"
        )
    return getattr(env.unwrapped, "_nominal", env.unwrapped.plant)


def _disturbance_model(shaping: tuple[np.ndarray, ...], dt: float) -> control.StateSpace:
    """The env's shaping filter as ``C_vc``: unit white noise to ``vc_1..3`` (A)."""
    from cvip_sim.control.ports import VOICE_COIL_NAMES

    a, b, c, d = shaping
    return control.ss(
        a,
        b,
        c,
        d,
        dt,
        inputs=[f"s{i + 1}" for i in range(b.shape[1])],
        outputs=list(VOICE_COIL_NAMES),
    )


@lru_cache(maxsize=16)
def _design(kind: str, key: _DesignKey) -> control.StateSpace:
    from cvip_sim.control.design import (
        design_controller,
        linear_outputs,
        payload_variant,
        sensor_noise_model,
    )
    from cvip_sim.sim.linearize import linearize
    from cvip_sim.sim.plant import Plant

    plant = key.plant
    lin = linearize(plant, outputs=linear_outputs())
    if kind == "iff":
        return design_controller("iff", lin)
    variants = []
    if kind == "cautious":
        if plant.table is None:
            raise ValueError(
                "cautious_wiener needs a plant built by Plant(...) (its payload variants are "
                "rebuilt from the parameters), not Plant.from_model"
            )
        for scale in CAUTIOUS_PAYLOADS:
            varied = Plant(
                payload_variant(plant.params, scale),
                table=plant.table,
                roving_position=plant.roving_position,
                chain=plant.chain,
            )
            variants.append(linearize(varied, outputs=linear_outputs()))
    return design_controller(
        kind,
        lin,
        _disturbance_model(key.shaping, float(lin.dt)),
        variants=variants,
        noise_model=sensor_noise_model(plant),
    )


def design_for(env: Any, kind: str) -> control.StateSpace:
    """The discrete controller ``kind`` (``"iff"``, ``"wiener"``, ``"cautious"``) for ``env``.

    Parameters
    ----------
    env : gymnasium.Env
        ``cvip/Isolation-v0`` or a ``cvip/...-v1`` task (wrapped or not).
    kind : str
        A :func:`cvip_sim.control.design.design_controller` kind.

    Returns
    -------
    control.StateSpace
        From ``piezo_1..3`` (V) to ``pz_1..3`` (V) at the env's control period; memoised
        per plant and disturbance content (module docstring).

    Raises
    ------
    ValueError
        Unknown ``kind``.
    TypeError
        ``env`` is not a cvip isolation env.
    """
    if kind not in BASELINES.values():
        raise ValueError(f"kind must be one of {sorted(set(BASELINES.values()))}, got {kind!r}")
    plant = _nominal_plant(env)
    shaping = env.unwrapped.core.disturbance.shaping(plant.control_rate)
    return _design(kind, _DesignKey(plant, tuple(np.asarray(m, float) for m in shaping)))


class BaselinePolicy(StateSpacePolicy):
    """A designed controller as an env policy: observation in, action of ``env.action_space``.

    :class:`envs.policy.StateSpacePolicy` with the env's voltage scale and control period,
    clipping on (the stacks saturate; the designs keep their commands six standard
    deviations inside 40 V, so clipping is rare), actions cast to the action space's
    dtype (float32 for the v1 tasks) and padded with zero voice-coil actions for a
    ``coil_action`` task. A ``Dict`` observation is read at its ``"piezo"`` entry.

    Parameters
    ----------
    controller : control.StateSpace
        As for :class:`~envs.policy.StateSpacePolicy`.
    env : gymnasium.Env
        The env it will act in (its scale, period and action space are read once).
    name : str
        The baseline's name (``"iff"``, ``"wiener"``, ``"cautious_wiener"``).
    """

    def __init__(self, controller: control.StateSpace, env: Any, name: str) -> None:
        core = env.unwrapped.core
        super().__init__(controller, voltage_scale=core.voltage_scale, dt=env.unwrapped.dt)
        self.clip = True
        self.name = name
        space = env.action_space
        self.dtype = np.dtype(space.dtype)
        self._extra = int(space.shape[0]) - 3

    def __call__(self, observation: Any) -> np.ndarray:
        """Advance one sample; the env action (float in ``[-1, 1]``, the space's dtype)."""
        if isinstance(observation, dict):
            observation = observation["piezo"]
        a = super().__call__(observation)
        if self._extra:
            a = np.concatenate([a, np.zeros(self._extra)])
        return a.astype(self.dtype)


def iff(env: Any) -> BaselinePolicy:
    """Integral force feedback designed for ``env``'s nominal plant (thesis 3-2, leaky IFF).

    See :func:`design_for` and the module docstring for the plant it is designed on.
    """
    return BaselinePolicy(design_for(env, "iff"), env, "iff")


def wiener(env: Any) -> BaselinePolicy:
    """The nominal Wiener filter (thesis Eqs. 3-3 .. 3-9) for ``env``'s nominal plant and
    disturbance (a few seconds to design, memoised)."""
    return BaselinePolicy(design_for(env, "wiener"), env, "wiener")


def cautious_wiener(env: Any) -> BaselinePolicy:
    """The cautious Wiener filter (thesis Eq. 3-19, ``rho_pa = 1``) for ``env``'s nominal
    plant, its uncertainty from payload mass x0.8 and x1.2 (:data:`CAUTIOUS_PAYLOADS`).

    Measured on ``cvip/Isolation-v1``'s shaker noise: stable at payload x0.9 .. x1.2
    (linear loop spectral radius 0.99937) but not at x0.8 (1.090; it diverges in the
    env), so ``rho_pa = 1`` does not buy the -20 % the design was given.
    """
    return BaselinePolicy(design_for(env, "cautious"), env, "cautious_wiener")
