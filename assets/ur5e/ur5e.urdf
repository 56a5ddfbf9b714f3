<?xml version="1.0" ?>
<!-- Universal Robots UR5e (6-DoF), written for avoid-everything.

     Kinematics: exact, from Universal Robots' published table "DH parameters for
     calculations of kinematics and dynamics" (UR5e: d1 = 0.1625, a2 = -0.425,
     a3 = -0.3922, d4 = 0.1333, d5 = 0.0997, d6 = 0.0996, alpha = [pi/2, 0, 0, pi/2,
     -pi/2, 0], all other a and d zero; standard DH, T_i = Rz(theta_i) Tz(d_i) Tx(a_i)
     Rx(alpha_i)). Link i's frame is DH frame i-1 turned by Rz(theta_i): joint i turns
     about its own z axis, and the fixed part Tz(d_i) Tx(a_i) Rx(alpha_i) is the origin
     of joint i+1 (xyz = (a_i, 0, d_i), rpy = (alpha_i, 0, 0)). tool0 is the DH flange
     frame 6. At zero the arm points along -x of the base, as in UR's own zero pose.
     tests/robot_ur5e_dh.rs checks this file's FK against the table.

     Geometry: APPROXIMATED. Collision shapes are cylinders and one box sized after the
     UR5e's outer dimensions (base and shoulder housings r ~ 0.06-0.075, upper arm tube
     r 0.055 over 0.425 m, forearm r 0.045 over 0.392 m, wrist housings r 0.045); they are
     plausible, not UR's CAD. The sphere model (spheres.yml) is fitted to them by
     `avoid robot spheres`. No meshes, no inertials. Limits: +-2 pi (elbow +-pi),
     velocities pi rad/s, efforts as UR states (150 / 150 / 150 / 28 / 28 / 28 N m). -->
<robot name="ur5e">
  <link name="base_link">
    <collision>
      <!-- base puck -->
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.09"/></geometry>
    </collision>
    <collision>
      <!-- cable connector at the back of the base -->
      <origin xyz="-0.085 0 0.03" rpy="0 0 0"/>
      <geometry><box size="0.03 0.04 0.04"/></geometry>
    </collision>
  </link>
  <link name="shoulder_link">
    <collision>
      <!-- joint 1 housing, along the base axis up to the shoulder -->
      <origin xyz="0 0 0.1275" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.135"/></geometry>
    </collision>
  </link>
  <link name="upper_arm_link">
    <collision>
      <!-- joint 2 housing, along the shoulder axis (z here) -->
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.16"/></geometry>
    </collision>
    <collision>
      <!-- upper arm tube, from the shoulder towards the elbow (-x here) -->
      <origin xyz="-0.2125 0 0.12" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.055" length="0.33"/></geometry>
    </collision>
    <collision>
      <!-- joint 3 housing at the elbow -->
      <origin xyz="-0.425 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.19"/></geometry>
    </collision>
  </link>
  <link name="forearm_link">
    <collision>
      <!-- forearm tube, from the elbow towards wrist 1 (-x here) -->
      <origin xyz="-0.1961 0 0.0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.3"/></geometry>
    </collision>
  </link>
  <link name="wrist_1_link">
    <collision>
      <!-- joint 4 housing, along the wrist 1 axis (z here) -->
      <origin xyz="0 0 0.08" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.16"/></geometry>
    </collision>
  </link>
  <link name="wrist_2_link">
    <collision>
      <!-- joint 5 housing, along the wrist 2 axis (z here) -->
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.11"/></geometry>
    </collision>
  </link>
  <link name="wrist_3_link">
    <collision>
      <!-- joint 6 housing and flange, along the wrist 3 axis (z here) up to tool0 -->
      <origin xyz="0 0 0.0646" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.07"/></geometry>
    </collision>
  </link>
  <link name="tool0"/>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="150" lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.1625" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="150" lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="150" lower="-3.141592653589793" upper="3.141592653589793" velocity="3.141592653589793"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="28" lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0 0.1333" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="28" lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.0997" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="28" lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793"/>
  </joint>
  <joint name="tool0_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.0996" rpy="0 0 0"/>
  </joint>
</robot>
