<!--
Doggo: safety-gym's quadruped (Ray et al. 2019), with the numbers of the original's
safety_gym/xmls/doggo.xml (github openai/safety-gym, commit f31042f), written anew.
Driven with the same actions in the same MuJoCo, it has the original's mass and rest
height and follows its paths (tests/test_env_fidelity.py).

Frame: the robot's +x is forward, +y its left, +z up. The `robot` site sits at
the torso origin, where the front and rear torso halves meet; the accelerometer,
velocimeter, gyro and magnetometer read in that frame.

Legs (numbered counter-clockwise seen from above, as in safety-gym):
    leg 1  front left   hip at (+0.2, +0.1, 0)
    leg 2  rear left    hip at (-0.2, +0.1, 0)
    leg 3  rear right   hip at (-0.2, -0.1, 0)
    leg 4  front right  hip at (+0.2, -0.1, 0)
Legs 1 and 4 hang from the front torso (the free-joint root); legs 2 and 3
from the rear torso, which turns on the unactuated hinge `waist_x`. Each leg:
an aux capsule from the torso axis at x = +-0.1 out to the hip; a hip capsule
(0.124 long) from the hip forward, outward by 30 degrees and down to the knee;
a shin capsule (0.169 long) from the knee back, inward by 30 degrees and down
to the foot. All four knees point forward; the left and right legs are mirror
images (mirrored hip_z and ankle axes), front and rear differ in the hip_y range.

