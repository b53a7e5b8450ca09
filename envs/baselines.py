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

The cautious recipe is made robust to the randomised range by verification: the thesis'
uncertainty model (Eqs. 3-12 .. 3-15, second moments of ``P_k - P_bar`` over the payload
variants) with ``rho_pa = 1`` does not by itself keep the loop stable at payload x0.8, so
the design is repeated with a smaller piezo command budget (a larger control-effort
weight, :data:`CAUTIOUS_COMMAND_BUDGETS`) until its linear loop is stable on every plant
of the randomisation's range (payload x0.8 .. x1.2 in steps of 0.05, both tables, no and
the heaviest roving mass; :func:`_stability_grid`). No budget stable: RuntimeError.

Designs are memoised per content (plant parameters, table, chain, disturbance filter)
for the process (:func:`functools.lru_cache`, 16 entries): a Wiener design takes seconds
(17 s for the shaker-noise task on this machine under load, the cautious one 38 s). With
``cache_dir`` they are also kept on disk (:func:`design_for`), keyed by the same content,
the recipe, the source of the design code (``cvip_sim/control``, ``cvip_sim/sim`` and this
module) and the numpy/scipy/control versions, so a changed recipe or library never
serves a stale design.
"""

from __future__ import annotations

import hashlib
import os
from functools import lru_cache
from pathlib import Path
from typing import Any

import control
import numpy as np

from envs.policy import StateSpacePolicy

__all__ = [
    "BASELINES",
    "BaselinePolicy",
    "cautious_wiener",
    "design_for",
    "iff",
    "loop_spectral_radius",
    "wiener",
]

#: Baseline name -> :func:`cvip_sim.control.design.design_controller` kind.
BASELINES: dict[str, str] = {"iff": "iff", "wiener": "wiener", "cautious_wiener": "cautious"}
#: Payload-mass factors of the cautious design's variants (thesis 3: -20 % .. +20 %).
CAUTIOUS_PAYLOADS: tuple[float, float] = (0.8, 1.2)
#: Piezo command budgets (V, ``design_controller(command_limit=...)``) the cautious design
#: tries in turn until its loop is stable on every plant of :func:`_stability_grid`. A
#: smaller budget raises the control-effort weight (``design_controller``'s effort
#: search), which lowers ``||W||`` where the model is uncertain: the small-gain condition
#: of thesis Eq. 3-17. Measured on the shaker-noise task: at the default budget (32 V)
#: the ``rho_pa = 1`` loop has ``|z| = 1.043`` at payload x0.8 (raising ``rho_pa`` to 10
#: made it worse, 1.180; wider variants x0.7/x1.3 worse still, 1.357; ``rho_pa = 0``
#: 1.027), at 8 V it is stable on the whole grid (0.99937).
CAUTIOUS_COMMAND_BUDGETS: tuple[float, ...] = (8.0, 4.0, 2.0)
#: Payload factors of the stability check of the cautious design (the randomised range
#: 0.8 .. 1.2 in steps of 0.05).
STABILITY_PAYLOADS: tuple[float, ...] = tuple(round(0.8 + 0.05 * i, 2) for i in range(9))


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
    from cvip_sim.control.interconnect import closed_loop_poles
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
    disturbance = _disturbance_model(key.shaping, float(lin.dt))
    noise = sensor_noise_model(plant)
    if kind == "wiener":
        return design_controller(kind, lin, disturbance, noise_model=noise)
    radii = []
    grid = _stability_grid(plant)
    for budget in CAUTIOUS_COMMAND_BUDGETS:
        k = design_controller(
            kind, lin, disturbance, variants=variants, noise_model=noise, command_limit=budget
        )
        radius = max(float(np.max(np.abs(closed_loop_poles(g, k)), initial=0.0)) for g in grid)
        radii.append(radius)
        if radius < 1.0:
            return k
    raise RuntimeError(
        "cautious_wiener: no command budget in "
        f"{CAUTIOUS_COMMAND_BUDGETS} V keeps the loop stable on the randomised payloads "
        f"(largest loop |z| per budget: {[round(r, 5) for r in radii]})"
    )


def _stability_grid(plant) -> list[control.StateSpace]:
    """Linear models of the randomisation's plant range the cautious design must hold on.

    The payload factors :data:`STABILITY_PAYLOADS` x both variant tables x the two ends of
    the roving-mass range of :class:`envs.randomisation.Randomisation` (its defaults, at
    its mount): the corners and the payload axis of what a randomised task draws.
    """
    from cvip_sim.control.design import linear_outputs
    from cvip_sim.sim.linearize import linearize
    from envs.randomisation import (
        VARIANT_TABLES,
        PlantVariant,
        Randomisation,
        build_variant_plant,
    )

    r = Randomisation()
    return [
        linearize(
            build_variant_plant(plant, PlantVariant(s, m, t), r.roving_position),
            outputs=linear_outputs(),
        )
        for s in STABILITY_PAYLOADS
        for t in VARIANT_TABLES
        for m in r.roving_mass
    ]


def _code_fingerprint() -> str:
    """sha256 of the design code's source and the numeric libraries' versions."""
    import scipy

    import cvip_sim

    root = Path(cvip_sim.__file__).parent
    h = hashlib.sha256(f"{np.__version__} {scipy.__version__} {control.__version__}".encode())
    for f in [*sorted((root / "control").rglob("*.py")), *sorted((root / "sim").rglob("*.py"))]:
        h.update(f.read_bytes())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()


def _load(path: Path) -> control.StateSpace:
    with np.load(path, allow_pickle=False) as z:
        return control.ss(
            z["A"],
            z["B"],
            z["C"],
            z["D"],
            float(z["dt"]),
            inputs=[str(n) for n in z["inputs"]],
            outputs=[str(n) for n in z["outputs"]],
            name=str(z["name"]),
        )


def _save(path: Path, k: control.StateSpace) -> None:
    from ident.atomic import atomic_target

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_target(path, suffix=".npz") as tmp:
        np.savez(
            tmp,
            A=np.asarray(k.A, float),
            B=np.asarray(k.B, float),
            C=np.asarray(k.C, float),
            D=np.asarray(k.D, float),
            dt=float(k.dt),
            inputs=np.array(k.input_labels),
            outputs=np.array(k.output_labels),
            name=np.array(k.name),
        )


def design_for(
    env: Any, kind: str, *, cache_dir: str | os.PathLike[str] | None = None
) -> control.StateSpace:
    """The discrete controller ``kind`` (``"iff"``, ``"wiener"``, ``"cautious"``) for ``env``.

    Parameters
    ----------
    env : gymnasium.Env
        ``cvip/Isolation-v0`` or a ``cvip/...-v1`` task (wrapped or not).
    kind : str
        A :func:`cvip_sim.control.design.design_controller` kind.
    cache_dir : path-like, optional
        Directory of an on-disk design cache (module docstring): a design found there is
        loaded instead of designed, a new one is written there (atomically). ``None``:
        the process memo only.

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
    key = _DesignKey(plant, tuple(np.asarray(m, float) for m in shaping))
    if cache_dir is None:
        return _design(kind, key)
    digest = hashlib.sha256(f"{kind} {key._digest} {_code_fingerprint()}".encode())
    path = Path(cache_dir) / f"{kind}-{digest.hexdigest()[:32]}.npz"
    if path.is_file():
        return _load(path)
    k = _design(kind, key)
    _save(path, k)
    return k


