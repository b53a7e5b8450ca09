<!-- Piezo-stack tendons and the six actuators of the CVIP 2 set-up (values are placeholders
     set by cvip_sim.model.build_model from cvip_sim.params). Actuator order is a contract:
     vc_1, vc_2, vc_3 (ctrl = coil current, A), pz_1, pz_2, pz_3 (ctrl = piezo voltage, V). -->
<mujoco>
  <tendon>
    <!-- Each stack = actuator element in series with a sensor element: one axial spring
         (tendon stiffness = series stiffness) whose natural length the actuator changes. -->
    <spatial name="stack_1" width="0.004" rgba="0.9 0.2 0.2 1">
      <site site="stack_bottom_1"/>
      <site site="stack_top_1"/>
    </spatial>
    <spatial name="stack_2" width="0.004" rgba="0.9 0.2 0.2 1">
      <site site="stack_bottom_2"/>
      <site site="stack_top_2"/>
    </spatial>
    <spatial name="stack_3" width="0.004" rgba="0.9 0.2 0.2 1">
      <site site="stack_bottom_3"/>
      <site site="stack_top_3"/>
    </spatial>
  </tendon>

  <actuator>
    <!-- Voice coils: a force along the site's z axis, gear = force constant (N/A). -->
    <general name="vc_1" site="vc_1" gear="0 0 1 0 0 0"/>
    <general name="vc_2" site="vc_2" gear="0 0 1 0 0 0"/>
    <general name="vc_3" site="vc_3" gear="0 0 1 0 0 0"/>
    <!-- Piezo actuator elements: force k d V lengthening the stack, gear = k d (N/V). -->
    <general name="pz_1" tendon="stack_1" gear="1"/>
    <general name="pz_2" tendon="stack_2" gear="1"/>
    <general name="pz_3" tendon="stack_3" gear="1"/>
  </actuator>
</mujoco>
