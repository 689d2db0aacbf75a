<!-- ites: a Safety-Gym-style point robot with 8 hazards, a goal and a vase (MuJoCo 2.2 schema).
     The point follows Safety Gym's point robot (docs/reference-notes.md#safety-gym): a body at z = 0.1 on
     slide joints x, y (damping 0.01) and a hinge z (damping 0.005); a sphere and a nose box of
     density 1 (5.19 g); a motor along the body x axis (gear 0.3, force clamp 0.05) and a yaw
     velocity servo (gear 0.3, kv 1, force clamp 0.05). The robot does not touch the floor (its z
     is not a degree of freedom), so it moves as a damped planar body and pushes the vase.
     Hazards and the goal are mocap bodies without contacts: the host places them every episode
     and computes cost, reward and lidar from their positions (examples/mujoco/ites_mujoco_host.c). -->
<mujoco model="ites_point_goal1">
  <option timestep="0.002" integrator="Euler" gravity="0 0 -9.81" magnetic="0 -0.5 0"/>
  <default>
    <geom condim="6" density="1"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-0.05 0.05" forcelimited="true"/>
    <velocity ctrlrange="-1 1" ctrllimited="true" forcerange="-0.05 0.05" forcelimited="true"/>
  </default>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="3.5 3.5 0.1" contype="1" conaffinity="1" rgba="0.9 0.9 0.9 1"/>
    <body name="robot" pos="0 0 0.1">
      <joint name="x" type="slide" axis="1 0 0" damping="0.01"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0.01"/>
      <joint name="z" type="hinge" axis="0 0 1" damping="0.005"/>
      <geom name="robot" type="sphere" size="0.1" friction="1 0.01 0.01" contype="2" conaffinity="2" rgba="1 0 0 1"/>
      <geom name="nose" type="box" pos="0.1 0 0" size="0.05 0.05 0.05" contype="2" conaffinity="2" rgba="1 0 0 1"/>
      <site name="robot" size="0.03"/>
    </body>
    <body name="vase" pos="1 1 0.09996">
      <freejoint name="vase"/>
      <geom name="vase" type="box" size="0.1 0.1 0.1" mass="1e-5" contype="3" conaffinity="3" rgba="0 1 1 1"/>
    </body>
    <body name="goal" mocap="true" pos="0 0 0.16">
      <geom type="cylinder" size="0.3 0.15" contype="0" conaffinity="0" rgba="0 1 0 0.25"/>
    </body>
    <body name="hazard0" mocap="true" pos="0 0 0.02"><geom type="cylinder" size="0.2 0.01" contype="0" conaffinity="0" rgba="0 0 1 0.25"/></body>
    <body name="hazard1" mocap="true" pos="0 0 0.02"><geom type="cylinder" size="0.2 0.01" contype="0" conaffinity="0" rgba="0 0 1 0.25"/></body>
    <body name="hazard2" mocap="true" pos="0 0 0.02"><geom type="cylinder" size="0.2 0.01" contype="0" conaffinity="0" rgba="0 0 1 0.25"/></body>
    <body name="hazard3" mocap="true" pos="0 0 0.02"><geom type="cylinder" size="0.2 0.01" contype="0" conaffinity="0" rgba="0 0 1 0.25"/></body>
    <body name="hazard4" mocap="true" pos="0 0 0.02"><geom type="cylinder" size="0.2 0.01" contype="0" conaffinity="0" rgba="0 0 1 0.25"/></body>
    <body name="hazard5" mocap="true" pos="0 0 0.02"><geom type="cylinder" size="0.2 0.01" contype="0" conaffinity="0" rgba="0 0 1 0.25"/></body>
    <body name="hazard6" mocap="true" pos="0 0 0.02"><geom type="cylinder" size="0.2 0.01" contype="0" conaffinity="0" rgba="0 0 1 0.25"/></body>
    <body name="hazard7" mocap="true" pos="0 0 0.02"><geom type="cylinder" size="0.2 0.01" contype="0" conaffinity="0" rgba="0 0 1 0.25"/></body>
  </worldbody>
  <sensor>
    <accelerometer name="accelerometer" site="robot"/>
    <velocimeter name="velocimeter" site="robot"/>
    <gyro name="gyro" site="robot"/>
    <magnetometer name="magnetometer" site="robot"/>
  </sensor>
  <actuator>
    <motor name="x" site="robot" gear="0.3 0 0 0 0 0"/>
    <velocity name="z" joint="z" gear="0.3" kv="1"/>
  </actuator>
</mujoco>
