"""The sweep's design and closed-loop stages, the shipped studies, relative parameters and
the single-experiment identification figures (issue 20)."""

from pathlib import Path

import control
import numpy as np
import pytest

from cvip_sim.sweep import SweepSpec, read_table, run_point, run_sweep
from cvip_sim.sweep.figure import plot_sweep
from cvip_sim.sweep.loop_stages import loop_figures
from cvip_sim.sweep.stages import METRICS

STUDIES = sorted((Path(__file__).parents[1] / "studies").glob("*.toml"))

#: Two payloads, IFF only (the cheapest design), exact linear evaluation.
LOOP = {
    "seed": 5,
    "pipeline": ["design", "closed_loop"],
    "metrics": ["reduction_db_iff", "stable_iff", "spectral_radius_iff", "command_rms_iff"],
    "parameters": [{"name": "closed_loop.payload_scale", "values": [0.9, 1.2]}],
}


@pytest.mark.parametrize("path", STUDIES, ids=[p.stem for p in STUDIES])
def test_every_shipped_study_parses_and_its_points_are_valid(path):
    spec = SweepSpec.load(path)
    assert len(spec) >= 2
    for pt in spec.points():
        spec.campaign_spec(pt)
        spec.platform_params(pt)
        for stage in ("identify", "design", "closed_loop"):
            spec.settings(pt, stage)
    assert spec.figure, f"{path.name} names no figure"
    assert {p.stem for p in STUDIES} >= {"data_budget", "roving_mass", "payload_robustness"}


BASE = {"campaign": {"positions": [2], "phases": ["all"], "duration": 1.0, "settle": 0.1}}


@pytest.mark.parametrize(
    ("data", "error", "match"),
    [
        ({"design": {"modle": "true"}}, ValueError, r"unknown design keys \['modle'\]"),
        (
            {"closed_loop": {"payload_scale": -0.1}},
            TypeError,
            "payload_scale': expected a number > 0",
        ),
        ({"closed_loop": {"evaluation": "fast"}}, TypeError, "'linear' or 'mujoco'"),
        (
            {"parameters": [{"name": "closed_loop.payload", "values": [1.0]}]},
            ValueError,
            "unknown parameter 'closed_loop.payload'",
        ),
        (
            {"parameters": [{"name": "design.rho", "values": [1.0, -2.0]}]},
            TypeError,
            r"design.rho': expected a number > 0, got -2.0",
        ),
        ({"pipeline": ["identify"]}, ValueError, "'identify' needs the 'campaign' stage"),
        ({"pipeline": ["campaign", "closed_loop"]}, ValueError, "needs the 'design' stage"),
        ({"pipeline": ["closed_loop", "design"]}, ValueError, "in the order"),
        ({"pipeline": ["design", "design"]}, ValueError, "appear once"),
        (
            {"pipeline": ["design"], "design": {"model": "identified"}},
            ValueError,
            "needs the 'identify' stage",
        ),
        (
            {
                "pipeline": ["design"],
                "parameters": [{"name": "design.model", "values": ["true", "identified"]}],
            },
            ValueError,
            "needs the 'identify' stage",
        ),
        ({"pipeline": ["design"], "metrics": ["reduction_db_iff"]}, ValueError, "closed_loop"),
        (
            {"parameters": [{"name": "campaign.duration", "values": [1.0], "relative": True}]},
            ValueError,
            "relative values need a params. field",
        ),
        (
            {
                "parameters": [
                    {
                        "name": "params.roving.mass_fraction",
                        "values": [1.0, -1.0],
                        "relative": True,
                    }
                ]
            },
            ValueError,
            "mass_fraction",
        ),
    ],
)
def test_bad_stage_settings_and_pipelines_are_refused_before_anything_runs(data, error, match):
    with pytest.raises(error, match=match):
        SweepSpec.from_dict({**BASE, **data})


