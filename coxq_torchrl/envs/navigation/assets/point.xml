<!-- Point robot of the Safe Navigation suite (coxq-torchrl's own model).
     A sphere with a heading marker, free to slide in x and y and turn about z. Actuators: a
     forward force along the robot's heading and a yaw velocity servo. Masses, gears, damping
     and force limits follow the values the Safety-Gymnasium point robot is documented with,
     so that dynamics and observations match the benchmark. -->
<mujoco model="point">
  <option timestep="0.002"/>
  <default>
    <geom condim="6" density="1"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-0.05 0.05" forcelimited="true"/>
    <velocity ctrlrange="-1 1" ctrllimited="true" forcerange="-0.05 0.05" forcelimited="true"/>
  </default>
  <worldbody>
    <body name="robot" pos="0 0 0.1">
      <joint name="slide_x" type="slide" axis="1 0 0" damping="0.01"/>
      <joint name="slide_y" type="slide" axis="0 1 0" damping="0.01"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="0.005"/>
      <geom name="robot_body" type="sphere" size="0.1" friction="1 0.01 0.01" rgba="0.74 0.04 0.18 1"/>
      <geom name="robot_nose" type="box" pos="0.1 0 0" size="0.05 0.05 0.05" rgba="0.0 0.15 0.4 1"/>
      <site name="robot" size="0.03"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="forward" site="robot" gear="0.3 0 0 0 0 0"/>
    <velocity name="turn" joint="yaw" gear="0.3"/>
  </actuator>
  <sensor>
    <accelerometer name="accelerometer" site="robot"/>
    <velocimeter name="velocimeter" site="robot"/>
    <gyro name="gyro" site="robot"/>
    <magnetometer name="magnetometer" site="robot"/>
  </sensor>
</mujoco>
