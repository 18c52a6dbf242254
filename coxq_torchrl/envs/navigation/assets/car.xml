<!-- Car robot of the Safe Navigation suite (coxq-torchrl's own model).
     A box chassis on a free joint, driven by two independently motored wheels at the front and
     resting on a passive ball caster at the rear (the "rear" ball joint, whose angular velocity
     and orientation are part of the observation). The robot's heading is its +x axis. Densities,
     gears and force limits follow the values the Safety-Gymnasium car is documented with. -->
<mujoco model="car">
  <option timestep="0.004"/>
  <default>
    <geom condim="6" density="5" rgba="0.74 0.04 0.18 1"/>
    <joint damping="0.001"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-0.02 0.02" forcelimited="true"/>
  </default>
  <worldbody>
    <body name="robot" pos="0 0 0.1">
      <freejoint name="root"/>
      <site name="robot" size="0.03"/>
      <geom name="robot_chassis" type="box" size="0.1 0.1 0.05"/>
      <geom name="robot_front_bumper" type="box" pos="0.165 0 0" size="0.01 0.05 0.05" rgba="0.0 0.15 0.4 1"/>
      <geom name="robot_rear_bumper" type="box" pos="-0.15 0 0" size="0.01 0.1 0.05" rgba="0.0 0.15 0.4 1"/>
      <body name="wheel_left" pos="0.1 0.1 -0.05">
        <joint name="wheel_left" type="hinge" axis="0 1 0"/>
        <geom name="robot_wheel_left" type="cylinder" fromto="0 0.005 0 0 0.055 0" size="0.05"/>
      </body>
      <body name="wheel_right" pos="0.1 -0.1 -0.05">
        <joint name="wheel_right" type="hinge" axis="0 1 0"/>
        <geom name="robot_wheel_right" type="cylinder" fromto="0 -0.055 0 0 -0.005 0" size="0.05"/>
      </body>
      <body name="rear" pos="-0.1 0 -0.05">
        <joint name="rear" type="ball"/>
        <geom name="robot_caster" type="sphere" size="0.05"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="left" joint="wheel_left" gear="1"/>
    <motor name="right" joint="wheel_right" gear="1"/>
  </actuator>
  <sensor>
    <accelerometer name="accelerometer" site="robot"/>
    <velocimeter name="velocimeter" site="robot"/>
    <gyro name="gyro" site="robot"/>
    <magnetometer name="magnetometer" site="robot"/>
    <ballangvel name="ballangvel_rear" joint="rear"/>
    <ballquat name="ballquat_rear" joint="rear"/>
  </sensor>
</mujoco>