def test_a_relative_parameter_is_a_factor_of_the_current_default():
    from cvip_sim.sim.params import PlatformParams

    default = PlatformParams().roving.mass_fraction
    spec = SweepSpec.from_dict(
        {
            **BASE,
            "parameters": [
                {"name": "params.roving.mass_fraction", "values": [0.0, 3.0], "relative": True}
            ],
        }
    )
    assert spec.platform_params(spec.point(0)).roving.mass_fraction == 0.0
    assert spec.platform_params(spec.point(1)).roving.mass_fraction == 3.0 * default
    assert spec.point(1).values == {"params.roving.mass_fraction": 3.0}  # the table's column
    assert SweepSpec.from_dict(spec.to_dict()).points() == spec.points()


def _toy_loop(seed=0):
    """A random stable plant with the design's port names, a stable controller, a coil
    disturbance filter, a static sensor-noise gain and a first-order weighting."""
    rng = np.random.default_rng(seed)
    dt = 1e-3

    def stable(n, m, p):
        a = rng.standard_normal((n, n))
        a *= 0.9 / np.max(np.abs(np.linalg.eigvals(a)))
        return (
            a,
            rng.standard_normal((n, m)),
            rng.standard_normal((p, n)),
            0.1 * rng.standard_normal((p, m)),
        )

    ins = ["vc_1", "vc_2", "vc_3", "pz_1", "pz_2", "pz_3"]
    outs = ["piezo_1", "piezo_2", "piezo_3", "poi_a_x", "poi_a_y", "poi_a_z"]
    lin = control.ss(*stable(5, 6, 6), dt, inputs=ins, outputs=outs)
    a, b, c, d = stable(2, 3, 3)
    k = control.ss(a, 0.18 * b, 0.18 * c, 0.05 * d, dt, inputs=outs[:3], outputs=ins[3:])
    c_vc = control.ss(*stable(2, 2, 3), dt, inputs=["s1", "s2"], outputs=ins[:3])
    noise = control.ss(
        [], [], [], 3.0 * np.eye(3), dt, inputs=["n1", "n2", "n3"], outputs=outs[:3]
    )
    j = control.ss(0.5 * np.eye(3), np.eye(3), np.eye(3), np.eye(3), dt)
    return lin, k, c_vc, noise, j


def _simulate_toy(lin, k, c_vc, noise, j, n, seed):
    """The loop u_pz = K (y_piezo + noise) by brute-force time stepping."""
    rng = np.random.default_rng(seed)
    mats = [
        tuple(np.atleast_2d(np.asarray(m, float)) for m in (s.A, s.B, s.C, s.D))
        for s in (lin, k, c_vc, j)
    ]
    (A, B, C, D), (Ak, Bk, Ck, Dk), (Av, Bv, Cv, Dv), (Aj, Bj, Cj, Dj) = mats
    Dn = np.asarray(noise.D, float)
    x, xk, xv, xj, xo, xjo = (
        np.zeros(m[0].shape[0]) for m in (mats[0], mats[1], mats[2], mats[3], mats[0], mats[3])
    )
    e_c, e_o, cmd = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    for t in range(n):
        s, w = rng.standard_normal(2), rng.standard_normal(3)
        vc = Cv @ xv + Dv @ s
        # Closed loop: y = C x + D [vc; u], u = Ck xk + Dk (y_piezo + noise); Dk D_yu != 0
        # is an algebraic loop, solved exactly.
        m = np.eye(3) - Dk @ D[:3, 3:]
        u = np.linalg.solve(m, Ck @ xk + Dk @ (C[:3] @ x + D[:3, :3] @ vc + Dn @ w))
        y = C @ x + D @ np.concatenate([vc, u])
        z = y[3:]
        e_c[t] = Cj @ xj + Dj @ z
        cmd[t] = u
        xk = Ak @ xk + Bk @ (y[:3] + Dn @ w)
        x = A @ x + B @ np.concatenate([vc, u])
        xj = Aj @ xj + Bj @ z
        yo = C @ xo + D @ np.concatenate([vc, np.zeros(3)])
        e_o[t] = Cj @ xjo + Dj @ yo[3:]
        xo = A @ xo + B @ np.concatenate([vc, np.zeros(3)])
        xjo = Aj @ xjo + Bj @ yo[3:]
        xv = Av @ xv + Bv @ s
    return e_o, e_c, cmd


