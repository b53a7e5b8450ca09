<!-- Sensors. acc_j: ideal massless triaxial accelerometers at mount_j, proper acceleration
     in the mount frame (reads +9.81 m/s^2 on z at rest). Ground truth at the cold plate and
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
    <accelerometer name="acc_1" site="mount_1"/>
    <accelerometer name="acc_2" site="mount_2"/>
    <accelerometer name="acc_3" site="mount_3"/>
    <accelerometer name="acc_4" site="mount_4"/>
    <accelerometer name="acc_5" site="mount_5"/>
    <accelerometer name="acc_6" site="mount_6"/>
    <accelerometer name="acc_7" site="mount_7"/>
    <accelerometer name="acc_8" site="mount_8"/>
    <accelerometer name="acc_9" site="mount_9"/>
    <accelerometer name="acc_10" site="mount_10"/>
    <accelerometer name="acc_11" site="mount_11"/>
    <accelerometer name="acc_12" site="mount_12"/>
    <accelerometer name="acc_13" site="mount_13"/>
    <accelerometer name="acc_14" site="mount_14"/>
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
