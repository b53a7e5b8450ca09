"""Test-session settings.

The suite is many small linear-algebra problems on a 2-core machine: a multi-threaded
BLAS spends more time handing work between its threads than it saves there (measured:
the ident tests take 55 s with two OpenBLAS threads and 21 s with one under load). The
limit is set here, before numpy is first imported, so it also reaches the worker
processes that campaign tests spawn; an explicit setting in the environment wins.

Session fixtures: ``opengl`` (skips a rendering test only where no GL exists) and the
designs the closed-loop tests and the demo share (``ideal_linear``,
``cold_plate_feedforward``, ``shared_design``).
"""

import os
import warnings

import pytest

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


@pytest.fixture(scope="session")
def opengl() -> None:
    """Skip a rendering test where this machine has no OpenGL for ``mujoco.Renderer``.

    The probe renders one frame of a one-geom model with MuJoCo's own renderer, so it
    fails only for want of a GL context (no library, no display, no EGL device); any
    error of the project's own rendering then fails the test that uses this fixture.
    """
    import mujoco

    try:
        import OpenGL.error

        no_gl = (ImportError, OSError, RuntimeError, mujoco.FatalError, OpenGL.error.Error)
    except ImportError as exc:  # PyOpenGL, which every GL backend of mujoco needs
        pytest.skip(f"no OpenGL for mujoco.Renderer: {exc}")
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom size='1'/></worldbody></mujoco>"
    )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # GLFW warns before it fails without a display
            renderer = mujoco.Renderer(model, height=8, width=8)
    except no_gl as exc:
        pytest.skip(
            f"no OpenGL for mujoco.Renderer (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {exc}"
        )
    renderer.close()


# ------------------------------------------------------------- shared designs (session)
# The closed-loop tests and the demo design the same controllers on the same linear model:
# built once per session (the nominal Wiener filter alone takes 5-12 s on two cores).


def _fingerprint(value) -> str:
    """A content key: state-space matrices, time base and labels, or the value's repr."""
    import hashlib

    import control
    import numpy as np

    if isinstance(value, control.StateSpace):
        h = hashlib.sha256()
        for m in (value.A, value.B, value.C, value.D):
            m = np.ascontiguousarray(m, dtype=float)
            h.update(repr(m.shape).encode())
            h.update(m.tobytes())
        h.update(repr((value.dt, list(value.input_labels), list(value.output_labels))).encode())
        return h.hexdigest()
    return repr(value)


@pytest.fixture(scope="session")
def ideal_linear():
    """``(plant, lin)``: the default plant with an ideal chain (no sensor noise, no ADC
    quantisation) and its linearisation with the design outputs (``linear_outputs``)."""
    from cvip_sim.control.design import linear_outputs
    from cvip_sim.sim.linearize import linearize
    from cvip_sim.sim.plant import Plant
    from cvip_sim.sim.signal_chain import SignalChainConfig

    plant = Plant(chain=SignalChainConfig(noise=False, quantisation=False))
    return plant, linearize(plant, outputs=linear_outputs())


@pytest.fixture(scope="session")
def cold_plate_feedforward(ideal_linear):
    """``(G_n, C_vc)``: the cold-plate model (seed 0) and the default shaker feedforward on
    the true linearisation (the same bits on the default chain's: the chain's noise is not
    part of the linear model)."""
    from cvip_sim.control import closed_loop as cl
    from cvip_sim.control.disturbances import COLD_PLATE_OUTPUTS, coldplate_noise_model
    from cvip_sim.control.feedforward import shaker_feedforward

    plant, lin = ideal_linear
    g_n = coldplate_noise_model(seed=0, sample_rate=plant.control_rate)
    c_vc = shaker_feedforward(lin, g_n, u=list(cl.VOICE_COIL_NAMES), y=list(COLD_PLATE_OUTPUTS))
    return g_n, c_vc


@pytest.fixture(scope="session")
def shared_design():
    """``design_controller`` memoised on the content of its arguments for the session.

    ``noise_model=None`` is keyed as the default it stands for (``sensor_noise_model()``),
    so a design with the default plant's noise model named explicitly is the same entry;
    ``iff`` is keyed on the plant alone (its recipe uses nothing else).
    """
    from cvip_sim.control.design import design_controller, sensor_noise_model

    memo = {}

    def design(kind, linear_plant, disturbance_model=None, **kw):
        if kind == "iff":
            key = (kind, _fingerprint(linear_plant))
        else:
            if kw.get("noise_model") is None:
                kw["noise_model"] = sensor_noise_model()
            key = (
                kind,
                _fingerprint(linear_plant),
                _fingerprint(disturbance_model),
                tuple(sorted((k, _fingerprint(v)) for k, v in kw.items())),
            )
        if key not in memo:
            memo[key] = design_controller(kind, linear_plant, disturbance_model, **kw)
        return memo[key]

    return design
