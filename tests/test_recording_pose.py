"""Motion magnification about a rest pose."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cvip_sim.viz.pose import magnify_poses, mean_pose


def _poses(rng, t=50, nbody=3, angle=1e-5):
    rest_p = rng.standard_normal((nbody, 3))
    rest_r = Rotation.random(nbody, rng=rng)
    dp = 1e-6 * rng.standard_normal((t, nbody, 3))
    dr = Rotation.from_rotvec(angle * rng.standard_normal((t * nbody, 3)))
    rot = dr * Rotation.concatenate([rest_r] * t)
    quat = rot.as_quat(scalar_first=True).reshape(t, nbody, 4)
    return rest_p + dp, quat, rest_p, rest_r.as_quat(scalar_first=True), dr


def test_magnification_one_is_identity_up_to_quaternion_sign():
    pos, quat, p0, q0, _ = _poses(np.random.default_rng(0))
    shown_p, shown_q = magnify_poses(pos, quat, p0, q0, 1.0)
    np.testing.assert_allclose(shown_p, pos, atol=1e-15)
    xyzw = np.concatenate([quat[..., 1:], quat[..., :1]], axis=-1)
    np.testing.assert_allclose(np.abs(np.sum(shown_q * xyzw, axis=-1)), 1.0, atol=1e-12)
    assert np.all(shown_q[..., 3] >= 0)


def test_rotation_vector_and_translation_scale_by_m():
    pos, quat, p0, q0, dr = _poses(np.random.default_rng(1))
    m = 3e3
    shown_p, shown_q = magnify_poses(pos, quat, p0, q0, m)
    np.testing.assert_allclose(shown_p - p0, m * (pos - p0), rtol=1e-9, atol=1e-15)
    shown = Rotation.from_quat(shown_q.reshape(-1, 4))
    rest = Rotation.concatenate([Rotation.from_quat(q0, scalar_first=True)] * pos.shape[0])
    np.testing.assert_allclose(
        (shown * rest.inv()).as_rotvec(), m * dr.as_rotvec(), rtol=1e-8, atol=1e-12
    )


def test_caller_arrays_not_mutated():
    pos, quat, p0, q0, _ = _poses(np.random.default_rng(2))
    copies = [a.copy() for a in (pos, quat, p0, q0)]
    magnify_poses(pos, quat, p0, q0, 100.0)
    mean_pose(pos, quat)
    for a, b in zip((pos, quat, p0, q0), copies, strict=True):
        np.testing.assert_array_equal(a, b)


def test_mean_pose_of_symmetric_oscillation_is_the_centre():
    rng = np.random.default_rng(3)
    p0 = rng.standard_normal((2, 3))
    r0 = Rotation.random(2, rng=rng)
    phase = np.sin(np.linspace(0, 2 * np.pi, 64, endpoint=False))
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    dr = Rotation.from_rotvec(1e-4 * phase[:, None] * axis)
    quat = np.stack([(dr * r0[b]).as_quat(scalar_first=True) for b in range(2)], axis=1)
    quat[::2] *= -1  # q and -q are the same rotation
    pos = p0 + 1e-6 * phase[:, None, None]
    mp, mq = mean_pose(pos, quat)
    np.testing.assert_allclose(mp, p0, atol=1e-15)
    err = (Rotation.from_quat(mq, scalar_first=True) * r0.inv()).magnitude()
    assert np.all(err < 1e-9)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"magnification": 0.0}, "magnification must be"),
        ({"magnification": np.nan}, "magnification must be"),
        ({"quat": np.ones((5, 3, 4))}, "unit quaternions"),
        ({"quat": np.ones((5, 3, 3))}, r"quat_wxyz must have shape \(5, 3, 4\)"),
        (
            {"rest_pos": np.zeros((2, 3)), "rest_quat": np.tile([1.0, 0, 0, 0], (2, 1))},
            r"rest_pos must have shape \(3, 3\)",
        ),
        ({"pos": np.full((5, 3, 3), np.inf)}, "NaN or inf"),
    ],
)
def test_bad_input_raises(change, match):
    args = {
        "pos": np.zeros((5, 3, 3)),
        "quat": np.tile([1.0, 0, 0, 0], (5, 3, 1)),
        "rest_pos": np.zeros((3, 3)),
        "rest_quat": np.tile([1.0, 0, 0, 0], (3, 1)),
        "magnification": 10.0,
    } | change
    with pytest.raises(ValueError, match=match):
        magnify_poses(
            args["pos"], args["quat"], args["rest_pos"], args["rest_quat"], args["magnification"]
        )