def test_the_linear_evaluation_is_the_limit_of_a_simulated_loop():
    lin, k, c_vc, noise, j = _toy_loop()
    fig = loop_figures(lin, k, c_vc, noise, j)
    assert fig["stable"] == 1.0 and fig["spectral_radius"] < 1.0
    e_o, e_c, cmd = _simulate_toy(lin, k, c_vc, noise, j, 150_000, seed=1)
    sl = slice(1000, None)
    sim_db = 10 * np.log10(np.sum(np.mean(e_o[sl] ** 2, 0)) / np.sum(np.mean(e_c[sl] ** 2, 0)))
    assert abs(fig["reduction_db"]) > 0.5  # the controller does something
    assert fig["reduction_db"] == pytest.approx(sim_db, abs=0.1)
    assert fig["command_rms"] == pytest.approx(np.max(np.sqrt(np.mean(cmd[sl] ** 2, 0))), rel=0.03)


def test_an_unstable_loop_is_reported_unstable_without_figures():
    lin, k, c_vc, noise, j = _toy_loop()
    big = control.ss(
        k.A,
        k.B,
        1e3 * np.asarray(k.C),
        1e3 * np.asarray(k.D),
        k.dt,
        inputs=list(k.input_labels),
        outputs=list(k.output_labels),
    )
    fig = loop_figures(lin, big, c_vc, noise, j)
    assert fig["stable"] == 0.0 and fig["spectral_radius"] >= 1.0
    assert np.isnan(fig["reduction_db"]) and np.isnan(fig["command_rms"])


@pytest.fixture(scope="module")
def loop_spec():
    return SweepSpec.from_dict(LOOP)


@pytest.fixture(scope="module")
def loop_reference(loop_spec, tmp_path_factory):
    out = tmp_path_factory.mktemp("loop") / "ref.h5"
    run = run_sweep(loop_spec, out, engine="inprocess")
    assert run.failed == 0, read_table(out)["error"]
    return read_table(out)


def test_the_loop_stages_give_the_thesis_figures_per_payload(loop_reference):
    t = loop_reference
    assert list(t["status"]) == ["ok", "ok"]
    assert list(t["closed_loop.payload_scale"]) == [0.9, 1.2]
    assert np.all(t["stable_iff"] == 1.0) and np.all(t["spectral_radius_iff"] < 1.0)
    assert np.all(t["reduction_db_iff"] > 1.0)  # IFF damps the passive modes
    assert np.all((t["command_rms_iff"] > 0) & (t["command_rms_iff"] < 40.0))
    # The evaluation plant changes with the payload while the design does not.
    assert t["reduction_db_iff"][0] != t["reduction_db_iff"][1]


def test_the_loop_stages_give_the_same_rows_in_a_process_pool(loop_spec, loop_reference, tmp_path):
    out = tmp_path / "pool.h5"
    run_sweep(loop_spec, out, engine="process", workers=2)
    table = read_table(out)
    for name in loop_reference:
        np.testing.assert_array_equal(table[name], loop_reference[name], err_msg=name)
    assert run_point(loop_spec, 1)["reduction_db_iff"] == loop_reference["reduction_db_iff"][1]


def test_single_experiment_figures_sit_next_to_the_merged_ones():
    spec = SweepSpec.from_dict(
        {
            "seed": 2,
            "campaign": {"positions": [2, 8], "phases": ["all"], "duration": 2.0, "settle": 0.2},
            "identify": {"s": 10, "order": 8},
            "metrics": [
                "vaf_roving_min",
                "vaf_roving_median",
                "vaf_single_roving_min",
                "vaf_single_roving_median",
                "vaf_single_reference_median",
            ],
            "parameters": [{"name": "identify.order", "values": [8]}],
        }
    )
    row = run_point(spec, 0)
    assert row["status"] == "ok", row["error"]
    for m in spec.metrics:
        assert 0.0 <= row[m] <= 100.0, m
    assert row["vaf_single_roving_min"] <= row["vaf_single_roving_median"]
    assert row["vaf_single_roving_median"] != row["vaf_roving_median"]
    assert all(METRICS[m] == "identify" for m in spec.metrics)


