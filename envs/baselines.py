"""Baseline policies one line away: ``iff(env)``, ``wiener(env)``, ``cautious_wiener(env)``
(and ``nominal_wiener(env)``).

Each returns a :class:`BaselinePolicy`: the recipe of
:func:`cvip_sim.control.design.design_controller` (``"iff"``, ``"wiener"``,
``"cautious"``; thesis 3: IFF, the nominal Wiener filter of Eqs. 3-3 .. 3-9 and the cautious
Wiener filter of Eq. 3-19; IFF at the gain margin :data:`IFF_GAIN_MARGIN`) designed for
the env's plant and disturbance, run in the env loop by :class:`envs.policy.StateSpacePolicy`
(volts / ``env.unwrapped.core.voltage_scale`` = action).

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

The Wiener filter of a randomised task is verified the same way (:func:`wiener`; its
budgets :data:`WIENER_COMMAND_BUDGETS` start at the nominal design's own): a baseline
that diverges is no baseline to beat, and the nominal design diverges on the loose table
and at the payload ends on the shaker-noise tasks. The unverified design, the thesis'
Wiener filter of the nominal plant alone, stays one line away as :func:`nominal_wiener`
(``verify=False``) and is a column of the leaderboard, which counts its unstable episodes.

Designs are memoised per content (plant parameters, table, chain, disturbance filter)
for the process (:func:`functools.lru_cache`, 16 entries): a Wiener design takes seconds
(17 s for the shaker-noise task on this machine under load, the cautious one 38 s). With
``cache_dir`` they are also kept on disk (:func:`design_for`), keyed by the same content,
the recipe, the source of the design code (``cvip_sim/control``, ``cvip_sim/sim`` and this
module) and the numpy/scipy/control versions, so a changed recipe or library never
serves a stale design.

Nothing is computed twice in a process: the linear models of plants built by
``Plant(...)`` are memoised per content (:func:`_linear`: the compiled model, the
parameters, the roving mount and the chain; 256 entries), shared by the designs, the
stability grid and :func:`loop_spectral_radius`, whose radii are memoised per plant and
controller content; the cautious budget search shares one
:func:`~cvip_sim.control.design.design_controller` memo across its budgets (the
uncertainty factors and the effort steps a smaller budget repeats), and a budget whose
controller equals an earlier one's is not checked on the grid again.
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
    "IFF_GAIN_MARGIN",
    "BaselinePolicy",
    "cautious_wiener",
    "design_for",
    "iff",
    "loop_spectral_radius",
    "nominal_wiener",
    "wiener",
]

#: Baseline name -> :func:`cvip_sim.control.design.design_controller` kind.
BASELINES: dict[str, str] = {
    "iff": "iff",
    "wiener": "wiener",
    "nominal_wiener": "wiener",
    "cautious_wiener": "cautious",
}
#: Gain margin of the IFF baseline (:func:`cvip_sim.control.iff.tune_leaky_iff`, whose own
#: default, 1.5, the ``design_controller("iff")`` recipe keeps). The env tasks score the
#: POI power down to the cold plate's small vibration, where the IFF loop's sensor noise
#: (ringing its lightly damped 144 Hz roll-off pole at the margin 1.5) sets a floor: at
#: 1.5 the baseline lost to zero action on ``cvip/IsolationColdPlateRandomised-v1``
#: (-0.802 against -0.756, seeds 0-2, the leaderboard's 0.5 s; -0.716 against -0.707 at
#: 2 s). Measured at 2.0: -0.667 there, -0.837 / -0.710 at payload x0.8 / x1.0 (1.5:
#: -0.955 / -0.834), and on the shaker noise -0.469 against 1.5's -0.429 (zero -1.109).
IFF_GAIN_MARGIN: float = 2.0
#: Payload-mass factors of the cautious design's variants (thesis 3: -20 % .. +20 %).
CAUTIOUS_PAYLOADS: tuple[float, float] = (0.8, 1.2)
#: Piezo command budgets (V, ``design_controller(command_limit=...)``) the cautious design
#: tries in turn until its loop is stable on every plant of :func:`_stability_grid`. A
#: budget below the design's peak command (``PEAK_FACTOR`` times its RMS) raises the
#: control-effort weight (``design_controller``'s effort search), which lowers ``||W||``
#: where the model is uncertain: the small-gain condition of thesis Eq. 3-17. Halving
#: from 8 V down to 1/16 V: the cautious commands are small (RMS 42 mV on the cold-plate
#: task), so only the budgets below a few hundred mV bind there. Measured (seed-free,
#: issue 17's table, 900 Hz rocking, and 5-60 Hz coil noise): shaker noise stable at 4 V,
#: ideal sensors at 4 V (2 V with the 700 Hz rocking), cold plate at 0.25 V. (Before
#: issue 17's table damping and coil noise: shaker noise at 8 V, command RMS
#: 0.45 V after two effort steps; ideal sensors at 4 V, RMS 0.12 V; cold plate at 0.25 V,
#: 8 .. 0.5 V all stopping at the first design, RMS 42 mV, |z| 1.000111 at payload x1.2
#: on the loose table; 0.25 V: RMS 17 mV.) The list
#: went down to 2 V only while the command estimate of ``design_controller`` was wrong
#: by orders of magnitude on some realisations (fixed with it).
CAUTIOUS_COMMAND_BUDGETS: tuple[float, ...] = (8.0, 4.0, 2.0, 1.0, 0.5, 0.25, 0.125, 0.0625)
#: Piezo command budgets the verified Wiener filter (:func:`wiener` on a randomised task)
#: tries in turn: first ``None``, ``design_controller``'s default (80 % of the stack range,
#: 40 V: the nominal design itself), then :data:`CAUTIOUS_COMMAND_BUDGETS`. Measured on the
#: shaker-noise task (5-60 Hz coil noise, issue 17's table with its 900 Hz rocking): the
#: 40 V design has loop ``|z|`` up to 1.0163 on the stability grid (21 of its 36 plants
#: unstable, on both tables); 8 V holds all 36 (largest ``|z|`` 0.99937), as on the
#: ideal-sensor task. (With the 700 Hz rocking: 18 unstable at 40 V, up to 1.0106, one at
#: 8 V, 1.0059, and 4 V held.) The cold-plate task's design is stable at 40 V. (Before
#: issue 17's physics and noise band: 33 of 36 unstable at 40 V, up to 1.363; 8 V held.)
WIENER_COMMAND_BUDGETS: tuple[float | None, ...] = (None, *CAUTIOUS_COMMAND_BUDGETS)
#: Payload factors of the stability check of the cautious design (the randomised range
#: 0.8 .. 1.2 in steps of 0.05).
STABILITY_PAYLOADS: tuple[float, ...] = tuple(round(0.8 + 0.05 * i, 2) for i in range(9))


def _plant_digest(plant) -> str | None:
    """sha256 of what :func:`cvip_sim.sim.linearize.linearize` reads from ``plant``.

    The compiled model (MJB bytes: masses, the roving body, the table), the parameters
    (sensor channels), the roving mount, the chain and the control rate; the equilibrium
    is a function of the model for a plant built by ``Plant(...)``. ``None`` for a plant
    of ``Plant.from_model`` (``table`` None), whose equilibrium may be given.
    """
    import mujoco

    if getattr(plant, "table", None) is None:
        return None
    buf = np.empty(mujoco.mj_sizeModel(plant.model), np.uint8)
    mujoco.mj_saveModel(plant.model, None, buf)
    h = hashlib.sha256(buf.tobytes())
    parts = (plant.params, plant.table, plant.roving_position, plant.chain)
    h.update(repr((parts, float(plant.control_rate))).encode())
    return h.hexdigest()


def _hash_arrays(h, arrays) -> None:
    """Feed each array's shape and float64 bytes into the hash ``h``."""
    for m in arrays:
        m = np.ascontiguousarray(m, dtype=float)
        h.update(repr(m.shape).encode())
        h.update(m.tobytes())


