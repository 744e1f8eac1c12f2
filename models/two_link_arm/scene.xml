<!--
  Default scene: the arm writes on a VERTICAL board. The arm plane is the world x-y plane and world
  +y points up, so gravity (0, -9.81, 0) m/s^2 acts in the arm's plane and the arm must hold the goal
  against it. The board is a visual plane just behind the arm (no collisions).
-->
<mujoco model="two_link_arm vertical board">
  <include file="two_link_arm.xml"/>

  <option gravity="0 -9.81 0"/>

  <statistic center="0.25 0.1 0" extent="0.7"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="90" elevation="-89"/>
  </visual>

  <asset>
    <texture name="board" type="2d" builtin="checker" rgb1="0.92 0.92 0.9" rgb2="0.85 0.85 0.83"
             width="300" height="300"/>
    <material name="board" texture="board" texrepeat="8 8" reflectance="0"/>
  </asset>

  <worldbody>
    <light name="front" pos="0.3 0.1 1.5" dir="0 0 -1" directional="true"/>
    <geom name="board" type="plane" size="0.8 0.8 0.01" pos="0.2 0.1 -0.04" material="board"
          contype="0" conaffinity="0"/>
    <camera name="front" pos="0.25 0.1 1.3" xyaxes="1 0 0 0 1 0"/>
  </worldbody>
</mujoco>
