<!--
  CVIP 2 on its shaker table (thesis P.J. Prins 2017, 2-2-1 and Figure 2-7).

  This file holds STRUCTURE AND NAMES ONLY. Every numeric value in it (masses, inertias,
  positions, orientations, sizes, joint stiffness and damping, tendon stiffness, gears,
  control ranges, timestep) is a placeholder: cvip_sim.model.build_model overwrites all
  of them from cvip_sim.params.PlatformParams through MjSpec (one source of truth). Do not
  tune numbers here; change the parameters instead.

  Kinematic tree (z up, origin = table sensor-plane centre = mount_1):
    world
    `- table        6 joints (tightened / loose suspension; removed for table="rigid")
       `- pedestal  rigid on the table; site cold_plate at its bottom centre
          `- ring   z, rx, ry on the passive layer (guided in x, y, rz)
             `- payload  6 joints: z, rx, ry carried by the three stack tendons,
                         x, y, rz by the stacks' shear stiffness (joint springs)
  The optional body "roving_sensor" is added by the builder at the mounted position.
-->
<mujoco model="cvip2_shaker">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="1e-4" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0" group="1"/>
    <site group="2" size="0.004"/>
    <joint limited="false"/>
  </default>

  <worldbody>
    <light name="top" pos="0 0 1.5" dir="0 0 -1"/>
    <body name="table" pos="0 0 0">
      <!-- Suspension at the elastic centre (placeholder pos); order x, y, z, rx, ry, rz. -->
      <joint name="table_x" type="slide" axis="1 0 0"/>
      <joint name="table_y" type="slide" axis="0 1 0"/>
      <joint name="table_z" type="slide" axis="0 0 1"/>
      <joint name="table_rx" type="hinge" axis="1 0 0"/>
      <joint name="table_ry" type="hinge" axis="0 1 0"/>
      <joint name="table_rz" type="hinge" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
      <geom name="table_top" type="cylinder" size="0.2 0.01" rgba="0.6 0.6 0.65 1"/>
      <!-- Voice-coil attachment points; each site's z axis is its force direction. -->
      <site name="vc_1"/>
      <site name="vc_2"/>
      <site name="vc_3"/>
      <!-- Accelerometer mounts 1..7, frames of thesis Eqs. 2-78/2-79, and the measuring axes
           of the triad on each (set by the builder). -->
      <site name="mount_1"/>
      <site name="triad_1"/>
      <site name="mount_2"/>
      <site name="triad_2"/>
      <site name="mount_3"/>
      <site name="triad_3"/>
      <site name="mount_4"/>
      <site name="triad_4"/>
      <site name="mount_5"/>
      <site name="triad_5"/>
      <site name="mount_6"/>
      <site name="triad_6"/>
      <site name="mount_7"/>
      <site name="triad_7"/>
      <body name="pedestal">
        <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
        <geom name="pedestal" type="cylinder" size="0.06 0.05" rgba="0.45 0.45 0.5 1"/>
        <site name="cold_plate"/>
        <body name="ring">
          <joint name="ring_z" type="slide" axis="0 0 1"/>
          <joint name="ring_rx" type="hinge" axis="1 0 0"/>
          <joint name="ring_ry" type="hinge" axis="0 1 0"/>
          <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
          <geom name="ring" type="cylinder" size="0.18 0.005" rgba="0.8 0.6 0.2 0.6"/>
          <site name="spring_1"/>
          <site name="spring_2"/>
          <site name="spring_3"/>
          <site name="stack_bottom_1"/>
          <site name="stack_bottom_2"/>
          <site name="stack_bottom_3"/>
          <body name="payload">
            <joint name="payload_x" type="slide" axis="1 0 0"/>
            <joint name="payload_y" type="slide" axis="0 1 0"/>
            <joint name="payload_z" type="slide" axis="0 0 1"/>
            <joint name="payload_rx" type="hinge" axis="1 0 0"/>
            <joint name="payload_ry" type="hinge" axis="0 1 0"/>
            <joint name="payload_rz" type="hinge" axis="0 0 1"/>
            <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
            <geom name="cvip_top" type="cylinder" size="0.06 0.006" rgba="0.2 0.5 0.8 1"/>
            <geom name="dummy_1" type="cylinder" size="0.05 0.008" rgba="0.3 0.3 0.3 1"/>
            <geom name="dummy_2" type="cylinder" size="0.05 0.008" rgba="0.35 0.35 0.35 1"/>
            <site name="stack_top_1"/>
            <site name="stack_top_2"/>
            <site name="stack_top_3"/>
            <!-- Accelerometer mounts 8..14 on the top dummy mass. -->
            <site name="mount_8"/>
            <site name="triad_8"/>
            <site name="mount_9"/>
            <site name="triad_9"/>
            <site name="mount_10"/>
            <site name="triad_10"/>
            <site name="mount_11"/>
            <site name="triad_11"/>
            <site name="mount_12"/>
            <site name="triad_12"/>
            <site name="mount_13"/>
            <site name="triad_13"/>
            <site name="mount_14"/>
            <site name="triad_14"/>
            <site name="poi"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <include file="cvip2_actuation.xml"/>
  <include file="cvip2_sensors.xml"/>
</mujoco>
