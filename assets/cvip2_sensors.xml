<!-- Sensors. acc_j: massless triaxial accelerometers at mount_j, proper acceleration in
     the triad frame triad_j (the mount frame turned by the triad's small misalignment;
     an aligned triad reads +9.81 m/s^2 on z at rest). Ground truth at the cold plate and
     the point of interest: framelinacc / frameangacc in world coordinates (see
     cvip_sim.model for whether gravity is included). stack_j_length / stack_j_velocity:
     what cvip_sim.model.stack_forces needs for the piezo sensor elements. -->
<mujoco>
  <custom>
    <!-- 1: cvip_sim.model.stack_forces adds the zero-order-hold term k dt / 2 dL/dt (see
         SimulationParams.piezo_hold_correction); 0: plain tendon force. Set by the builder. -->
    <numeric name="piezo_hold_correction" data="0"/>
  </custom>
  <sensor>
    <accelerometer name="acc_1" site="triad_1"/>
    <accelerometer name="acc_2" site="triad_2"/>
    <accelerometer name="acc_3" site="triad_3"/>
    <accelerometer name="acc_4" site="triad_4"/>
    <accelerometer name="acc_5" site="triad_5"/>
    <accelerometer name="acc_6" site="triad_6"/>
    <accelerometer name="acc_7" site="triad_7"/>
    <accelerometer name="acc_8" site="triad_8"/>
    <accelerometer name="acc_9" site="triad_9"/>
    <accelerometer name="acc_10" site="triad_10"/>
    <accelerometer name="acc_11" site="triad_11"/>
    <accelerometer name="acc_12" site="triad_12"/>
    <accelerometer name="acc_13" site="triad_13"/>
    <accelerometer name="acc_14" site="triad_14"/>
    <framelinacc name="cold_plate_linacc" objtype="site" objname="cold_plate"/>
    <frameangacc name="cold_plate_angacc" objtype="site" objname="cold_plate"/>
    <framelinacc name="poi_linacc" objtype="site" objname="poi"/>
    <frameangacc name="poi_angacc" objtype="site" objname="poi"/>
    <tendonpos name="stack_1_length" tendon="stack_1"/>
    <tendonpos name="stack_2_length" tendon="stack_2"/>
    <tendonpos name="stack_3_length" tendon="stack_3"/>
    <tendonvel name="stack_1_velocity" tendon="stack_1"/>
    <tendonvel name="stack_2_velocity" tendon="stack_2"/>
    <tendonvel name="stack_3_velocity" tendon="stack_3"/>
  </sensor>
</mujoco>
