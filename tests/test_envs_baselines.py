"""envs.baselines: IFF, Wiener and cautious Wiener policies designed for an env's plant.

The designs are memoised by ``envs.baselines`` itself (per plant and disturbance content),
so ``cvip/Isolation-v1`` and ``cvip/IsolationRandomised-v1`` (same nominal plant, same
shaker noise) share each design across these tests.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the ids)
from envs import baselines

DURATION = 1.0
STEPS = round(DURATION * 1000)


def make(env_id: str, duration: float = DURATION, **kw):
    return gym.make(env_id, duration=duration, max_episode_steps=round(duration * 1000), **kw)


def episode(env, policy, *, seed: int = 0, options: dict | None = None):
    """Total reward, whether the episode terminated (runaway), and the largest |action|."""
    obs, _ = env.reset(seed=seed, options=options)
    if policy is not None:
        policy.reset()
    total, peak = 0.0, 0.0
    while True:
        a = np.zeros(env.action_space.shape, np.float32) if policy is None else policy(obs)
        obs, r, term, trunc, _ = env.step(a)
        total += r
        peak = max(peak, float(np.max(np.abs(a))))
        if term or trunc:
            return total, term, peak


@pytest.fixture(scope="module")
def nominal():
    env = make("cvip/Isolation-v1")
    zero = episode(env, None)[0]
    return env, zero


@pytest.mark.parametrize("name", ["iff", "wiener", "cautious_wiener"])
def test_baseline_acts_in_the_action_space_as_float32(nominal, name):
    env, _ = nominal
    policy = getattr(baselines, name)(env)
    obs, _ = env.reset(seed=3)
    policy.reset()
    for _ in range(50):
        a = policy(obs)
        assert a.dtype == np.float32 and env.action_space.contains(a)
        obs, *_ = env.step(a)
    assert policy.name == name


@pytest.mark.parametrize("name", ["iff", "wiener"])
def test_iff_and_wiener_beat_zero_action(nominal, name):
    env, zero = nominal
    total, term, _ = episode(env, getattr(baselines, name)(env))
    # Measured (1 s, seed 0): zero -1315, IFF -1266, Wiener -1125 at the table x/y damping
    # 0.02; at 0.004 zero -1161, IFF -1134 (plain IFF without its roll-off: -1294).
    assert not term
    assert total > zero + 20.0


@pytest.fixture(scope="module")
def randomised():
    env = make("cvip/IsolationRandomised-v1")
    return env, baselines.cautious_wiener(env)


@pytest.mark.parametrize("payload", [0.8, 0.9, 1.0, 1.1, 1.2])
def test_cautious_wiener_is_stable_on_the_randomised_payload_range(randomised, payload):
    # The rho_pa = 1 design at the default command budget diverged at x0.8 (linear loop
    # |z| = 1.043, 1.090 at earlier physics defaults); the recipe's budget search is what
    # makes this pass at the low end.
    env, policy = randomised
    opts = {"payload_scale": payload, "table": "tightened", "roving_mass": 0.0}
    zero = episode(env, None, options=opts)[0]
    total, term, peak = episode(env, policy, options=opts)
    # Stable and better than doing nothing; whether it touches the stack range (peak
    # 1.0) differs between dependency versions, so the saturation is not asserted (the
    # policy clips to [-1, 1] anyway).
    assert not term and np.isfinite(total), (term, total, peak)
    assert total > zero + 20.0
    assert baselines.loop_spectral_radius(env.unwrapped.plant, policy.controller) < 1.0


@pytest.mark.parametrize("table", ["tightened", "loose"])
@pytest.mark.parametrize("roving_mass", [0.0, 0.133])
@pytest.mark.parametrize("payload", [0.8, 1.2])
def test_cautious_wiener_loop_is_stable_at_the_corners_of_the_randomisation(
    randomised, payload, roving_mass, table
):
    from envs.randomisation import PlantVariant, build_variant_plant

    env, policy = randomised
    plant = build_variant_plant(
        env.unwrapped._nominal, PlantVariant(payload, roving_mass, table), 9
    )
    assert baselines.loop_spectral_radius(plant, policy.controller) < 1.0


@pytest.mark.slow
def test_cautious_wiener_holds_the_cold_plate_range_where_the_command_budget_binds_late():
    # The cold-plate cautious design commands only ~42 mV RMS, so budgets of 8 .. 0.5 V
    # all stop at its first design, whose loop has |z| = 1.000111 at payload x1.2 on the
    # loose table: `cvip-sim env-bench` raised RuntimeError before printing a table when
    # the budget list ended at 2 V. The 0.25 V budget (RMS 17 mV) holds the whole grid.
    from envs.randomisation import PlantVariant, build_variant_plant

    env = make("cvip/IsolationColdPlateRandomised-v1")
    policy = baselines.cautious_wiener(env)
    for payload in (1.1, 1.15, 1.2):
        plant = build_variant_plant(env.unwrapped._nominal, PlantVariant(payload, 0.0, "loose"), 9)
        assert baselines.loop_spectral_radius(plant, policy.controller) < 1.0, payload


@pytest.fixture(scope="module")
def wieners(randomised):
    env, _ = randomised
    return env, baselines.wiener(env), baselines.nominal_wiener(env)


@pytest.mark.parametrize(
    "payload, roving_mass, table",
    [
        (1.0, 0.0, "loose"),
        (1.2, 0.133, "loose"),
        (1.2, 0.133, "tightened"),
        (0.8, 0.0, "tightened"),
    ],
)
def test_wiener_of_a_randomised_task_is_verified_and_the_nominal_one_diverges(
    wieners, payload, roving_mass, table
):
    # The nominal design (the 40 V default budget) has loop |z| >= 1 on part of the
    # randomisation's grid (the loose table: 1.0046 at x1.0 without roving mass, 1.0113 at
    # x1.2 with the heaviest; the tightened one: 1.0028 at x1.2 with the heaviest, 1.0129
    # at x0.8 without); the verified one is the 8 V design, stable on all 36.
    env, verified, nominal = wieners
    opts = {"payload_scale": payload, "table": table, "roving_mass": roving_mass}
    zero = episode(env, None, options=opts)[0]
    total, term, peak = episode(env, verified, options=opts)
    assert not term
    if table == "tightened":
        # Better than doing nothing: measured -226 / -505 against -618 / -1197.
        assert total > 0.8 * zero, (total, zero)
    else:
        # The coil noise drives the loose table's modes in the CVIP band (zero action
        # -1.3e7 / -1.0e7 in units of the nominal plant's power) and every design's commands
        # saturate (peak |a| = 1), so no linear design helps much there: measured -0.04 % /
        # -0.07 % against zero action (+4.6 % / +5.2 % with the table's earlier 651 Hz
        # rocking). Stable and bounded is what the verification promises.
        assert peak == pytest.approx(1.0) and abs(total - zero) < 0.01 * abs(zero), (total, zero)
    plant = env.unwrapped.plant  # the episode's variant
    assert baselines.loop_spectral_radius(plant, verified.controller) < 1.0
    assert baselines.loop_spectral_radius(plant, nominal.controller) >= 1.0
    assert (verified.name, nominal.name) == ("wiener", "nominal_wiener")


def test_wiener_of_a_fixed_task_is_its_nominal_design(nominal, wieners):
    env, _ = nominal
    _, verified, nominal_k = wieners
    # The same nominal plant and shaker noise: one unverified design, memoised.
    assert baselines.wiener(env).controller is nominal_k.controller
    assert baselines.design_for(env, "wiener") is nominal_k.controller
    assert verified.controller is not nominal_k.controller
    with pytest.raises(ValueError, match="verify"):
        baselines.design_for(env, "wiener", verify="yes")
    with pytest.raises(ValueError, match="verify applies"):
        baselines.design_for(env, "iff", verify=True)


def test_verified_and_nominal_designs_are_two_files_on_disk(wieners, tmp_path):
    env, verified, nominal_k = wieners
    a = baselines.design_for(env, "wiener", cache_dir=tmp_path)
    b = baselines.design_for(env, "wiener", verify=False, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("wiener-*.npz"))) == 2
    # Each file is its own design (the memo served both, so they are the same matrices).
    for got, want in ((a, verified.controller), (b, nominal_k.controller)):
        np.testing.assert_array_equal(got.A, want.A)
        np.testing.assert_array_equal(got.D, want.D)


def test_design_is_for_the_nominal_plant_and_memoised(nominal):
    env, _ = nominal
    randomised = make("cvip/IsolationRandomised-v1")
    randomised.reset(seed=0, options={"payload_scale": 1.2})
    # The episode's variant is not the design plant: same design object as the nominal task.
    assert baselines.design_for(randomised, "iff") is baselines.design_for(env, "iff")


def test_reset_zeroes_the_controller_state(nominal):
    env, _ = nominal
    policy = baselines.iff(env)
    obs, _ = env.reset(seed=1)
    first = [policy(obs)]
    for _ in range(20):
        obs, *_ = env.step(first[-1])
        first.append(policy(obs))
    assert np.any(policy.x != 0.0)
    policy.reset()
    np.testing.assert_array_equal(policy.x, 0.0)
    obs, _ = env.reset(seed=1)
    again = [policy(obs)]
    for _ in range(20):
        obs, *_ = env.step(again[-1])
        again.append(policy(obs))
    np.testing.assert_array_equal(np.array(first), np.array(again))


def test_coil_action_task_gets_zero_coil_actions():
    env = make("cvip/IsolationFeedforward-v1", duration=0.1)
    policy = baselines.iff(env)
    obs, _ = env.reset(seed=0)
    a = policy(obs)
    assert a.shape == (6,) and a.dtype == np.float32
    np.testing.assert_array_equal(a[3:], 0.0)
    env.step(a)


def test_rejects_what_is_not_a_cvip_env():
    with pytest.raises(TypeError, match="cvip isolation env"):
        baselines.iff(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="kind"):
        baselines.design_for(make("cvip/Isolation-v1", duration=0.1), "lqg")


def test_design_cache_on_disk_round_trips(tmp_path):
    env = make("cvip/Isolation-v1", duration=0.1)
    first = baselines.design_for(env, "iff", cache_dir=tmp_path)
    (path,) = tmp_path.glob("iff-*.npz")
    loaded = baselines.design_for(env, "iff", cache_dir=tmp_path)
    assert loaded is not first  # read from the file, not the process memo
    for a, b in zip(
        (first.A, first.B, first.C, first.D), (loaded.A, loaded.B, loaded.C, loaded.D), strict=True
    ):
        np.testing.assert_array_equal(a, b)
    assert list(loaded.input_labels) == list(first.input_labels)
    assert loaded.dt == first.dt
    # Another plant (loose table) is another file.
    from cvip_sim.sim.plant import Plant

    nominal = env.unwrapped.plant
    loose = Plant(nominal.params, table="loose", chain=nominal.chain)
    other = make("cvip/Isolation-v1", duration=0.1, plant=loose)
    baselines.design_for(other, "iff", cache_dir=tmp_path)
    assert len(list(tmp_path.glob("iff-*.npz"))) == 2 and path.exists()


def _count_linearize(monkeypatch):
    """Count calls of cvip_sim.sim.linearize.linearize (looked up at call time)."""
    import cvip_sim.sim.linearize as lz

    calls = []
    real = lz.linearize

    def counted(plant, **kw):
        calls.append(plant)
        return real(plant, **kw)

    monkeypatch.setattr(lz, "linearize", counted)
    return calls


def test_linear_models_are_memoised_per_plant_content(monkeypatch):
    from cvip_sim.sim.plant import Plant

    nominal = make("cvip/Isolation-v1", duration=0.1).unwrapped.plant
    baselines._linear_memo.cache_clear()
    calls = _count_linearize(monkeypatch)
    twin = Plant(nominal.params, table=nominal.table, chain=nominal.chain)  # another object
    first = baselines._linear(nominal)
    assert baselines._linear(twin) is first and len(calls) == 1
    loose = Plant(nominal.params, table="loose", chain=nominal.chain)
    assert baselines._linear(loose) is not first and len(calls) == 2
    # A Plant.from_model plant (its equilibrium may be given): linearised every time.
    edited = Plant.from_model(nominal.model, nominal.params, chain=nominal.chain)
    baselines._linear(edited)
    baselines._linear(edited)
    assert len(calls) == 4
    # The memo's key lets go of the plant once the model is computed.
    key = baselines._Keyed(loose, baselines._plant_digest(loose))
    baselines._linear_memo.cache_clear()
    baselines._linear_memo(key)
    assert key.obj is None


def test_loop_radius_is_memoised_per_plant_and_controller_content(monkeypatch):
    import control

    import cvip_sim.control.interconnect as ic
    from envs.randomisation import PlantVariant, build_variant_plant

    nominal = make("cvip/Isolation-v1", duration=0.1).unwrapped.plant
    baselines._linear_memo.cache_clear()
    baselines._radius_memo.cache_clear()
    calls = _count_linearize(monkeypatch)
    loops = []
    real = ic.closed_loop_poles
    monkeypatch.setattr(ic, "closed_loop_poles", lambda g, k: loops.append(k) or real(g, k))
    variant = PlantVariant(0.9, 0.05, "loose")
    ports = dict(inputs=[f"piezo_{i}" for i in (1, 2, 3)], outputs=[f"pz_{i}" for i in (1, 2, 3)])
    k = control.ss([], [], [], -0.1 * np.eye(3), 1e-3, **ports)
    same_k = control.ss([], [], [], -0.1 * np.eye(3), 1e-3, **ports)
    other_k = control.ss([], [], [], -0.2 * np.eye(3), 1e-3, **ports)
    # The same variant built twice (two episodes, two tasks), the same controller twice.
    a = build_variant_plant(nominal, variant, 9)
    b = build_variant_plant(nominal, variant, 9)
    r = baselines.loop_spectral_radius(a, k)
    assert baselines.loop_spectral_radius(b, same_k) == r
    assert (len(calls), len(loops)) == (1, 1)
    # Another controller on the same plant: a new loop, no new linearisation.
    baselines.loop_spectral_radius(b, other_k)
    assert (len(calls), len(loops)) == (1, 2)
    # Another roving mass is another plant (the mass is in the compiled model only).
    baselines.loop_spectral_radius(
        build_variant_plant(nominal, PlantVariant(0.9, 0.0, "loose"), 9), k
    )
    assert (len(calls), len(loops)) == (2, 3)


def test_cautious_budget_search_shares_one_memo_and_checks_a_design_once(monkeypatch):
    import control

    import cvip_sim.control.design as cd
    import cvip_sim.control.interconnect as ic

    env = make("cvip/Isolation-v1", duration=0.1)
    plant = baselines._nominal_plant(env)
    shaping = env.unwrapped.core.disturbance.shaping(plant.control_rate)
    key = baselines._DesignKey(plant, tuple(np.asarray(m, float) for m in shaping))
    ports = dict(inputs=[f"piezo_{i}" for i in (1, 2, 3)], outputs=[f"pz_{i}" for i in (1, 2, 3)])
    # Budgets 8 and 4 stop at the same design (unstable on the grid), 2 V at another.
    gains = {8.0: 1.0, 4.0: 1.0, 2.0: 0.5}
    memos = []

    def fake_design(kind, lin, dist, *, variants, noise_model, command_limit, memo):
        assert kind == "cautious" and len(variants) == 2
        memos.append(memo)
        return control.ss([], [], [], gains[command_limit] * np.eye(3), 1e-3, **ports)

    checks = []

    def fake_poles(g, k):
        checks.append(k)
        return np.array([1.01 if k.D[0, 0] == 1.0 else 0.99])

    monkeypatch.setattr(cd, "design_controller", fake_design)
    monkeypatch.setattr(ic, "closed_loop_poles", fake_poles)
    monkeypatch.setattr(baselines, "_stability_grid", lambda plant: ["g1", "g2", "g3"])
    k = baselines._design.__wrapped__("cautious", key)
    assert k.D[0, 0] == 0.5
    assert len(memos) == 3 and isinstance(memos[0], dict)
    assert all(m is memos[0] for m in memos)
    assert len(checks) == 2 * 3  # two distinct designs on three grid plants, not three
