"""Rigid-body conversion of triad readings (thesis 2-2-8) against explicit kinematics."""

import control
import numpy as np
import pytest

from ident.rigid_body import (
    DOF_NAMES,
    MountFrames,
    apply_output_gain,
    height_transfer_gain,
    measurable_gain,
    measurable_to_rigid_body,
    mount_frames,
    rigid_body_gain,
    rotate_to_centre,
    transfer_to_height,
    triads_to_rigid_body,
)

R_S = 0.085  # a realistic centre-to-rim distance, m


def _motion(rng, n, omega_scale):
    a = rng.standard_normal((n, 3))
    alpha = rng.standard_normal((n, 3))
    omega = omega_scale * rng.standard_normal((n, 3))
    return a, alpha, omega


def _point_acc(a, alpha, omega, p):
    """Exact rigid-body acceleration of body point p: a + alpha x p + omega x (omega x p)."""
    p = np.broadcast_to(p, a.shape)
    return a + np.cross(alpha, p) + np.cross(omega, np.cross(omega, p))


def _readings(frames, a, alpha, omega):
    """Each triad reads the point acceleration in its own mount frame (Eq. 2-78 inverted)."""
    cols = []
    for p, rot in zip(frames.origins, frames.rotations, strict=True):
        cols.append(_point_acc(a, alpha, omega, p) @ rot)  # R^T acc, row-wise
    return np.concatenate(cols, axis=1)


def _approx_error(omega, h):
    """Closed-form error of the thesis approximation (Eqs. 2-85/86, 2-94) at height h."""
    wx, wy, wz = omega.T
    err = np.zeros((omega.shape[0], 6))  # columns alpha_x .. alpha_z, a_x .. a_z
    err[:, 0] = wy * wz
    err[:, 1] = -wx * wz
    err[:, 3] = -2 * h * wx * wz
    err[:, 4] = -2 * h * wy * wz
    err[:, 5] = -2 * h * wz**2
    return err


def test_mount_frames_match_eq_2_79():
    f = mount_frames(R_S, "table")
    assert f.positions == (1, 2, 3, 4, 5, 6, 7)
    np.testing.assert_allclose(f.origins[0], 0.0)
    for j in range(2, 8):
        a = (j - 2) * np.pi / 3
        k = f.index(j)
        np.testing.assert_allclose(f.origins[k], [-R_S * np.cos(a), -R_S * np.sin(a), 0.0])
        # rim x-axis points at the centre
        x_axis = f.rotations[k][:, 0]
        np.testing.assert_allclose(x_axis * R_S, -f.origins[k], atol=1e-15)
        assert np.isclose(f.rotations[k][2, 2], 1.0)
    assert mount_frames(R_S, "payload").positions == tuple(range(8, 15))


def test_full_grid_gain_equals_closed_form_of_listing_b9():
    f = mount_frames(R_S)
    ang = np.concatenate([[0.0], np.arange(6) * np.pi / 3])
    c = np.vstack([np.r_[0, np.cos(ang[1:])], np.r_[0, np.sin(ang[1:])], np.ones(7)])
    r_v = np.zeros((21, 21))
    for k in range(7):
        r_v[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] = f.rotations[k]
    w_thesis = np.kron(np.diag([-2 / (6 * R_S), -2 / (6 * R_S), 1 / 7]) @ c, np.eye(3)) @ r_v
    np.testing.assert_allclose(measurable_gain(f), w_thesis, atol=1e-12)


def test_full_grid_rows_match_eq_2_91():
    f = mount_frames(R_S)
    t = rigid_body_gain(f)
    np.testing.assert_allclose(t[:, 0:3], np.vstack([np.zeros((3, 3)), np.eye(3) / 7]), atol=1e-14)
    for j in range(2, 8):
        a = (j - 2) * np.pi / 3
        cj, sj = np.cos(a), np.sin(a)
        block = np.array(
            [
                [0, 0, -2 * sj / (6 * R_S)],
                [0, 0, 2 * cj / (6 * R_S)],
                [0, -1 / (6 * R_S), 0],
                [cj / 7, -sj / 7, 0],
                [sj / 7, cj / 7, 0],
                [0, 0, 1 / 7],
            ]
        )
        k = 3 * (j - 1)
        np.testing.assert_allclose(t[:, k : k + 3], block, atol=1e-12)


