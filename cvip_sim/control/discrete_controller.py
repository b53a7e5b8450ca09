"""The controller as the closed-loop runner sees it: :class:`DiscreteController`.

The CVIP feedback ``C_pa`` (thesis 3-2, Figure 3-2) reads the three piezo sensors and
drives the three piezo stacks. :class:`DiscreteController` is a discrete
``control.StateSpace`` at the control rate, checked, reordered by port name (inputs
:data:`~cvip_sim.control.ports.SENSOR_NAMES`, outputs
:data:`~cvip_sim.control.ports.ACTUATOR_NAMES`, any order in the model) and frozen as
read-only, C-contiguous numpy arrays, so that
:func:`cvip_sim.control.closed_loop.run_closed_loop` never calls python-control inside its
loop. Sign convention ``u_pa = C_pa y_ps``, no implied minus sign (the runner's module
docstring has it, with the timing of the loop).

Also the two array helpers the runner and the run file share: ``_readonly`` (a frozen
float copy) and ``_dt_matches`` (a sampling time equal to ``1 / sample_rate``).
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from cvip_sim.control.ports import ACTUATOR_NAMES, SENSOR_NAMES

__all__ = ["DiscreteController"]


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, order="C", copy=True)
    a.setflags(write=False)
    return a


def _dt_matches(dt: object, sample_rate: float) -> bool:
    if dt is None or isinstance(dt, bool) or not np.isfinite(float(dt)) or float(dt) <= 0:
        return False
    return abs(float(dt) * sample_rate - 1.0) < 1e-9


@dataclass(frozen=True)
class DiscreteController:
    """A discrete controller ``x+ = A x + B y``, ``u = C x + D y`` in port order.

    Attributes
    ----------
    a, b, c, d : ndarray
        Read-only, C-contiguous float64 matrices; inputs in :data:`SENSOR_NAMES` order,
        outputs in :data:`ACTUATOR_NAMES` order.
    dt : float
        Sampling time, s.
    name : str
        A label for reports.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    dt: float
    name: str = "controller"

    def __post_init__(self) -> None:
        n = np.shape(self.a)[0] if np.ndim(self.a) == 2 else -1
        m, p = len(SENSOR_NAMES), len(ACTUATOR_NAMES)
        expected = {"a": (n, n), "b": (n, m), "c": (p, n), "d": (p, m)}
        for key, shape in expected.items():
            arr = np.asarray(getattr(self, key), dtype=float)
            if arr.ndim != 2 or arr.shape != shape:
                raise ValueError(
                    f"DiscreteController.{key} must have shape {shape} (n = {n} states, "
                    f"{m} sensors, {p} actuators), got {arr.shape}"
                )
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"DiscreteController.{key} contains NaN or inf")
            object.__setattr__(self, key, _readonly(arr))
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(
                f"DiscreteController.dt must be a positive sampling time, got {self.dt!r}"
            )

    @property
    def n_states(self) -> int:
        """Controller order."""
        return self.a.shape[0]

    @property
    def input_names(self) -> tuple[str, ...]:
        return SENSOR_NAMES

    @property
    def output_names(self) -> tuple[str, ...]:
        return ACTUATOR_NAMES

    @classmethod
    def from_statespace(
        cls, sys: control.StateSpace, *, sample_rate: float = 1000.0, name: str | None = None
    ) -> DiscreteController:
        """Check a python-control model and reorder its ports by name.

        Parameters
        ----------
        sys : control.StateSpace
            Discrete, ``dt = 1 / sample_rate``, inputs named exactly the three
            :data:`SENSOR_NAMES` and outputs the three :data:`ACTUATOR_NAMES` (any order).
        sample_rate : float
            The plant's control rate, Hz.
        name : str, optional
            Report label (default: the model's own name).

        Raises
        ------
        TypeError
            ``sys`` is not a ``control.StateSpace``.
        ValueError
            Continuous time or another sampling time.
        KeyError
            Missing, unknown or repeated port names.
        """
        if not isinstance(sys, control.StateSpace):
            raise TypeError(f"controller must be a control.StateSpace, got {type(sys).__name__}")
        if not _dt_matches(sys.dt, sample_rate):
            raise ValueError(
                f"controller must be discrete with dt = {1 / sample_rate:g} s (the control "
                f"rate {sample_rate:g} Hz), got dt = {sys.dt!r}"
            )
        ins, outs = list(sys.input_labels), list(sys.output_labels)
        for label, names, want in (
            ("inputs", ins, SENSOR_NAMES),
            ("outputs", outs, ACTUATOR_NAMES),
        ):
            if sorted(names) != sorted(want):
                raise KeyError(
                    f"controller {label} must be named {list(want)} (any order), got {names}"
                )
        i_idx = [ins.index(nm) for nm in SENSOR_NAMES]
        o_idx = [outs.index(nm) for nm in ACTUATOR_NAMES]
        a, b, c, d = (np.asarray(x, dtype=float) for x in (sys.A, sys.B, sys.C, sys.D))
        n = a.shape[0]
        b = b[:, i_idx] if n else np.zeros((0, len(SENSOR_NAMES)))
        c = c[o_idx] if n else np.zeros((len(ACTUATOR_NAMES), 0))
        return cls(
            a=a.reshape(n, n),
            b=b,
            c=c,
            d=d[np.ix_(o_idx, i_idx)],
            dt=float(sys.dt),
            name=name if name is not None else (sys.name or "controller"),
        )

    def to_statespace(self) -> control.StateSpace:
        """This controller as a named ``control.StateSpace``."""
        return control.ss(
            self.a,
            self.b,
            self.c,
            self.d,
            self.dt,
            inputs=list(SENSOR_NAMES),
            outputs=list(ACTUATOR_NAMES),
            name=self.name,
        )