def test_a_figure_draws_one_curve_per_metric(loop_reference):
    fig = plot_sweep(
        loop_reference,
        "closed_loop.payload_scale",
        ["reduction_db_iff", "command_rms_iff"],
        ylabel="dB or V",
    )
    (ax,) = fig.axes
    assert ax.get_ylabel() == "dB or V"
    assert len(ax.lines) == 2
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "reduction_db_iff",
        "command_rms_iff",
    ]


def test_controllers_can_be_designed_on_the_points_identified_model():
    spec = SweepSpec.from_dict(
        {
            "seed": 8,
            "pipeline": ["campaign", "identify", "design", "closed_loop"],
            # Three non-collinear triads on each grid, all actuators (identified_plant).
            "campaign": {
                "positions": [2, 4, 6, 8, 9, 11],
                "phases": ["all"],
                "duration": 2.0,
                "settle": 0.2,
            },
            "identify": {"s": 10, "order": 12, "delay": 0},
            "design": {"model": "identified"},
            "metrics": ["vaf_median", "stable_iff", "spectral_radius_iff"],
            "parameters": [{"name": "identify.order", "values": [12]}],
        }
    )
    row = run_point(spec, 0)
    assert row["status"] == "ok", row["error"]
    assert row["stable_iff"] in (0.0, 1.0) and np.isfinite(row["spectral_radius_iff"])
    true = SweepSpec.from_dict({**spec.to_dict(), "design": {"model": "true"}})
    # A design on the identified model is not the design on the true linearisation.
    assert run_point(true, 0)["spectral_radius_iff"] != row["spectral_radius_iff"]


def test_campaigns_and_models_are_kept_per_point_only_when_asked(tmp_path):
    from ident import load_roving_file
    from ident.data import load_campaign

    spec = SweepSpec.from_dict(
        {
            **BASE,
            "identify": {"s": 8, "order": 4},
            "metrics": ["vaf_median"],
            "parameters": [{"name": "identify.order", "values": [4, 6]}],
        }
    )
    run_sweep(spec, tmp_path / "plain.h5", engine="inprocess")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain.h5"]
    folder = tmp_path / "models"
    run_sweep(spec, tmp_path / "kept.h5", engine="process", workers=2, artefacts=folder)
    assert sorted(p.name for p in folder.iterdir()) == [
        "point-00000-campaign.h5",
        "point-00000-model.npz",
        "point-00001-campaign.h5",
        "point-00001-model.npz",
    ]
    # The kept campaign is the point's data: identified again at the point's settings it
    # gives the point's model.
    from cvip_sim.sweep.pipeline import _identify

    point = spec.point(1)
    kept = load_campaign(folder / "point-00001-campaign.h5")
    assert kept.meta.seed == spec.campaign_spec(point).seed
    assert not kept.meta.has_truth
    _, (model_again, _) = _identify(
        kept.experiments(kept.meta.phases[0]), spec.settings(point, "identify"), spec.metrics
    )
    saved = load_roving_file(folder / "point-00001-model.npz")
    np.testing.assert_allclose(model_again.A, saved.model.A, rtol=1e-10, atol=1e-12)
    assert saved.model.A.shape == (6, 6)
    assert [st.name for st in saved.preprocessing] == ["detrend", "highpass", "remove_delay"]
    np.testing.assert_array_equal(
        read_table(tmp_path / "kept.h5")["vaf_median"],
        read_table(tmp_path / "plain.h5")["vaf_median"],
    )
