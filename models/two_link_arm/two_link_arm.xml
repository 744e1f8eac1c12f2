<!--
  Planar two-link arm (shoulder + elbow hinges about z), MuJoCo Menagerie style.
  The arm moves in the x-y plane of its base; see README.md for every physical parameter.
  Link masses and inertias are computed by MuJoCo from the capsule geoms (solid capsules of the
  given mass); arm_imitation.arm.ArmConfig rewrites lengths, radii, masses, damping and limits.
-->
<mujoco model="two_link_arm">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="two_link_arm">
      <joint type="hinge" axis="0 0 1" damping="0.05" limited="true"/>
      <geom type="capsule" contype="0" conaffinity="0" group="2"/>
      <motor ctrllimited="true" gear="1"/>
      <site size="0.008" group="3"/>
    </default>
  </default>

  <asset>
    <material name="link_upper" rgba="0.25 0.45 0.75 1"/>
    <material name="link_fore" rgba="0.85 0.55 0.20 1"/>
    <material name="hub" rgba="0.2 0.2 0.2 1"/>
    <material name="tip" rgba="0.85 0.1 0.1 1"/>
  </asset>

  <worldbody>
    <body name="base" childclass="two_link_arm">
      <geom name="base_hub" type="cylinder" size="0.035 0.02" material="hub" mass="0.5"/>
      <body name="upper_arm">
        <joint name="shoulder" range="-3.0 3.0"/>
        <geom name="upper_arm" fromto="0 0 0 0.30 0 0" size="0.025" mass="1.178" material="link_upper"/>
        <body name="forearm" pos="0.30 0 0">
          <joint name="elbow" range="0.05 2.9"/>
          <geom name="forearm" fromto="0 0 0 0.25 0 0" size="0.02" mass="0.626" material="link_fore"/>
          <site name="end_effector" pos="0.25 0 0" material="tip"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="shoulder" class="two_link_arm" joint="shoulder" ctrlrange="-8 8"/>
    <motor name="elbow" class="two_link_arm" joint="elbow" ctrlrange="-3 3"/>
  </actuator>
</mujoco>
