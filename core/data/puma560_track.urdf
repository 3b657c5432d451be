<?xml version="1.0"?>
<!-- A PUMA-560-like 6R arm (Craig, Introduction to Robotics, table 3.4, modified DH) on a 2 m
     linear track: the first axis is prismatic along x; a fixed 0.6 m pedestal sits between the
     track carriage and joint 1. Joint i's origin is Rx(alpha_{i-1}) Tx(a_{i-1}) Tz(d_i), i.e.
     xyz = (a, -d sin(alpha), d cos(alpha)), rpy = (alpha, 0, 0); every arm axis is z.
     No meshes: kinematics only. -->
<robot name="puma560_track">
  <link name="floor"/>
  <link name="carriage"/>
  <link name="pedestal"/>
  <link name="link1"/>
  <link name="link2"/>
  <link name="link3"/>
  <link name="link4"/>
  <link name="link5"/>
  <link name="link6"/>
  <link name="flange"/>
  <joint name="track" type="prismatic">
    <parent link="floor"/>
    <child link="carriage"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="2.0" effort="2000.0" velocity="1.0"/>
  </joint>
  <joint name="pedestal_mount" type="fixed">
    <parent link="carriage"/>
    <child link="pedestal"/>
    <origin xyz="0.0 0.0 0.6" rpy="0.0 0.0 0.0"/>
  </joint>
  <joint name="joint1" type="revolute">
    <parent link="pedestal"/>
    <child link="link1"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.792526803190927" upper="2.792526803190927" effort="100.0" velocity="1.0"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.0 0.0 0.0" rpy="-1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.9269908169872414" upper="0.7853981633974483" effort="100.0" velocity="1.0"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.4318 0.0 0.14909" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7853981633974483" upper="3.9269908169872414" effort="100.0" velocity="1.0"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.02032 0.43307 0.0" rpy="-1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.9198621771937625" upper="2.9670597283903604" effort="50.0" velocity="1.0"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7453292519943295" upper="1.7453292519943295" effort="50.0" velocity="1.0"/>
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.0 0.0 0.0" rpy="-1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.642575810304916" upper="4.642575810304916" effort="20.0" velocity="1.0"/>
  </joint>
  <joint name="flange_mount" type="fixed">
    <parent link="link6"/>
    <child link="flange"/>
    <origin xyz="0.0 0.0 0.056" rpy="0.0 0.0 0.0"/>
  </joint>
</robot>