def _system_digest(sys: control.StateSpace) -> str:
    """sha256 of a state-space system's matrices, ports and sample time."""
    h = hashlib.sha256(repr((sys.input_labels, sys.output_labels, sys.dt)).encode())
    _hash_arrays(h, (sys.A, sys.B, sys.C, sys.D))
    return h.hexdigest()


class _Keyed:
    """A hashable handle on an object by a content digest (``lru_cache`` keys on it).

    The memoised function drops ``obj`` once it has computed from it (:meth:`take`), so a
    cache entry keeps its result, not the plant or the controller it came from.
    """

    def __init__(self, obj, digest: str) -> None:
        self.obj = obj
        self._digest = digest

    def __hash__(self) -> int:
        return hash(self._digest)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Keyed) and other._digest == self._digest

    def take(self):
        """The object, released from the handle (which stays a valid key)."""
        obj, self.obj = self.obj, None
        return obj


class _DesignKey(_Keyed):
    """A hashable handle on (plant, disturbance filter): equal when their contents are.

    ``lru_cache`` keys on it; the objects ride along (never taken) so the cached function
    can design. The digest also names the design on disk (:func:`design_for`).
    """

    def __init__(self, plant, shaping: tuple[np.ndarray, ...]) -> None:
        h = hashlib.sha256()
        parts = (plant.params, plant.table, plant.roving_position, plant.chain)
        h.update(repr(parts).encode())
        h.update(repr(float(plant.control_rate)).encode())
        _hash_arrays(h, shaping)
        super().__init__((plant, shaping), h.hexdigest())
        self.plant = plant
        self.shaping = shaping


