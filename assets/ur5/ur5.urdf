<?xml version="1.0"?>
<!--
  UR5 arm for hap-gym, written by this project from the published kinematic parameters
  (ROS-Industrial ur_description conventions; see shared/reference/robots.md).
  Collision geometry is primitive (cylinders and spheres), sized to cover the real arm:
    shoulder / upper-arm motor housings: radius 0.075 m (real: diameter 0.12-0.15 m)
    upper arm tube: radius 0.060 m; forearm tube: radius 0.050 m
    wrist housings: radius 0.045 m (real: diameter 0.09 m)
  Tool: cylinder of radius 0.04 m and length 0.10 m on the flange (tool0); the task frame
  `tool_tip` is at its tip with z along the approach direction.
  Visual geometry repeats the collision primitives.
  Velocity limits are the manufacturer's; acceleration limits live in the env spec.
-->
<robot name="ur5">
  <link name="base_link">
    <inertial><mass value="4.0"/><origin xyz="0 0 0"/><inertia ixx="0.0044" ixy="0" ixz="0" iyy="0.0044" iyz="0" izz="0.0072"/></inertial>
    <visual><origin xyz="0 0 0.04" rpy="0 0 0"/><geometry><cylinder radius="0.075" length="0.08"/></geometry><material name="arm"><color rgba="0.6 0.65 0.75 1"/></material></visual>
    <collision><origin xyz="0 0 0.04" rpy="0 0 0"/><geometry><cylinder radius="0.075" length="0.08"/></geometry></collision>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <link name="shoulder_link">
    <inertial><mass value="3.7"/><origin xyz="0 0 0"/><inertia ixx="0.0103" ixy="0" ixz="0" iyy="0.0103" iyz="0" izz="0.0067"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><cylinder radius="0.075" length="0.12"/></geometry><material name="arm"><color rgba="0.6 0.65 0.75 1"/></material></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><cylinder radius="0.075" length="0.12"/></geometry></collision>
    <visual><origin xyz="0 0.07 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.075" length="0.13"/></geometry><material name="arm"><color rgba="0.6 0.65 0.75 1"/></material></visual>
    <collision><origin xyz="0 0.07 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.075" length="0.13"/></geometry></collision>
  </link>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0.13585 0" rpy="0 1.5707963267948966 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <link name="upper_arm_link">
    <inertial><mass value="8.393"/><origin xyz="0 0 0.28"/><inertia ixx="0.2269" ixy="0" ixz="0" iyy="0.2269" iyz="0" izz="0.0151"/></inertial>
    <visual><origin xyz="0 0 0.2125" rpy="0 0 0"/><geometry><cylinder radius="0.060" length="0.30"/></geometry><material name="arm"><color rgba="0.6 0.65 0.75 1"/></material></visual>
    <collision><origin xyz="0 0 0.2125" rpy="0 0 0"/><geometry><cylinder radius="0.060" length="0.30"/></geometry></collision>
    <visual><origin xyz="0 -0.06 0.425" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.065" length="0.12"/></geometry><material name="arm"><color rgba="0.6 0.65 0.75 1"/></material></visual>
    <collision><origin xyz="0 -0.06 0.425" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.065" length="0.12"/></geometry></collision>
  </link>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150" velocity="3.15"/>
  </joint>
  <link name="forearm_link">
    <inertial><mass value="2.275"/><origin xyz="0 0 0.25"/><inertia ixx="0.0312" ixy="0" ixz="0" iyy="0.0312" iyz="0" izz="0.004"/></inertial>
    <visual><origin xyz="0 0 0.20" rpy="0 0 0"/><geometry><cylinder radius="0.050" length="0.26"/></geometry><material name="arm"><color rgba="0.6 0.65 0.75 1"/></material></visual>
    <collision><origin xyz="0 0 0.20" rpy="0 0 0"/><geometry><cylinder radius="0.050" length="0.26"/></geometry></collision>
  </link>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="0 0 0.39225" rpy="0 1.5707963267948966 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
  </joint>
  <link name="wrist_1_link">
    <inertial><mass value="1.219"/><origin xyz="0 0.093 0"/><inertia ixx="0.0026" ixy="0" ixz="0" iyy="0.0026" iyz="0" izz="0.0022"/></inertial>
    <visual><origin xyz="0 0.06 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.045" length="0.10"/></geometry><material name="arm"><color rgba="0.6 0.65 0.75 1"/></material></visual>
    <collision><origin xyz="0 0.06 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.045" length="0.10"/></geometry></collision>
  </link>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 0.093 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
  </joint>
  <link name="wrist_2_link">
    <inertial><mass value="1.219"/><origin xyz="0 0 0.09465"/><inertia ixx="0.0026" ixy="0" ixz="0" iyy="0.0026" iyz="0" izz="0.0022"/></inertial>
    <visual><origin xyz="0 0 0.07" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.08"/></geometry><material name="arm"><color rgba="0.6 0.65 0.75 1"/></material></visual>
    <collision><origin xyz="0 0 0.07" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.08"/></geometry></collision>
  </link>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
  </joint>
  <link name="wrist_3_link">
    <inertial><mass value="0.1879"/><origin xyz="0 0.06 0"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><origin xyz="0 0.055 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.045" length="0.05"/></geometry><material name="arm"><color rgba="0.6 0.65 0.75 1"/></material></visual>
    <collision><origin xyz="0 0.055 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.045" length="0.05"/></geometry></collision>
  </link>
  <joint name="ee_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/><child link="tool0"/>
    <origin xyz="0 0.0823 0" rpy="-1.5707963267948966 0 0"/>
  </joint>
  <link name="tool0">
    <inertial><mass value="0.2"/><origin xyz="0 0 0.05"/><inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/></inertial>
    <visual><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.10"/></geometry><material name="arm"><color rgba="0.6 0.65 0.75 1"/></material></visual>
    <collision><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.10"/></geometry></collision>
  </link>
  <joint name="tool_tip_joint" type="fixed">
    <parent link="tool0"/><child link="tool_tip"/>
    <origin xyz="0 0 0.10" rpy="0 0 0"/>
  </joint>
  <link name="tool_tip">
    <inertial><mass value="0.001"/><origin xyz="0 0 0"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
</robot>
