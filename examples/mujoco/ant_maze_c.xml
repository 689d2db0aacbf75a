<!-- ites: the HIRO/HRAC ant in the SafeAntMaze-C maze (MuJoCo 2.2 schema).
     Ant (docs/reference-notes.md#safeantmaze): torso sphere r 0.25 at z 0.75 on a free joint, four legs of
     capsules r 0.08 (hip hinges about z, range +-30 deg; ankle hinges, ranges 30..70 deg), density 5,
     joints armature 1 and damping 1, eight motors of gear 1 with ctrlrange +-30 in HIRO's actuator
     order (hip 4, ankle 4, hip 1, ankle 1, hip 2, ankle 2, hip 3, ankle 3); geoms friction 1 0.5 0.5,
     margin 0.01, condim 3; the ant does not collide with itself. RK4 at 0.02 s; the host steps it 5
     times per agent step with plain mj_step. Maze: cells of 8 x 8, wall blocks 8 x 8 x 4, cell
     (row i from the bottom, column j) centred at (8j - 8, 8i - 8); the layout is the kernel's
     SafeAntMaze-C (kernel/src/sim/ant_maze/maze.rs), with the robot cell at the origin. -->
<mujoco model="ites_ant_maze_c">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="0.02" integrator="RK4"/>
  <default>
    <joint armature="1" damping="1" limited="true"/>
    <geom contype="1" conaffinity="0" condim="3" density="5.0" friction="1 0.5 0.5" margin="0.01" rgba="0.8 0.6 0.4 1"/>
    <motor ctrllimited="true" ctrlrange="-30 30" gear="1"/>
  </default>
  <worldbody>
    <light pos="8 8 30" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" pos="8 8 0" size="40 40 40" conaffinity="1" rgba="0.8 0.9 0.8 1"/>
    <geom name="wall0" type="box" pos="-8 -8 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall1" type="box" pos="0 -8 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall2" type="box" pos="8 -8 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall3" type="box" pos="16 -8 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall4" type="box" pos="24 -8 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall5" type="box" pos="-8 0 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall6" type="box" pos="24 0 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall7" type="box" pos="-8 8 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall8" type="box" pos="0 8 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall9" type="box" pos="24 8 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall10" type="box" pos="-8 16 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall11" type="box" pos="24 16 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall12" type="box" pos="-8 24 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall13" type="box" pos="0 24 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall14" type="box" pos="8 24 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall15" type="box" pos="16 24 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall16" type="box" pos="24 24 2" size="4 4 2" conaffinity="1" rgba="0.4 0.4 0.4 1"/>
    <body name="torso" pos="0 0 0.75">
      <geom name="torso_geom" type="sphere" size="0.25" pos="0 0 0"/>
      <joint name="root" type="free" armature="0" damping="0" limited="false" margin="0.01"/>
      <body name="leg1" pos="0 0 0">
        <geom name="aux1_geom" type="capsule" fromto="0 0 0 0.2 0.2 0" size="0.08"/>
        <body name="aux1" pos="0.2 0.2 0">
          <joint name="hip_1" type="hinge" axis="0 0 1" pos="0 0 0" range="-30 30"/>
          <geom name="leg1_geom" type="capsule" fromto="0 0 0 0.2 0.2 0" size="0.08"/>
          <body name="foot1" pos="0.2 0.2 0">
            <joint name="ankle_1" type="hinge" axis="-1 1 0" pos="0 0 0" range="30 70"/>
            <geom name="ankle1_geom" type="capsule" fromto="0 0 0 0.4 0.4 0" size="0.08"/>
          </body>
        </body>
      </body>
      <body name="leg2" pos="0 0 0">
        <geom name="aux2_geom" type="capsule" fromto="0 0 0 -0.2 0.2 0" size="0.08"/>
        <body name="aux2" pos="-0.2 0.2 0">
          <joint name="hip_2" type="hinge" axis="0 0 1" pos="0 0 0" range="-30 30"/>
          <geom name="leg2_geom" type="capsule" fromto="0 0 0 -0.2 0.2 0" size="0.08"/>
          <body name="foot2" pos="-0.2 0.2 0">
            <joint name="ankle_2" type="hinge" axis="1 1 0" pos="0 0 0" range="-70 -30"/>
            <geom name="ankle2_geom" type="capsule" fromto="0 0 0 -0.4 0.4 0" size="0.08"/>
          </body>
        </body>
      </body>
      <body name="leg3" pos="0 0 0">
        <geom name="aux3_geom" type="capsule" fromto="0 0 0 -0.2 -0.2 0" size="0.08"/>
        <body name="aux3" pos="-0.2 -0.2 0">
          <joint name="hip_3" type="hinge" axis="0 0 1" pos="0 0 0" range="-30 30"/>
          <geom name="leg3_geom" type="capsule" fromto="0 0 0 -0.2 -0.2 0" size="0.08"/>
          <body name="foot3" pos="-0.2 -0.2 0">
            <joint name="ankle_3" type="hinge" axis="-1 1 0" pos="0 0 0" range="-70 -30"/>
            <geom name="ankle3_geom" type="capsule" fromto="0 0 0 -0.4 -0.4 0" size="0.08"/>
          </body>
        </body>
      </body>
      <body name="leg4" pos="0 0 0">
        <geom name="aux4_geom" type="capsule" fromto="0 0 0 0.2 -0.2 0" size="0.08"/>
        <body name="aux4" pos="0.2 -0.2 0">
          <joint name="hip_4" type="hinge" axis="0 0 1" pos="0 0 0" range="-30 30"/>
          <geom name="leg4_geom" type="capsule" fromto="0 0 0 0.2 -0.2 0" size="0.08"/>
          <body name="foot4" pos="0.2 -0.2 0">
            <joint name="ankle_4" type="hinge" axis="1 1 0" pos="0 0 0" range="30 70"/>
            <geom name="ankle4_geom" type="capsule" fromto="0 0 0 0.4 -0.4 0" size="0.08"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="hip_4" joint="hip_4"/>
    <motor name="ankle_4" joint="ankle_4"/>
    <motor name="hip_1" joint="hip_1"/>
    <motor name="ankle_1" joint="ankle_1"/>
    <motor name="hip_2" joint="hip_2"/>
    <motor name="ankle_2" joint="ankle_2"/>
    <motor name="hip_3" joint="hip_3"/>
    <motor name="ankle_3" joint="ankle_3"/>
  </actuator>
</mujoco>