def _linearize(plant) -> control.StateSpace:
    from cvip_sim.control.design import linear_outputs
    from cvip_sim.sim.linearize import linearize

    return linearize(plant, outputs=linear_outputs())


@lru_cache(maxsize=256)
def _linear_memo(key: _Keyed) -> control.StateSpace:
    return _linearize(key.take())


def _linear(plant) -> control.StateSpace:
    """``linearize(plant, outputs=linear_outputs())``, memoised per plant content
    (:func:`_plant_digest`; a ``Plant.from_model`` plant is linearised every time).
    Callers must not modify the returned system."""
    digest = _plant_digest(plant)
    if digest is None:
        return _linearize(plant)
    return _linear_memo(_Keyed(plant, digest))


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
def _design(kind: str, key: _DesignKey, verify: bool = True) -> control.StateSpace:
    from cvip_sim.control.design import design_controller, payload_variant, sensor_noise_model
    from cvip_sim.sim.plant import Plant

    plant = key.plant
    lin = _linear(plant)
    if kind == "iff":
        from cvip_sim.control.iff import tune_leaky_iff

        return tune_leaky_iff(lin, gain_margin=IFF_GAIN_MARGIN).controller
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
            variants.append(_linear(varied))
    disturbance = _disturbance_model(key.shaping, float(lin.dt))
    noise = sensor_noise_model(plant)
    if not verify:
        return design_controller(kind, lin, disturbance, variants=variants, noise_model=noise)
    if plant.table is None:
        raise ValueError(
            f"a verified {kind} design needs a plant built by Plant(...) (the stability grid "
            "is rebuilt from the parameters), not Plant.from_model"
        )
    budgets = CAUTIOUS_COMMAND_BUDGETS if kind == "cautious" else WIENER_COMMAND_BUDGETS
    return _verified_design(kind, lin, disturbance, variants, noise, budgets, plant)


def _verified_design(kind, lin, disturbance, variants, noise, budgets, plant):
    """The first design of ``budgets`` whose loop is stable on :func:`_stability_grid`."""
    from cvip_sim.control.design import design_controller
    from cvip_sim.control.interconnect import closed_loop_poles

    radii = []
    grid = _stability_grid(plant)
    # One memo for every budget: the uncertainty factors do not depend on the budget, and
    # a smaller budget walks the same effort steps first (design_controller's memo).
    memo: dict = {}
    checked: dict[str, float] = {}
    for budget in budgets:
        k = design_controller(
            kind,
            lin,
            disturbance,
            variants=variants,
            noise_model=noise,
            command_limit=budget,
            memo=memo,
        )
        digest = _system_digest(k)
        if digest not in checked:  # a budget whose search stopped at the same design
            checked[digest] = max(
                float(np.max(np.abs(closed_loop_poles(g, k)), initial=0.0)) for g in grid
            )
        radius = checked[digest]
        radii.append(radius)
        if radius < 1.0:
            return k
    name = "cautious_wiener" if kind == "cautious" else kind
    raise RuntimeError(
        f"{name}: no command budget in {budgets} V keeps the loop stable on the randomised "
        f"payloads (largest loop |z| per budget: {[round(r, 5) for r in radii]})"
    )