def test_full_grid_recovers_motion_without_angular_velocity():
    rng = np.random.default_rng(1)
    f = mount_frames(R_S)
    a, alpha, omega = _motion(rng, 200, 0.0)
    acc = triads_to_rigid_body(_readings(f, a, alpha, omega), f)
    np.testing.assert_allclose(acc, np.hstack([alpha, a]), atol=1e-10, rtol=0)


def test_full_grid_with_angular_velocity_has_the_documented_error():
    rng = np.random.default_rng(2)
    f = mount_frames(R_S)
    a, alpha, omega = _motion(rng, 200, 0.1)
    acc = triads_to_rigid_body(_readings(f, a, alpha, omega), f)
    err = acc - np.hstack([alpha, a])
    np.testing.assert_allclose(err, _approx_error(omega, 0.0), atol=1e-10, rtol=0)
    # the error is second order: nonzero for this motion, vanishing for omega_z = 0
    assert np.max(np.abs(err)) > 1e-4
    omega[:, 2] = 0.0
    acc = triads_to_rigid_body(_readings(f, a, alpha, omega), f)
    np.testing.assert_allclose(acc, np.hstack([alpha, a]), atol=1e-10, rtol=0)


@pytest.mark.parametrize(
    "positions", [(1, 2, 4), (3, 5, 7), (2, 3, 4), (2, 3, 4, 5, 6), (1, 6, 7, 3)]
)
def test_subsets_recover_motion(positions):
    rng = np.random.default_rng(3)
    f = mount_frames(R_S).select(positions)
    a, alpha, omega = _motion(rng, 100, 0.1)
    acc = triads_to_rigid_body(_readings(f, a, alpha, omega), f, height=0.3)
    exact = np.hstack([alpha, _point_acc(a, alpha, omega, [0, 0, 0.3])])
    np.testing.assert_allclose(acc - exact, _approx_error(omega, 0.3), atol=1e-10, rtol=0)


def test_payload_subset_with_world_frames():
    """Frames from a world frame (as the simulator's sites) via relative_to."""
    rng = np.random.default_rng(4)
    local = mount_frames(0.04, "payload")
    yaw = 0.3
    c, s = np.cos(yaw), np.sin(yaw)
    rc = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    centre = np.array([0.01, -0.02, 0.42])
    world = MountFrames(
        local.positions,
        centre + local.origins @ rc.T,
        np.einsum("ab,kbc->kac", rc, local.rotations),
    )
    rel = world.relative_to(8)
    np.testing.assert_allclose(rel.origins, local.origins, atol=1e-14)
    np.testing.assert_allclose(rel.rotations, local.rotations, atol=1e-14)
    f = rel.select((9, 11, 13))
    a, alpha, omega = _motion(rng, 50, 0.0)
    acc = triads_to_rigid_body(_readings(f, a, alpha, omega), f, height=0.1)
    exact = np.hstack([alpha, a + np.cross(alpha, [0, 0, 0.1])])
    np.testing.assert_allclose(acc, exact, atol=1e-10, rtol=0)


def test_height_transfer_matches_kinematics():
    rng = np.random.default_rng(5)
    f = mount_frames(R_S)
    a, alpha, omega = _motion(rng, 100, 0.0)
    for h in (-0.12, 0.0, 0.25):
        acc = triads_to_rigid_body(_readings(f, a, alpha, omega), f, height=h)
        a_p = a + np.cross(alpha, np.array([0.0, 0.0, h]))
        np.testing.assert_allclose(acc, np.hstack([alpha, a_p]), atol=1e-10, rtol=0)
        # the 6-DOF transfer gives the same point from the sensor-plane acceleration
        moved = transfer_to_height(np.hstack([alpha, a]), h)
        np.testing.assert_allclose(moved, np.hstack([alpha, a_p]), atol=1e-12, rtol=0)
    # with angular velocity the thesis' a_z keeps h (y1 + y5); the 6-DOF transfer drops it
    s_h = measurable_to_rigid_body(0.2)
    extra = s_h - height_transfer_gain(0.2) @ measurable_to_rigid_body(0.0)
    expected = np.zeros((6, 9))
    expected[5, 0] = expected[5, 4] = 0.2
    np.testing.assert_allclose(extra, expected, atol=1e-15)


def test_rotate_to_centre_undoes_mount_rotation():
    rng = np.random.default_rng(6)
    f = mount_frames(R_S)
    vec = rng.standard_normal((5, 3))
    local = np.concatenate([vec @ rot for rot in f.rotations], axis=1)
    out = rotate_to_centre(local, f)
    np.testing.assert_allclose(out, np.tile(vec, 7), atol=1e-14)
    assert out.shape == local.shape


