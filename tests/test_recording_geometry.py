"""MjModel geoms and sites -> rerun primitive groups."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from cvip_sim.viz.model_geometry import model_geometry, wxyz_to_xyzw

XML = """
<mujoco>
  <asset>
    <material name="steel" rgba="0.1 0.2 0.3 1"/>
    <hfield name="ground" nrow="3" ncol="3" size="1 1 0.1 0.1"/>
  </asset>
  <worldbody>
    <geom type="hfield" hfield="ground"/>
    <body pos="0 0 1">
      <freejoint/>
      <geom type="box" size=".1 .2 .3" material="steel"/>
      <geom type="box" size=".1 .1 .1" material="steel" rgba="1 0 0 1"/>
      <geom name="ghost" type="sphere" size=".05" rgba="1 1 1 0"/>
      <geom name="egg" type="ellipsoid" size=".1 .2 .3" euler="0 0 90"/>
      <site pos="0 0 .3"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def bodies():
    return model_geometry(mujoco.MjModel.from_xml_string(XML))


def test_material_colour_applies_only_to_default_rgba(bodies):
    (boxes,) = [g for g in bodies[1].groups if g.kind == "box"]
    np.testing.assert_allclose(boxes.rgba, [[0.1, 0.2, 0.3, 1], [1, 0, 0, 1]], atol=1e-6)
    np.testing.assert_allclose(boxes.dims, [[0.1, 0.2, 0.3], [0.1, 0.1, 0.1]])


def test_unnamed_items_get_stable_names_and_skips_are_reported(bodies):
    assert bodies[0].name == "world" and bodies[1].name == "body1"
    assert bodies[0].skipped == ("geom0 (type mjGEOM_HFIELD)",)
    assert bodies[1].skipped == ("ghost (transparent)",)
    assert bodies[1].sites.names == ("site0",)
    np.testing.assert_allclose(bodies[1].sites.positions, [[0, 0, 0.3]])


def test_ellipsoid_keeps_semi_axes_and_orientation(bodies):
    (egg,) = [g for g in bodies[1].groups if g.kind == "ellipsoid"]
    np.testing.assert_allclose(egg.dims, [[0.1, 0.2, 0.3]])
    # 90 deg about z, scalar-last
    c = np.sqrt(0.5)
    np.testing.assert_allclose(np.abs(egg.quats_xyzw), [[0, 0, c, c]], atol=1e-9)


def test_quaternion_reorder_and_type_check():
    np.testing.assert_array_equal(wxyz_to_xyzw(np.array([1.0, 2, 3, 4])), [2, 3, 4, 1])
    with pytest.raises(TypeError, match=r"mujoco\.MjModel"):
        model_geometry("model.xml")