def _stability_grid(plant) -> list[control.StateSpace]:
    """Linear models of the randomisation's plant range the cautious design must hold on.

    The payload factors :data:`STABILITY_PAYLOADS` x both variant tables x the two ends of
    the roving-mass range of :class:`envs.randomisation.Randomisation` (its defaults, at
    its mount): the corners and the payload axis of what a randomised task draws.
    """
    from envs.randomisation import (
        VARIANT_TABLES,
        PlantVariant,
        Randomisation,
        build_variant_plant,
    )

    r = Randomisation()
    return [
        _linear(build_variant_plant(plant, PlantVariant(s, m, t), r.roving_position))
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
    env: Any,
    kind: str,
    *,
    verify: bool | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
) -> control.StateSpace:
    """The discrete controller ``kind`` (``"iff"``, ``"wiener"``, ``"cautious"``) for ``env``.

    Parameters
    ----------
    env : gymnasium.Env
        ``cvip/Isolation-v0`` or a ``cvip/...-v1`` task (wrapped or not).
    kind : str
        A :func:`cvip_sim.control.design.design_controller` kind.
    verify : bool, optional
        Walk the command budgets (:data:`WIENER_COMMAND_BUDGETS`,
        :data:`CAUTIOUS_COMMAND_BUDGETS`) until the loop is stable on every plant of the
        randomisation's range (:func:`_stability_grid`; module docstring). Default: always
        for ``"cautious"``, for ``"wiener"`` when ``env`` randomises its plant (a
        ``cvip/...Randomised-v1`` task), never for ``"iff"`` (no budget to walk; ``True``
        is an error). ``False`` is the design of the nominal plant alone (thesis 3).
    cache_dir : path-like, optional
        Directory of an on-disk design cache (module docstring): a design found there is
        loaded instead of designed, a new one is written there (atomically). ``None``:
        the process memo only.

    Returns
    -------
    control.StateSpace
        From ``piezo_1..3`` (V) to ``pz_1..3`` (V) at the env's control period; memoised
        per plant, disturbance content and ``verify`` (module docstring).

    Raises
    ------
    ValueError
        Unknown ``kind``, ``verify`` not a bool or None, or ``verify=True`` with ``"iff"``.
    TypeError
        ``env`` is not a cvip isolation env.
    RuntimeError
        A verified design with no stable budget.
    """
    if kind not in BASELINES.values():
        raise ValueError(f"kind must be one of {sorted(set(BASELINES.values()))}, got {kind!r}")
    if verify is not None and not isinstance(verify, bool):
        raise ValueError(f"verify must be True, False or None, got {verify!r}")
    if kind == "iff" and verify:
        raise ValueError("verify applies to the Wiener designs (IFF has no budget to walk)")
    plant = _nominal_plant(env)
    if verify is None:
        randomised = getattr(env.unwrapped, "randomisation", None) is not None
        verify = kind == "cautious" or (kind == "wiener" and randomised)
    shaping = env.unwrapped.core.disturbance.shaping(plant.control_rate)
    key = _DesignKey(plant, tuple(np.asarray(m, float) for m in shaping))
    if cache_dir is None:
        return _design(kind, key, verify)
    # The cautious recipe has always been verified: its digest string is unchanged.
    tag = kind if verify == (kind == "cautious") else f"{kind} verify={verify}"
    digest = hashlib.sha256(f"{tag} {key._digest} {_code_fingerprint()}".encode())
    path = Path(cache_dir) / f"{kind}-{digest.hexdigest()[:32]}.npz"
    if path.is_file():
        return _load(path)
    k = _design(kind, key, verify)
    _save(path, k)
    return k