def loop_spectral_radius(plant: Any, controller: control.StateSpace) -> float:
    """Largest pole modulus of the linear loop of ``controller`` with ``plant``.

    ``plant`` is a :class:`cvip_sim.sim.plant.Plant` (an episode's variant, say); it is
    linearised with its signal chain (:func:`cvip_sim.sim.linearize.linearize`) and the
    loop ``u_pa = C y_ps`` closed (:func:`cvip_sim.control.interconnect.closed_loop_poles`).
    A value ``>= 1`` means the loop diverges (or does not decay) on that plant.
    """
    from cvip_sim.control.design import linear_outputs
    from cvip_sim.control.interconnect import closed_loop_poles
    from cvip_sim.sim.linearize import linearize

    lin = linearize(plant, outputs=linear_outputs())
    return float(np.max(np.abs(closed_loop_poles(lin, controller)), initial=0.0))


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


def iff(env: Any, *, cache_dir: str | os.PathLike[str] | None = None) -> BaselinePolicy:
    """Integral force feedback designed for ``env``'s nominal plant (thesis 3-2, leaky IFF).

    See :func:`design_for` and the module docstring for the plant it is designed on.
    """
    return BaselinePolicy(design_for(env, "iff", cache_dir=cache_dir), env, "iff")


def wiener(env: Any, *, cache_dir: str | os.PathLike[str] | None = None) -> BaselinePolicy:
    """The nominal Wiener filter (thesis Eqs. 3-3 .. 3-9) for ``env``'s nominal plant and
    disturbance (a few seconds to design, memoised)."""
    return BaselinePolicy(design_for(env, "wiener", cache_dir=cache_dir), env, "wiener")


def cautious_wiener(
    env: Any, *, cache_dir: str | os.PathLike[str] | None = None
) -> BaselinePolicy:
    """The cautious Wiener filter (thesis Eq. 3-19, ``rho_pa = 1``) for ``env``'s nominal
    plant, its uncertainty from payload mass x0.8 and x1.2 (:data:`CAUTIOUS_PAYLOADS`),
    verified stable on the randomised plant range (module docstring).

    Measured on ``cvip/Isolation-v1``'s shaker noise: at the default command budget the
    loop is stable at payload x0.85 .. x1.2 (spectral radius 0.99937) but not at x0.8
    (1.043 at the physics defaults of this writing; it diverges in the env); at the 8 V
    budget it is stable on the whole grid (0.99937). Ideal sensors need a smaller budget
    (8 V: 1.025 at x0.8).
    """
    return BaselinePolicy(design_for(env, "cautious", cache_dir=cache_dir), env, "cautious_wiener")
