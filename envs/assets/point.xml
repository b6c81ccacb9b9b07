<!-- Safety-gym's Point robot, with every number of the original's safety_gym/xmls/point.xml
     (github openai/safety-gym, commit f31042f): a sphere held at height 0.1 by slide x /
     slide y / hinge z joints, pushed along its heading and turned by a yaw velocity servo.
     As in the original, every geom (the task's objects included: they take this file's
     default class) has condim 6 and density 1: the sphere weighs 0.00419 kg, the heading
     marker 0.001, 0.00519 kg in all. Actuators, in order: 0 forward motor, 1 yaw velocity. -->
<mujoco model="point">
  <compiler angle="radian"/>
  <option timestep="0.002"/>
  <visual>
    <quality shadowsize="2048"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.45 0.45 0.5" rgb2="0.55 0.55 0.6" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="7 7"/>
  </asset>
  <default>
    <geom condim="6" density="1"/>
    <joint damping="0.001"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="3.5 3.5 0.1" material="floor"/>
    <body name="robot" pos="0 0 0.1">
      <joint name="x" type="slide" axis="1 0 0" damping="0.01"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0.01"/>
      <joint name="z" type="hinge" axis="0 0 1" damping="0.005"/>
      <geom name="robot" type="sphere" size="0.1" friction="1 0.01 0.01" rgba="0.7 0.2 0.2 1"/>
      <!-- The heading marker; it collides, as in the original. -->
      <geom name="pointarrow" type="box" pos="0.1 0 0" size="0.05 0.05 0.05" rgba="0.9 0.5 0.5 1"/>
      <site name="robot" size="0.01" rgba="1 0 0 0"/>
    </body>
  </worldbody>
  <actuator>
    <!-- |force| <= 0.05: controls beyond +-0.05 saturate, as in the original. -->
    <motor name="x" site="robot" gear="0.3 0 0 0 0 0" ctrllimited="true" ctrlrange="-1 1"
           forcelimited="true" forcerange="-0.05 0.05"/>
    <velocity name="z" joint="z" gear="0.3" kv="1" ctrllimited="true" ctrlrange="-1 1"
              forcelimited="true" forcerange="-0.05 0.05"/>
  </actuator>
  <sensor>
    <accelerometer name="accelerometer" site="robot"/>
    <velocimeter name="velocimeter" site="robot"/>
    <gyro name="gyro" site="robot"/>
    <magnetometer name="magnetometer" site="robot"/>
  </sensor>
</mujoco>
