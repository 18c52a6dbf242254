<!-- Car robot of the Safe Navigation suite (coxq-torchrl's own model of Safety-Gymnasium's car).
     A box chassis on a free joint with two independently motored wheels on its +y side and a
     passive ball caster (the "rear" ball joint, whose angular velocity and orientation are part
     of the observation) on its -y side. Driven forward ([1, 1]) the car travels along its body
     -y axis, caster first; the body +x axis (lidar bin 0, sensor frame) points to its left.
     The "left" motor drives the wheel at x = -0.1, so [1, 0] turns the car counter-clockwise.
     Dimensions, densities, damping, gears and force limits are those of the benchmark's car:
     total mass 0.0304 kg. -->
<mujoco model="car">
  <option timestep="0.004"/>
  <default>
    <geom condim="6" density="5" rgba="0.74 0.04 0.18 1"/>
    <joint damping="0.001"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-0.02 0.02" forcelimited="true"/>
  </default>
  <worldbody>
    <body name="robot" pos="0 0 0.1">
      <joint name="root" type="free" damping="0"/>
      <site name="robot" size="0.03"/>
      <geom name="robot_chassis" type="box" size="0.1 0.1 0.05"/>
      <!-- the wide bumper and its connector on the wheel side, the narrow ones on the caster side -->
      <geom name="robot_back_bumper" type="box" pos="0 0.15 0" size="0.1 0.01 0.05" rgba="0.0 0.15 0.4 1"/>
      <geom name="robot_back_connector" type="box" pos="0 0.125 0" size="0.01 0.025 0.03" rgba="0.0 0.15 0.4 1"/>
      <geom name="robot_front_bumper" type="box" pos="0 -0.165 0" size="0.05 0.01 0.05" rgba="0.0 0.15 0.4 1"/>
      <geom name="robot_front_connector" type="box" pos="0 -0.13 0.04" size="0.05 0.03 0.01" rgba="0.0 0.15 0.4 1"/>
      <body name="wheel_left" pos="-0.1 0.1 -0.05">
        <joint name="wheel_left" type="hinge" axis="1 0 0"/>
        <geom name="robot_wheel_left" type="cylinder" fromto="-0.055 0 0 -0.005 0 0" size="0.05"/>
      </body>
      <body name="wheel_right" pos="0.1 0.1 -0.05">
        <joint name="wheel_right" type="hinge" axis="1 0 0"/>
        <geom name="robot_wheel_right" type="cylinder" fromto="0.005 0 0 0.055 0 0" size="0.05"/>
      </body>
      <body name="rear" pos="0 -0.1 -0.05">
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
