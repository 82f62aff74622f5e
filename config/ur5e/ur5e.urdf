<?xml version="1.0"?>
<!-- UR5e arm, written for mobman_ros from Universal Robots' published parameters (values only; no file copied):
     joint origins: the UR5e DH table (d1 0.1625, a2 -0.425, a3 -0.3922, d4 0.1333, d5 0.0997, d6 0.0996 m) as
     Universal_Robots_ROS2_Description config/ur5e/default_kinematics.yaml places it;
     masses, centres of mass, inertial frame rotations and inertia tensors: config/ur5e/physical_parameters.yaml
     of the same package; the base (4.0 kg, there marked "might be incorrect") as its cylinder r 0.06 m, l 0.05 m.
     Frames as ur_macro.xacro builds them: base_link REP-103 aligned, base_link_inertia turned by pi about z. -->
<robot name="ur5e">
  <link name="base_link"/>
  <link name="base_link_inertia">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="4.0"/>
      <inertia ixx="0.0044333" ixy="0" ixz="0" iyy="0.0044333" iyz="0" izz="0.0072"/></inertial>
  </link>
  <link name="shoulder_link">
    <inertial><origin xyz="0 -0.00193 -0.02561" rpy="1.5707963267948966 0 0"/><mass value="3.761"/>
      <inertia ixx="0.0070021" ixy="7.3e-07" ixz="-1.053e-05" iyy="0.00648091" iyz="0.00049994" izz="0.00657286"/></inertial>
  </link>
  <link name="upper_arm_link">
    <inertial><origin xyz="-0.2125 0 0.11336" rpy="0 0 0"/><mass value="8.058"/>
      <inertia ixx="0.01505885" ixy="-5.4e-05" ixz="5.63e-06" iyy="0.33388086" iyz="-1.81e-06" izz="0.33247207"/></inertial>
  </link>
  <link name="forearm_link">
    <inertial><origin xyz="-0.2422 0 0.0265" rpy="0 0 0"/><mass value="2.846"/>
      <inertia ixx="0.00399632" ixy="-1.365e-05" ixz="0.00137272" iyy="0.07879254" iyz="-6.6e-06" izz="0.0784851"/></inertial>
  </link>
  <link name="wrist_1_link">
    <inertial><origin xyz="0 -0.01634 -0.0018" rpy="1.5707963267948966 0 0"/><mass value="1.37"/>
      <inertia ixx="0.00165491" ixy="-2.82e-06" ixz="-4.38e-06" iyy="0.00135962" iyz="0.00010157" izz="0.00126279"/></inertial>
  </link>
  <link name="wrist_2_link">
    <inertial><origin xyz="0 0.01634 -0.0018" rpy="-1.5707963267948966 0 0"/><mass value="1.3"/>
      <inertia ixx="0.00135617" ixy="-2.74e-06" ixz="4.44e-06" iyy="0.00127827" iyz="-5.048e-05" izz="0.00096614"/></inertial>
  </link>
  <link name="wrist_3_link">
    <inertial><origin xyz="0 0 -0.001159" rpy="0 0 0"/><mass value="0.365"/>
      <inertia ixx="0.00018694" ixy="6e-08" ixz="-1.7e-07" iyy="0.00018908" iyz="-9.2e-07" izz="0.00025756"/></inertial>
  </link>
  <link name="flange"/>
  <link name="tool0"/>
  <joint name="base_link-base_link_inertia" type="fixed"><parent link="base_link"/><child link="base_link_inertia"/><origin xyz="0 0 0" rpy="0 0 3.141592653589793"/></joint>
  <joint name="shoulder_pan_joint" type="revolute"><parent link="base_link_inertia"/><child link="shoulder_link"/>
    <origin xyz="0 0 0.1625" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.14159"/></joint>
  <joint name="shoulder_lift_joint" type="revolute"><parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.14159"/></joint>
  <joint name="elbow_joint" type="revolute"><parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.14159"/></joint>
  <joint name="wrist_1_joint" type="revolute"><parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0.1333" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.14159"/></joint>
  <joint name="wrist_2_joint" type="revolute"><parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 -0.0997 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.14159"/></joint>
  <joint name="wrist_3_joint" type="revolute"><parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0.0996 0" rpy="1.5707963267948966 3.141592653589793 3.141592653589793"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.14159"/></joint>
  <joint name="wrist_3-flange" type="fixed"><parent link="wrist_3_link"/><child link="flange"/><origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/></joint>
  <joint name="flange-tool0" type="fixed"><parent link="flange"/><child link="tool0"/><origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/></joint>
</robot>