def loop_spectral_radius(plant: Any, controller: control.StateSpace) -> float:
    """Largest pole modulus of the linear loop of ``controller`` with ``plant``.

    ``plant`` is a :class:`cvip_sim.sim.plant.Plant` (an episode's variant, say); it is
    linearised with its signal chain (:func:`cvip_sim.sim.linearize.linearize`) and the
    loop ``u_pa = C y_ps`` closed (:func:`cvip_sim.control.interconnect.closed_loop_poles`).
    A value ``>= 1`` means the loop diverges (or does not decay) on that plant. Memoised
    per plant and controller content (module docstring): the leaderboard asks for the
    same plant variant with every controller and on every task that draws it.
    """
    digest = _plant_digest(plant)
    if digest is None:
        return _radius(_linear(plant), controller)
    key = f"{digest} {_system_digest(controller)}"
    return _radius_memo(_Keyed((plant, controller), key))


def _radius(lin: control.StateSpace, controller: control.StateSpace) -> float:
    from cvip_sim.control.interconnect import closed_loop_poles

    return float(np.max(np.abs(closed_loop_poles(lin, controller)), initial=0.0))


@lru_cache(maxsize=1024)
def _radius_memo(key: _Keyed) -> float:
    plant, controller = key.take()
    return _radius(_linear(plant), controller)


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
        The baseline's name (``"iff"``, ``"wiener"``, ``"nominal_wiener"``,
        ``"cautious_wiener"``).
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
    """Integral force feedback designed for ``env``'s nominal plant (thesis 3-2, leaky IFF),
    at the gain margin :data:`IFF_GAIN_MARGIN`.

    See :func:`design_for` and the module docstring for the plant it is designed on.
    """
    return BaselinePolicy(design_for(env, "iff", cache_dir=cache_dir), env, "iff")


def wiener(
    env: Any,
    *,
    verify: bool | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
) -> BaselinePolicy:
    """The Wiener filter (thesis Eqs. 3-3 .. 3-9) for ``env``'s nominal plant and disturbance.

    On a randomised task (default ``verify``, :func:`design_for`) its command budget is
    lowered (a larger control-effort weight, :data:`WIENER_COMMAND_BUDGETS`) until the loop
    is stable on the randomisation's whole plant range: the nominal design at the default
    budget diverges on 21 of the 36 plants of that range on the shaker-noise task (the
    loose table, the payload ends), and a controller that does so is no baseline.
    ``verify=False`` (or :func:`nominal_wiener`) is the thesis' design of the nominal plant
    alone. A few seconds to design, memoised.
    """
    k = design_for(env, "wiener", verify=verify, cache_dir=cache_dir)
    return BaselinePolicy(k, env, "wiener")


def nominal_wiener(env: Any, *, cache_dir: str | os.PathLike[str] | None = None) -> BaselinePolicy:
    """The Wiener filter of ``env``'s nominal plant alone (``wiener(env, verify=False)``).

    What thesis chapter 3 warns about: designed for the nominal payload, it does not know
    the payload it meets, and on the randomised shaker-noise tasks its loop diverges (the
    leaderboard counts those episodes). On a task that does not randomise it is
    :func:`wiener`.
    """
    k = design_for(env, "wiener", verify=False, cache_dir=cache_dir)
    return BaselinePolicy(k, env, "nominal_wiener")


def cautious_wiener(
    env: Any,
    *,
    verify: bool = True,
    cache_dir: str | os.PathLike[str] | None = None,
) -> BaselinePolicy:
    """The cautious Wiener filter (thesis Eq. 3-19, ``rho_pa = 1``) for ``env``'s nominal
    plant, its uncertainty from payload mass x0.8 and x1.2 (:data:`CAUTIOUS_PAYLOADS`),
    verified stable on the randomised plant range (module docstring).

    The command budget that made it stable on each task is listed at
    :data:`CAUTIOUS_COMMAND_BUDGETS` (4 V shaker noise, 4 V ideal sensors, 0.25 V cold
    plate). ``verify=False`` is Eq. 3-19 at the default budget, unchecked.
    """
    k = design_for(env, "cautious", verify=verify, cache_dir=cache_dir)
    return BaselinePolicy(k, env, "cautious_wiener")