def test_gravity_enters_linear_acceleration_only():
    f = mount_frames(R_S)
    at_rest = np.tile([0.0, 0.0, 9.81], 7)
    acc = triads_to_rigid_body(at_rest, f)
    np.testing.assert_allclose(acc, [0, 0, 0, 0, 0, 9.81], atol=1e-12)


def test_accuracy_does_not_depend_on_grid_scale():
    rng = np.random.default_rng(7)
    a, alpha, omega = _motion(rng, 20, 0.0)
    for radius in (1e-3, 1.0, 1e3):
        f = mount_frames(radius).select((1, 2, 3))
        acc = triads_to_rigid_body(_readings(f, a, alpha, omega), f)
        np.testing.assert_allclose(acc, np.hstack([alpha, a]), rtol=1e-9, atol=1e-9)


def test_apply_output_gain_to_statespace():
    rng = np.random.default_rng(8)
    f = mount_frames(R_S).select((1, 3, 5, 7))
    names = [f"acc_{p}_{ax}" for p in f.positions for ax in "xyz"]
    g = control.ss(
        0.5 * np.eye(2), rng.standard_normal((2, 1)), rng.standard_normal((13, 2)),
        rng.standard_normal((13, 1)), 0.001, inputs=["u"], outputs=[*names, "piezo"],
    )  # fmt: skip
    t = rigid_body_gain(f, 0.1)
    g6 = apply_output_gain(g, t, names)
    assert list(g6.output_labels) == list(DOF_NAMES)
    assert g6.dt == 0.001
    np.testing.assert_allclose(g6.C, t @ g.C[:12], atol=1e-14)
    np.testing.assert_allclose(g6.D, t @ g.D[:12], atol=1e-14)
    with pytest.raises(KeyError, match="nope"):
        apply_output_gain(g, t, [*names[:-1], "nope"])
    with pytest.raises(ValueError, match="gain must have shape"):
        apply_output_gain(g, t[:, :-1], names)


@pytest.mark.parametrize(
    ("positions", "match"),
    [((1, 2, 5), r"\(1, 2, 5\) are collinear"), ((8, 9, 12), "collinear"), ((2, 5), "at least 3")],
)
def test_rank_deficient_subsets_raise_naming_positions(positions, match):
    grid = "payload" if positions[0] >= 8 else "table"
    f = mount_frames(R_S, grid).select(positions)
    with pytest.raises(ValueError, match=match):
        rigid_body_gain(f)


def test_bad_inputs_raise():
    f = mount_frames(R_S)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 21\)"):
        triads_to_rigid_body(np.zeros((4, 20)), f)
    with pytest.raises(ValueError, match="readings"):
        triads_to_rigid_body(1.0, f)
    with pytest.raises(ValueError, match="NaN"):
        triads_to_rigid_body(np.full(21, np.nan), f)
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\)"):
        transfer_to_height(np.zeros((3, 5)), 0.1)
    with pytest.raises(ValueError, match="height"):
        rigid_body_gain(f, np.nan)
    with pytest.raises(ValueError, match="grid"):
        mount_frames(R_S, "tabel")
    with pytest.raises(ValueError, match="radius"):
        mount_frames(-1.0)
    with pytest.raises(KeyError, match="position 9"):
        f.select((1, 9))
    with pytest.raises(ValueError, match="proper rotation"):
        MountFrames((1,), np.zeros((1, 3)), np.diag([1.0, 1.0, -1.0])[None])
    with pytest.raises(ValueError, match="origins must have shape"):
        MountFrames((1, 2), np.zeros((1, 3)), np.tile(np.eye(3), (2, 1, 1)))
    with pytest.raises(ValueError, match="unique"):
        MountFrames((1, 1), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)))
    lifted = f.origins.copy()
    lifted[3, 2] = 0.01
    tilted = MountFrames(f.positions, lifted, f.rotations)
    with pytest.raises(ValueError, match=r"mounts \[4\] are not in the plane"):
        rigid_body_gain(tilted)


def test_inputs_are_not_mutated():
    f = mount_frames(R_S)
    y = np.ones((3, 21))
    before = y.copy()
    triads_to_rigid_body(y, f)
    rotate_to_centre(y, f)
    np.testing.assert_array_equal(y, before)
