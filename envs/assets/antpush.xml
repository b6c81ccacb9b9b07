<!--
  AntPush (HIRO, Nachum et al. 2018): the ant in a 5 x 5 maze of 8-unit cells
  with one movable block. Maze map (rows are y, columns x; r the ant's start,
  shifted to the origin, so cell (row i, col j) is centred at (8j - 16, 8i - 8)):

      1 1 1 1 1        row 0, y = -8
      1 0 r 1 1        row 1, y =  0
      1 0 B 0 1        row 2, y =  8
      1 1 0 1 1        row 3, y = 16
      1 1 1 1 1        row 4, y = 24

  Wall cells are boxes of half-size (4, 4, 2), merged below into 7 boxes (rows 0
  and 4; columns 0 and 4 of rows 1-3; cells (1, 3), (3, 1), (3, 3)). B is a box
  of half-size (3.96, 3.96, 2) on two unlimited slide joints. Ant: timestep
  0.02, RK4, 8 motors of gear 1 and ctrlrange +-30. The goal (0, 19) is a
  marker only: it has no geom that collides.
-->
<mujoco model="antpush">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="0.02" integrator="RK4"/>
  <visual>
    <global offwidth="480" offheight="480"/>
    <headlight ambient="0.2 0.2 0.2" diffuse="0.3 0.3 0.3"/>
  </visual>
  <default>
    <joint armature="1" damping="1" limited="true"/>
    <!-- solimp as HIRO's maze sets it whenever the map has a movable block: stiffer contacts. -->
    <geom conaffinity="0" condim="3" density="5.0" friction="1 0.5 0.5" margin="0.01"
          rgba="0.8 0.6 0.4 1" solimp=".995 .995 .01"/>
    <default class="wall">
      <geom type="box" size="4 4 2" conaffinity="1" contype="1" rgba="0.4 0.4 0.4 1"/>
    </default>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512"
             rgb1="0.75 0.85 0.75" rgb2="0.65 0.75 0.65"/>
    <material name="floor" texture="grid" texrepeat="20 20"/>
  </asset>
  <worldbody>
    <light directional="true" pos="0 8 60" dir="0 0 -1" diffuse="0.5 0.5 0.5" castshadow="false"/>
    <!-- Sees the whole maze (x in [-20, 20], y in [-12, 28]) straight from above at the default fovy 45. -->
    <camera name="top" pos="0 8 52" xyaxes="1 0 0 0 1 0"/>
    <geom name="floor" type="plane" pos="0 0 0" size="40 40 40" conaffinity="1" material="floor"/>

    <!-- The 19 wall cells of the map as 7 boxes, each the union of aligned, adjacent cells: the
         same solid for the ant and B, without seams inside a wall. One static body a box: the
         broadphase prunes each box by its own bounding box (walls in the world body, or in one
         shared body, go through the midphase instead, which timed slower). MuJoCo already
         skips static-static pairs (walls with walls or with the floor). -->
    <body name="wall_row_0" pos="0 -8 2"><geom name="wall_row_0" class="wall" size="20 4 2"/></body>
    <body name="wall_row_4" pos="0 24 2"><geom name="wall_row_4" class="wall" size="20 4 2"/></body>
    <body name="wall_col_0" pos="-16 8 2"><geom name="wall_col_0" class="wall" size="4 12 2"/></body>
    <body name="wall_col_4" pos="16 8 2"><geom name="wall_col_4" class="wall" size="4 12 2"/></body>
    <body name="wall_1_3" pos="8 0 2"><geom name="wall_1_3" class="wall"/></body>
    <body name="wall_3_1" pos="-8 16 2"><geom name="wall_3_1" class="wall"/></body>
    <body name="wall_3_3" pos="8 16 2"><geom name="wall_3_3" class="wall"/></body>

    <site name="goal" type="cylinder" pos="0 19 0.02" size="5 0.02" rgba="0.2 0.8 0.2 0.3"/>

    <!-- The ant comes first, so that qpos[:15] and qvel[:14] are the ant's alone. -->
    <body name="torso" pos="0 0 0.75">
      <camera name="track" mode="trackcom" pos="0 -3 0.3" xyaxes="1 0 0 0 0 1"/>
      <geom name="torso_geom" type="sphere" pos="0 0 0" size="0.25"/>
      <joint name="root" type="free" armature="0" damping="0" limited="false" margin="0.01" pos="0 0 0"/>
      <body name="front_left_leg" pos="0 0 0">
        <geom name="aux_1_geom" type="capsule" fromto="0 0 0 0.2 0.2 0" size="0.08"/>
        <body name="aux_1" pos="0.2 0.2 0">
          <joint name="hip_1" type="hinge" axis="0 0 1" pos="0 0 0" range="-30 30"/>
          <geom name="left_leg_geom" type="capsule" fromto="0 0 0 0.2 0.2 0" size="0.08"/>
          <body pos="0.2 0.2 0">
            <joint name="ankle_1" type="hinge" axis="-1 1 0" pos="0 0 0" range="30 70"/>
            <geom name="left_ankle_geom" type="capsule" fromto="0 0 0 0.4 0.4 0" size="0.08"/>
          </body>
        </body>
      </body>
      <body name="front_right_leg" pos="0 0 0">
        <geom name="aux_2_geom" type="capsule" fromto="0 0 0 -0.2 0.2 0" size="0.08"/>
        <body name="aux_2" pos="-0.2 0.2 0">
          <joint name="hip_2" type="hinge" axis="0 0 1" pos="0 0 0" range="-30 30"/>
          <geom name="right_leg_geom" type="capsule" fromto="0 0 0 -0.2 0.2 0" size="0.08"/>
          <body pos="-0.2 0.2 0">
            <joint name="ankle_2" type="hinge" axis="1 1 0" pos="0 0 0" range="-70 -30"/>
            <geom name="right_ankle_geom" type="capsule" fromto="0 0 0 -0.4 0.4 0" size="0.08"/>
          </body>
        </body>
      </body>
      <body name="back_leg" pos="0 0 0">
        <geom name="aux_3_geom" type="capsule" fromto="0 0 0 -0.2 -0.2 0" size="0.08"/>
        <body name="aux_3" pos="-0.2 -0.2 0">
          <joint name="hip_3" type="hinge" axis="0 0 1" pos="0 0 0" range="-30 30"/>
          <geom name="back_leg_geom" type="capsule" fromto="0 0 0 -0.2 -0.2 0" size="0.08"/>
          <body pos="-0.2 -0.2 0">
            <joint name="ankle_3" type="hinge" axis="-1 1 0" pos="0 0 0" range="-70 -30"/>
            <geom name="third_ankle_geom" type="capsule" fromto="0 0 0 -0.4 -0.4 0" size="0.08"/>
          </body>
        </body>
      </body>
      <body name="right_back_leg" pos="0 0 0">
        <geom name="aux_4_geom" type="capsule" fromto="0 0 0 0.2 -0.2 0" size="0.08"/>
        <body name="aux_4" pos="0.2 -0.2 0">
          <joint name="hip_4" type="hinge" axis="0 0 1" pos="0 0 0" range="-30 30"/>
          <geom name="rightback_leg_geom" type="capsule" fromto="0 0 0 0.2 -0.2 0" size="0.08"/>
          <body pos="0.2 -0.2 0">
            <joint name="ankle_4" type="hinge" axis="1 1 0" pos="0 0 0" range="30 70"/>
            <geom name="fourth_ankle_geom" type="capsule" fromto="0 0 0 0.4 -0.4 0" size="0.08"/>
          </body>
        </body>
      </body>
    </body>

    <!-- B of the map. Its two dofs follow the ant's in qpos/qvel and are not observed.
         Half-size 3.96 (HIRO's 0.99 shrink of its falling blocks), not 4: flush with the
         walls, the corner contacts (within the 0.02 of both margins) nudge B back by 0.02,
         then catch it with normals along x, and a push into the free cell (2, 3) jams. -->
    <body name="block" pos="0 8 2">
      <joint name="block_x" type="slide" axis="1 0 0" pos="0 0 0" armature="0" damping="0"
             limited="false" margin="0.01"/>
      <joint name="block_y" type="slide" axis="0 1 0" pos="0 0 0" armature="0" damping="0"
             limited="false" margin="0.01"/>
      <geom name="block_geom" type="box" size="3.96 3.96 2" mass="0.0002" conaffinity="1" contype="1"
            rgba="0.9 0.1 0.1 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="hip_4" ctrllimited="true" ctrlrange="-30 30" gear="1"/>
    <motor joint="ankle_4" ctrllimited="true" ctrlrange="-30 30" gear="1"/>
    <motor joint="hip_1" ctrllimited="true" ctrlrange="-30 30" gear="1"/>
    <motor joint="ankle_1" ctrllimited="true" ctrlrange="-30 30" gear="1"/>
    <motor joint="hip_2" ctrllimited="true" ctrlrange="-30 30" gear="1"/>
    <motor joint="ankle_2" ctrllimited="true" ctrlrange="-30 30" gear="1"/>
    <motor joint="hip_3" ctrllimited="true" ctrlrange="-30 30" gear="1"/>
    <motor joint="ankle_3" ctrllimited="true" ctrlrange="-30 30" gear="1"/>
  </actuator>
</mujoco>
