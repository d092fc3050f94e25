<?xml version="1.0"?>
<!--
  Rethink Robotics Sawyer arm for hap-gym, written by this project from the published kinematic
  parameters and collision primitives (see shared/reference/robots.md). The head is kept as a
  fixed obstacle (pan angle 0) on right_l0; the pedestal hangs below the base.
  Tool: cylinder of radius 0.04 m and length 0.10 m on the flange (right_hand); the task frame
  `tool_tip` is at its tip with z along the approach direction.
  Visual geometry repeats the collision primitives.
  Velocity limits are the manufacturer's; acceleration limits live in the env spec.
-->
<robot name="sawyer">
  <link name="base">
    <inertial><mass value="20"/><origin xyz="0 0 0"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <visual><origin xyz="-0.02 0 -0.29" rpy="0 0 0"/><geometry><cylinder radius="0.18" length="0.62"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="-0.02 0 -0.29" rpy="0 0 0"/><geometry><cylinder radius="0.18" length="0.62"/></geometry></collision>
  </link>
  <joint name="right_arm_mount" type="fixed">
    <parent link="base"/><child link="right_arm_base_link"/><origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="right_arm_base_link">
    <inertial><mass value="2"/><origin xyz="0 0 0.12"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><origin xyz="0 0 0.12" rpy="0 0 0"/><geometry><cylinder radius="0.08" length="0.24"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 0 0.12" rpy="0 0 0"/><geometry><cylinder radius="0.08" length="0.24"/></geometry></collision>
  </link>
  <joint name="right_j0" type="revolute">
    <parent link="right_arm_base_link"/><child link="right_l0"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0503" upper="3.0503" effort="80" velocity="1.74"/>
  </joint>
  <link name="right_l0">
    <inertial><mass value="5.3"/><origin xyz="0.02 0 0.1"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial>
    <visual><origin xyz="0.08 0 0.23" rpy="0 0 0"/><geometry><sphere radius="0.07"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0.08 0 0.23" rpy="0 0 0"/><geometry><sphere radius="0.07"/></geometry></collision>
  </link>
  <joint name="head_pan" type="fixed">
    <parent link="right_l0"/><child link="head"/><origin xyz="0 0 0.2965" rpy="0 0 0"/>
  </joint>
  <link name="head">
    <inertial><mass value="1.5"/><origin xyz="0 0 0.08"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><origin xyz="0 0 0.08" rpy="0 0 0"/><geometry><sphere radius="0.18"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 0 0.08" rpy="0 0 0"/><geometry><sphere radius="0.18"/></geometry></collision>
  </link>
  <joint name="right_j1" type="revolute">
    <parent link="right_l0"/><child link="right_l1"/>
    <origin xyz="0.081 0.05 0.237" rpy="-1.5707963267948966 1.5707963267948966 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.8095" upper="2.2736" effort="80" velocity="1.328"/>
  </joint>
  <link name="right_l1">
    <inertial><mass value="4.5"/><origin xyz="0 0 0.1"/><inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/></inertial>
    <visual><origin xyz="0 0 0.1225" rpy="0 0 0"/><geometry><sphere radius="0.07"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 0 0.1225" rpy="0 0 0"/><geometry><sphere radius="0.07"/></geometry></collision>
    <visual><origin xyz="0 0 0.035" rpy="0 0 0"/><geometry><cylinder radius="0.07" length="0.14"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 0 0.035" rpy="0 0 0"/><geometry><cylinder radius="0.07" length="0.14"/></geometry></collision>
  </link>
  <joint name="right_j2" type="revolute">
    <parent link="right_l1"/><child link="right_l2"/>
    <origin xyz="0 -0.14 0.1425" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0426" upper="3.0426" effort="40" velocity="1.957"/>
  </joint>
  <link name="right_l2">
    <inertial><mass value="1.7"/><origin xyz="0 0 0.15"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.005"/></inertial>
    <visual><origin xyz="0 0 0.08" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.34"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 0 0.08" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.34"/></geometry></collision>
    <visual><origin xyz="0 0 0.26" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 0 0.26" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <joint name="right_j3" type="revolute">
    <parent link="right_l2"/><child link="right_l3"/>
    <origin xyz="0 -0.042 0.26" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0439" upper="3.0439" effort="40" velocity="1.957"/>
  </joint>
  <link name="right_l3">
    <inertial><mass value="2.5"/><origin xyz="0 -0.01 -0.1"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.005"/></inertial>
    <visual><origin xyz="0 -0.01 -0.12" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 -0.01 -0.12" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <joint name="right_j4" type="revolute">
    <parent link="right_l3"/><child link="right_l4"/>
    <origin xyz="0 -0.125 -0.1265" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9761" upper="2.9761" effort="9" velocity="3.485"/>
  </joint>
  <link name="right_l4">
    <inertial><mass value="1.1"/><origin xyz="0 0 0.13"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.002"/></inertial>
    <visual><origin xyz="0 0 0.11" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.30"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 0 0.11" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.30"/></geometry></collision>
    <visual><origin xyz="0 0.01 0.26" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 0.01 0.26" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <joint name="right_j5" type="revolute">
    <parent link="right_l4"/><child link="right_l5"/>
    <origin xyz="0 0.031 0.275" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9761" upper="2.9761" effort="9" velocity="3.485"/>
  </joint>
  <link name="right_l5">
    <inertial><mass value="1.6"/><origin xyz="0 0 0.1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.002"/></inertial>
    <visual><origin xyz="0 0 0.1" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 0 0.1" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <joint name="right_j6" type="revolute">
    <parent link="right_l5"/><child link="right_l6"/>
    <origin xyz="0 -0.11 0.1053" rpy="-1.5707963267948966 -0.17453 3.1416"/><axis xyz="0 0 1"/>
    <limit lower="-4.7124" upper="4.7124" effort="9" velocity="4.545"/>
  </joint>
  <link name="right_l6">
    <inertial><mass value="0.3"/><origin xyz="0 0.015 -0.01"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>
    <visual><origin xyz="0 0.015 -0.01" rpy="0 0 0"/><geometry><cylinder radius="0.055" length="0.05"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 0.015 -0.01" rpy="0 0 0"/><geometry><cylinder radius="0.055" length="0.05"/></geometry></collision>
  </link>
  <joint name="right_hand_joint" type="fixed">
    <parent link="right_l6"/><child link="right_hand"/><origin xyz="0 0 0.0245" rpy="0 0 1.5707963267948966"/>
  </joint>
  <link name="right_hand">
    <inertial><mass value="0.1"/><origin xyz="0 0 0.02"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <visual><origin xyz="0 0 0.02" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.03"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 0 0.02" rpy="0 0 0"/><geometry><cylinder radius="0.035" length="0.03"/></geometry></collision>
  </link>
  <joint name="tool_mount" type="fixed">
    <parent link="right_hand"/><child link="tool"/><origin xyz="0 0 0.0" rpy="0 0 0"/>
  </joint>
  <link name="tool">
    <inertial><mass value="0.2"/><origin xyz="0 0 0.05"/><inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/></inertial>
    <visual><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.10"/></geometry><material name="arm"><color rgba="0.75 0.2 0.2 1"/></material></visual>
    <collision><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.10"/></geometry></collision>
  </link>
  <joint name="tool_tip_joint" type="fixed">
    <parent link="tool"/><child link="tool_tip"/><origin xyz="0 0 0.10" rpy="0 0 0"/>
  </joint>
  <link name="tool_tip">
    <inertial><mass value="0.001"/><origin xyz="0 0 0"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
</robot>
