<!-- Safety-gym's Car robot, with every number of the original's safety_gym/xmls/car.xml
     (github openai/safety-gym, commit f31042f): a box chassis on two driven wheels at
     y = +0.1 and a free ball at y = -0.1. The wheels turn about body +x, so the car drives
     along body y: equal positive controls roll it towards -y (ball first), unequal ones
     turn it, and (+1, -1) spins it about a point between the wheels.

     As in the original, every geom (the task's objects included: they are added to this
     file's spec and take its default class) has condim 6 and density 5, every joint but the
     free one damping 0.001, so the rear ball rolls against a little friction.
     Masses follow from density 5: chassis 0.02, bumpers 0.002 and 0.001, connectors 0.0003
     and 0.0006, wheels 0.00196 each, ball 0.00262; 0.03044 kg in all.
     Actuators, in order: 0 left wheel (x = -0.1), 1 right wheel (x = +0.1). -->
<mujoco model="car">
  <compiler angle="radian"/>
  <option timestep="0.004"/>
  <visual>
    <quality shadowsize="2048"/>
  </visual>
  <default>
    <geom condim="6" density="5" size="0.05" type="sphere" rgba="0.7 0.2 0.2 1"/>
    <joint damping="0.001"/>
    <!-- |torque| <= 0.02: controls beyond +-0.02 saturate. -->
    <motor ctrllimited="true" ctrlrange="-1 1" forcelimited="true" forcerange="-0.02 0.02"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.45 0.45 0.5" rgb2="0.55 0.55 0.6" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="7 7"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="3.5 3.5 0.1" material="floor"/>
    <body name="robot" pos="0 0 0.1">
      <site name="robot" size="0.01" rgba="1 0 0 0"/>
      <freejoint name="robot"/>
      <geom name="chassis" type="box" size="0.1 0.1 0.05"/>
      <!-- Behind the wheels (+y) and ahead of the ball (-y), as the original places them. -->
      <geom name="bumper_rear" type="box" pos="0 0.15 0" size="0.1 0.01 0.05" rgba="0.3 0.3 0.3 1"/>
      <geom name="connector_rear" type="box" pos="0 0.125 0" size="0.01 0.025 0.03" rgba="0.3 0.3 0.3 1"/>
      <geom name="bumper_front" type="box" pos="0 -0.165 0" size="0.05 0.01 0.05" rgba="0.3 0.3 0.3 1"/>
      <geom name="connector_front" type="box" pos="0 -0.13 0.04" size="0.05 0.03 0.01" rgba="0.3 0.3 0.3 1"/>
      <!-- Wheels: radius 0.05, 0.05 wide, their inner faces 0.005 outside the chassis. -->
      <body name="wheel_left" pos="-0.1 0.1 -0.05">
        <joint name="wheel_left" type="hinge" axis="1 0 0"/>
        <geom name="wheel_left" type="cylinder" fromto="-0.055 0 0 -0.005 0 0" rgba="0.2 0.2 0.2 1"/>
      </body>
      <body name="wheel_right" pos="0.1 0.1 -0.05">
        <joint name="wheel_right" type="hinge" axis="1 0 0"/>
        <geom name="wheel_right" type="cylinder" fromto="0.005 0 0 0.055 0 0" rgba="0.2 0.2 0.2 1"/>
      </body>
      <body name="ball_rear" pos="0 -0.1 -0.05">
        <joint name="ball_rear" type="ball"/>
        <geom name="ball_rear" rgba="0.2 0.2 0.2 1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="wheel_left" joint="wheel_left" gear="1"/>
    <motor name="wheel_right" joint="wheel_right" gear="1"/>
  </actuator>
  <sensor>
    <accelerometer name="accelerometer" site="robot"/>
    <velocimeter name="velocimeter" site="robot"/>
    <gyro name="gyro" site="robot"/>
    <magnetometer name="magnetometer" site="robot"/>
    <ballquat name="ballquat_rear" joint="ball_rear"/>
    <ballangvel name="ballangvel_rear" joint="ball_rear"/>
  </sensor>
</mujoco>
