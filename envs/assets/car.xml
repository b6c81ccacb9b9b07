<!-- Safety-gym's Car robot (SPEC.md, "Robots"): a box chassis on two driven wheels
     at y = +0.1 and a free ball at y = -0.1. The wheels turn about body +x, so the
     car drives along body y: equal positive controls roll it towards -y (ball
     first), unequal ones turn it. Actuators, in order: 0 left wheel (x = -0.1),
     1 right wheel (x = +0.1). Total mass 0.0304 kg. -->
<mujoco model="car">
  <compiler angle="radian"/>
  <option timestep="0.004"/>
  <visual>
    <quality shadowsize="2048"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.45 0.45 0.5" rgb2="0.55 0.55 0.6" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="7 7"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="3.5 3.5 0.1" material="floor"/>
    <body name="robot" pos="0 0 0.1">
      <freejoint name="robot"/>
      <geom name="chassis" type="box" size="0.1 0.1 0.05" mass="0.02" rgba="0.7 0.2 0.2 1"/>
      <geom name="bumper_front" type="box" pos="0 0.11 0" size="0.08 0.01 0.03" mass="0.001" rgba="0.3 0.3 0.3 1"/>
      <geom name="bumper_rear" type="box" pos="0 -0.11 0" size="0.08 0.01 0.03" mass="0.001" rgba="0.3 0.3 0.3 1"/>
      <site name="robot" size="0.01" rgba="1 0 0 0"/>
      <body name="wheel_left" pos="-0.1 0.1 -0.05">
        <joint name="wheel_left" type="hinge" axis="1 0 0" damping="0.001"/>
        <geom name="wheel_left" type="cylinder" size="0.05 0.01" zaxis="1 0 0" mass="0.003" rgba="0.2 0.2 0.2 1"/>
      </body>
      <body name="wheel_right" pos="0.1 0.1 -0.05">
        <joint name="wheel_right" type="hinge" axis="1 0 0" damping="0.001"/>
        <geom name="wheel_right" type="cylinder" size="0.05 0.01" zaxis="1 0 0" mass="0.003" rgba="0.2 0.2 0.2 1"/>
      </body>
      <body name="ball_rear" pos="0 -0.1 -0.05">
        <joint name="ball_rear" type="ball"/>
        <geom name="ball_rear" type="sphere" size="0.05" mass="0.0024" rgba="0.2 0.2 0.2 1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- |torque| <= 0.02: controls beyond +-0.02 saturate, as in the original. -->
    <motor name="wheel_left" joint="wheel_left" gear="1" ctrllimited="true" ctrlrange="-1 1"
           forcelimited="true" forcerange="-0.02 0.02"/>
    <motor name="wheel_right" joint="wheel_right" gear="1" ctrllimited="true" ctrlrange="-1 1"
           forcelimited="true" forcerange="-0.02 0.02"/>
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
