"""design_controller's memo: a command-budget search repeats no design step.

The syntheses are replaced by fakes that record their calls (a real cautious design
takes tens of seconds); what is tested is which steps a second call with another
``command_limit`` recomputes, and that the memo does not change the result.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

import cvip_sim.control.design as cd
import cvip_sim.control.feedback as fb
import cvip_sim.control.interconnect as ic
import cvip_sim.control.problem as cp
from cvip_sim.control.ports import ACTUATOR_NAMES, SENSOR_NAMES

DT = 1e-3


@pytest.fixture
def fakes(monkeypatch):
    """Fake syntheses: the design's D holds its effort weight, its command RMS is
    ``2e-2 / effort`` V, every loop is stable."""
    calls = {"design": [], "uncertainty": [], "problem": [], "poles": 0, "rms": 0}
    problems = {}

    def problem(plant, disturbance, *, reduction_rtol, **kw):
        calls["problem"].append(reduction_rtol)
        return problems.setdefault(reduction_rtol, object())

    def design(plant, disturbance, *, options, uncertainty, problem, **kw):
        assert problem is problems[options.reduction_rtol]  # the one computed
        calls["design"].append((options.reduction_rtol, options.effort_weight))
        d = np.full((3, 3), options.effort_weight)
        return control.ss(
            [], [], [], d, DT, inputs=list(SENSOR_NAMES), outputs=list(ACTUATOR_NAMES)
        )

    def uncertainty(nominal, variants, disturbance, *, reduction_rtol, nominal_problem, **kw):
        assert nominal_problem is problems[reduction_rtol]
        calls["uncertainty"].append(reduction_rtol)
        return object()

    def poles(g, k):
        calls["poles"] += 1
        return np.array([0.5])

    def rms(plant, k, disturbance, noise):
        calls["rms"] += 1
        return 2e-2 / float(k.D[0, 0])

    monkeypatch.setattr(fb, "cautious_wiener", design)
    monkeypatch.setattr(fb, "uncertainty_from_models", uncertainty)
    monkeypatch.setattr(ic, "closed_loop_poles", poles)
    monkeypatch.setattr(cd, "_command_rms", rms)
    monkeypatch.setattr(cp, "cvip_problem", problem)
    return calls


def _args():
    names = [*SENSOR_NAMES, "poi_a_x", "poi_a_y", "poi_a_z"]
    ins = ["vc_1", "vc_2", "vc_3", *ACTUATOR_NAMES]
    lin = control.ss([], [], [], np.zeros((len(names), 6)), DT, inputs=ins, outputs=names)
    dist = control.ss([], [], [], np.zeros((3, 3)), DT, outputs=["vc_1", "vc_2", "vc_3"])
    noise = control.ss([], [], [], np.zeros((3, 3)), DT, outputs=list(SENSOR_NAMES))
    return lin, dist, noise


def test_a_smaller_budget_reuses_the_steps_and_the_uncertainty(fakes):
    lin, dist, noise = _args()
    kw = dict(variants=[lin], noise_model=noise)
    memo: dict = {}
    # 8 V: effort 1e-2 (RMS 2 V, ratio 1.5) then 3e-2 (ratio 0.5).
    k8 = cd.design_controller("cautious", lin, dist, command_limit=8.0, memo=memo, **kw)
    assert [e for _, e in fakes["design"]] == pytest.approx([1e-2, 3e-2])
    # One generalised plant for both effort steps, shared with the uncertainty factors.
    assert len(fakes["uncertainty"]) == 1 and len(fakes["problem"]) == 1
    # 4 V walks the same two steps (ratio 3, then 1): nothing is designed again.
    k4 = cd.design_controller("cautious", lin, dist, command_limit=4.0, memo=memo, **kw)
    assert len(fakes["design"]) == 2 and len(fakes["uncertainty"]) == 1
    assert len(fakes["problem"]) == 1
    assert (fakes["poles"], fakes["rms"]) == (2, 2)
    # 2 V needs one more step (ratio 6 -> effort 6e-2): only that one is designed.
    k2 = cd.design_controller("cautious", lin, dist, command_limit=2.0, memo=memo, **kw)
    assert [e for _, e in fakes["design"]] == pytest.approx([1e-2, 3e-2, 6e-2])
    assert len(fakes["uncertainty"]) == 1
    # The same controllers as calls without the memo.
    for budget, k in ((8.0, k8), (4.0, k4), (2.0, k2)):
        fresh = cd.design_controller("cautious", lin, dist, command_limit=budget, **kw)
        np.testing.assert_array_equal(fresh.D, k.D)
    assert len(fakes["uncertainty"]) == 1 + 3  # without it: once per call
    assert len(fakes["problem"]) == 1 + 3


def test_a_memo_filled_with_other_arguments_is_refused(fakes):
    lin, dist, noise = _args()
    memo: dict = {}
    cd.design_controller("cautious", lin, dist, variants=[lin], noise_model=noise, memo=memo)
    other, _, _ = _args()
    with pytest.raises(ValueError, match="memo"):
        cd.design_controller("cautious", other, dist, variants=[lin], noise_model=noise, memo=memo)
    with pytest.raises(ValueError, match="memo"):
        cd.design_controller(
            "cautious", lin, dist, variants=[lin], noise_model=noise, rho=2.0, memo=memo
        )
