<?xml version="1.0"?>
<!-- A Franka-class 7-joint arm: the kinematics of the published Franka Emika Panda description; masses and
     inertias approximate (of the order of published identifications), a 0.73 kg hand at the flange. -->
<robot name="arm7">
  <link name="arm7_link0"/>
  <link name="arm7_link1">
    <inertial><origin xyz="0.0039 0.0021 -0.0476" rpy="0 0 0"/><mass value="4.97"/>
      <inertia ixx="0.0703" ixy="0" ixz="0" iyy="0.0706" iyz="0" izz="0.0091"/></inertial>
  </link>
  <joint name="arm7_joint1" type="revolute"><parent link="arm7_link0"/><child link="arm7_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/></joint>
  <link name="arm7_link2">
    <inertial><origin xyz="-0.0031 -0.0287 0.0035" rpy="0 0 0"/><mass value="0.646"/>
      <inertia ixx="0.008" ixy="0" ixz="0" iyy="0.0282" iyz="0" izz="0.0284"/></inertial>
  </link>
  <joint name="arm7_joint2" type="revolute"><parent link="arm7_link1"/><child link="arm7_link2"/>
    <origin xyz="0 0 0" rpy="-1.5708 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/></joint>
  <link name="arm7_link3">
    <inertial><origin xyz="0.0275 0.0392 -0.0666" rpy="0 0 0"/><mass value="3.229"/>
      <inertia ixx="0.0372" ixy="0" ixz="0" iyy="0.0361" iyz="0" izz="0.0108"/></inertial>
  </link>
  <joint name="arm7_joint3" type="revolute"><parent link="arm7_link2"/><child link="arm7_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5708 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/></joint>
  <link name="arm7_link4">
    <inertial><origin xyz="-0.0532 0.1047 0.0275" rpy="0 0 0"/><mass value="3.588"/>
      <inertia ixx="0.0258" ixy="0" ixz="0" iyy="0.0195" iyz="0" izz="0.0283"/></inertial>
  </link>
  <joint name="arm7_joint4" type="revolute"><parent link="arm7_link3"/><child link="arm7_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5708 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/></joint>
  <link name="arm7_link5">
    <inertial><origin xyz="-0.012 0.0411 -0.0388" rpy="0 0 0"/><mass value="1.226"/>
      <inertia ixx="0.0355" ixy="0" ixz="0" iyy="0.0294" iyz="0" izz="0.0087"/></inertial>
  </link>
  <joint name="arm7_joint5" type="revolute"><parent link="arm7_link4"/><child link="arm7_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5708 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/></joint>
  <link name="arm7_link6">
    <inertial><origin xyz="0.0601 -0.0141 -0.0105" rpy="0 0 0"/><mass value="1.667"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.0054"/></inertial>
  </link>
  <joint name="arm7_joint6" type="revolute"><parent link="arm7_link5"/><child link="arm7_link6"/>
    <origin xyz="0 0 0" rpy="1.5708 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="87" velocity="2.175"/></joint>
  <link name="arm7_link7">
    <inertial><origin xyz="0.0105 -0.0043 0.0617" rpy="0 0 0"/><mass value="0.736"/>
      <inertia ixx="0.0125" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.0048"/></inertial>
  </link>
  <joint name="arm7_joint7" type="revolute"><parent link="arm7_link6"/><child link="arm7_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5708 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/></joint>
  <link name="arm7_link8"/>
  <joint name="arm7_joint8" type="fixed"><parent link="arm7_link7"/><child link="arm7_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/></joint>
  <link name="arm7_hand">
    <inertial><origin xyz="0 0 0.05" rpy="0 0 0"/><mass value="0.73"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0025" iyz="0" izz="0.0017"/></inertial>
  </link>
  <joint name="arm7_hand_joint" type="fixed"><parent link="arm7_link8"/><child link="arm7_hand"/>
    <origin xyz="0 0 0" rpy="0 0 -0.7854"/></joint>
  <link name="arm7_tcp"/>
  <joint name="arm7_tcp_joint" type="fixed"><parent link="arm7_hand"/><child link="arm7_tcp"/>
    <origin xyz="0 0 0.1034" rpy="0 0 0"/></joint>
</robot>