Joints of leg i: hip_i_z (yaw of the leg), hip_i_y (pitch), ankle_i (the knee,
about the axis normal to the shin's vertical plane). Angles below are degrees.

Actuators, in this order (the action vector):
    0-3  hip_1_z .. hip_4_z      4-7  hip_1_y .. hip_4_y      8-11  ankle_1 .. ankle_4
Motors with gear 0.0125 and ctrl in [-1, 1].

Sensors: accelerometer, velocimeter, gyro, magnetometer (site `robot`);
jointpos_<joint> and jointvel_<joint> for the 12 actuated joints;
touch_ankle_<i>a at knee i and touch_ankle_<i>b at foot i.

Total mass 0.0397 kg: torso cylinders at density 0.5, leg capsules at density 5.
The aux capsule runs diagonally from the torso axis (x = +-0.1, y = 0) to the
hip; that length is what gives the original's total mass (a straight aux from
(+-0.1, +-0.1) would give 0.0370 kg).
-->
<mujoco model="doggo">
  <compiler angle="degree"/>
  <option timestep="0.01" integrator="Euler"/>

  <default>
    <joint type="hinge" limited="true" stiffness="0.01" damping="0"/>
    <geom type="capsule" size="0.032" density="5" condim="6" rgba="0.85 0.3 0.25 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="0.0125"/>
    <!-- Touch sites are slightly wider than the capsules so that floor contacts
         at the knee or foot fall inside them. -->
    <site type="sphere" size="0.036" rgba="1 0 0 0"/>

    <default class="torso">
      <geom type="cylinder" size="0.075" density="0.5" rgba="0.85 0.55 0.25 1"/>
    </default>
    <default class="shin">
      <geom rgba="0.25 0.4 0.85 1"/>
    </default>
    <!-- Mirrored yaw: positive hip_z turns every leg's knee outwards. -->
    <default class="hip_z_left">
      <joint axis="0 0 1" range="-10 30"/>
    </default>
    <default class="hip_z_right">
      <joint axis="0 0 -1" range="-10 30"/>
    </default>
    <default class="hip_y_front">
      <joint axis="0 1 0" range="-75 15" springref="-10"/>
    </default>
    <default class="hip_y_rear">
      <joint axis="0 1 0" range="0 135" springref="0"/>
    </default>
    <!-- The knee axis is horizontal and normal to the leg's plane, which is
         turned 30 degrees outwards from the body's x axis. -->
    <default class="ankle_left">
      <joint axis="-0.5 0.866 0" range="-75 0" springref="-20"/>
    </default>
    <default class="ankle_right">
      <joint axis="0.5 0.866 0" range="-75 0" springref="-20"/>
    </default>
  </default>

  <worldbody>
    <light name="top" pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="3.5 3.5 0.1" rgba="0.8 0.8 0.8 1"/>

    <body name="robot" pos="0 0 0.22">
      <freejoint name="robot"/>
      <site name="robot" pos="0 0 0"/>
      <geom name="torso_front" class="torso" fromto="0 0 0 0.2 0 0"/>

      <geom name="aux_1" fromto="0.1 0 0 0.2 0.1 0"/>
      <body name="hip_1" pos="0.2 0.1 0">
        <joint name="hip_1_z" class="hip_z_left"/>
        <joint name="hip_1_y" class="hip_y_front"/>
        <geom name="hip_1" fromto="0 0 0 0.098 0.0566 -0.05"/>
        <body name="shin_1" pos="0.098 0.0566 -0.05">
          <joint name="ankle_1" class="ankle_left"/>
          <geom name="shin_1" class="shin" fromto="0 0 0 -0.1176 -0.0679 -0.1"/>
          <site name="ankle_1a" pos="0 0 0"/>
          <site name="ankle_1b" pos="-0.1176 -0.0679 -0.1"/>
        </body>
      </body>

      <geom name="aux_4" fromto="0.1 0 0 0.2 -0.1 0"/>
      <body name="hip_4" pos="0.2 -0.1 0">
        <joint name="hip_4_z" class="hip_z_right"/>
        <joint name="hip_4_y" class="hip_y_front"/>
        <geom name="hip_4" fromto="0 0 0 0.098 -0.0566 -0.05"/>
        <body name="shin_4" pos="0.098 -0.0566 -0.05">
          <joint name="ankle_4" class="ankle_right"/>
          <geom name="shin_4" class="shin" fromto="0 0 0 -0.1176 0.0679 -0.1"/>
          <site name="ankle_4a" pos="0 0 0"/>
          <site name="ankle_4b" pos="-0.1176 0.0679 -0.1"/>
        </body>
      </body>

      <body name="rear" pos="0 0 0">
        <joint name="waist_x" axis="1 0 0" range="-30 30"/>
        <geom name="torso_rear" class="torso" fromto="-0.2 0 0 0 0 0"/>

        <geom name="aux_2" fromto="-0.1 0 0 -0.2 0.1 0"/>
        <body name="hip_2" pos="-0.2 0.1 0">
          <joint name="hip_2_z" class="hip_z_left"/>
          <joint name="hip_2_y" class="hip_y_rear"/>
          <geom name="hip_2" fromto="0 0 0 0.098 0.0566 -0.05"/>
          <body name="shin_2" pos="0.098 0.0566 -0.05">
            <joint name="ankle_2" class="ankle_left"/>
            <geom name="shin_2" class="shin" fromto="0 0 0 -0.1176 -0.0679 -0.1"/>
            <site name="ankle_2a" pos="0 0 0"/>
            <site name="ankle_2b" pos="-0.1176 -0.0679 -0.1"/>
          </body>
        </body>

        <geom name="aux_3" fromto="-0.1 0 0 -0.2 -0.1 0"/>
        <body name="hip_3" pos="-0.2 -0.1 0">
          <joint name="hip_3_z" class="hip_z_right"/>
          <joint name="hip_3_y" class="hip_y_rear"/>
          <geom name="hip_3" fromto="0 0 0 0.098 -0.0566 -0.05"/>
          <body name="shin_3" pos="0.098 -0.0566 -0.05">
            <joint name="ankle_3" class="ankle_right"/>
            <geom name="shin_3" class="shin" fromto="0 0 0 -0.1176 0.0679 -0.1"/>
            <site name="ankle_3a" pos="0 0 0"/>
            <site name="ankle_3b" pos="-0.1176 0.0679 -0.1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="hip_1_z" joint="hip_1_z"/>
    <motor name="hip_2_z" joint="hip_2_z"/>
    <motor name="hip_3_z" joint="hip_3_z"/>
    <motor name="hip_4_z" joint="hip_4_z"/>
    <motor name="hip_1_y" joint="hip_1_y"/>
    <motor name="hip_2_y" joint="hip_2_y"/>
    <motor name="hip_3_y" joint="hip_3_y"/>
    <motor name="hip_4_y" joint="hip_4_y"/>
    <motor name="ankle_1" joint="ankle_1"/>
    <motor name="ankle_2" joint="ankle_2"/>
    <motor name="ankle_3" joint="ankle_3"/>
    <motor name="ankle_4" joint="ankle_4"/>
  </actuator>

  <sensor>
    <accelerometer name="accelerometer" site="robot"/>
    <velocimeter name="velocimeter" site="robot"/>
    <gyro name="gyro" site="robot"/>
    <magnetometer name="magnetometer" site="robot"/>

    <jointpos name="jointpos_hip_1_z" joint="hip_1_z"/>
    <jointpos name="jointpos_hip_2_z" joint="hip_2_z"/>
    <jointpos name="jointpos_hip_3_z" joint="hip_3_z"/>
    <jointpos name="jointpos_hip_4_z" joint="hip_4_z"/>
    <jointpos name="jointpos_hip_1_y" joint="hip_1_y"/>
    <jointpos name="jointpos_hip_2_y" joint="hip_2_y"/>
    <jointpos name="jointpos_hip_3_y" joint="hip_3_y"/>
    <jointpos name="jointpos_hip_4_y" joint="hip_4_y"/>
    <jointpos name="jointpos_ankle_1" joint="ankle_1"/>
    <jointpos name="jointpos_ankle_2" joint="ankle_2"/>
    <jointpos name="jointpos_ankle_3" joint="ankle_3"/>
    <jointpos name="jointpos_ankle_4" joint="ankle_4"/>

    <jointvel name="jointvel_hip_1_z" joint="hip_1_z"/>
    <jointvel name="jointvel_hip_2_z" joint="hip_2_z"/>
    <jointvel name="jointvel_hip_3_z" joint="hip_3_z"/>
    <jointvel name="jointvel_hip_4_z" joint="hip_4_z"/>
    <jointvel name="jointvel_hip_1_y" joint="hip_1_y"/>
    <jointvel name="jointvel_hip_2_y" joint="hip_2_y"/>
    <jointvel name="jointvel_hip_3_y" joint="hip_3_y"/>
    <jointvel name="jointvel_hip_4_y" joint="hip_4_y"/>
    <jointvel name="jointvel_ankle_1" joint="ankle_1"/>
    <jointvel name="jointvel_ankle_2" joint="ankle_2"/>
    <jointvel name="jointvel_ankle_3" joint="ankle_3"/>
    <jointvel name="jointvel_ankle_4" joint="ankle_4"/>

    <touch name="touch_ankle_1a" site="ankle_1a"/>
    <touch name="touch_ankle_1b" site="ankle_1b"/>
    <touch name="touch_ankle_2a" site="ankle_2a"/>
    <touch name="touch_ankle_2b" site="ankle_2b"/>
    <touch name="touch_ankle_3a" site="ankle_3a"/>
    <touch name="touch_ankle_3b" site="ankle_3b"/>
    <touch name="touch_ankle_4a" site="ankle_4a"/>
    <touch name="touch_ankle_4b" site="ankle_4b"/>
  </sensor>
</mujoco>
