<!--
  Table-top variant (the paper's setting): the arm plane is the world x-y plane, gravity
  (0, 0, -9.81) m/s^2 is perpendicular to it, so gravity does no work on the planar motion and the
  goal needs no holding torque. The table is a visual plane just below the arm (no collisions).
-->
<mujoco model="two_link_arm table top">
  <include file="two_link_arm.xml"/>

  <option gravity="0 0 -9.81"/>

  <statistic center="0.25 0.1 0" extent="0.7"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="90" elevation="-89"/>
  </visual>

  <asset>
    <texture name="table" type="2d" builtin="checker" rgb1="0.75 0.62 0.45" rgb2="0.70 0.57 0.40"
             width="300" height="300"/>
    <material name="table" texture="table" texrepeat="8 8" reflectance="0"/>
  </asset>

  <worldbody>
    <light name="top" pos="0.3 0.1 1.5" dir="0 0 -1" directional="true"/>
    <geom name="table" type="plane" size="0.8 0.8 0.01" pos="0.2 0.1 -0.04" material="table"
          contype="0" conaffinity="0"/>
    <camera name="top" pos="0.25 0.1 1.3" xyaxes="1 0 0 0 1 0"/>
  </worldbody>
</mujoco>
