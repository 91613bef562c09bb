<?xml version="1.0"?>
<!-- The quadrotor of dampc_drake/core/params.py (QuadrotorParams defaults) as one free rigid body:
     mass 2.18 kg, inertia diag(0.0406, 0.0416, 0.0813) kg m^2 about the CoM at the frame origin.
     Rotors are not joints: their thrusts act as a body wrench (QuadrotorParams.allocation). -->
<robot name="quadrotor">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.18"/>
      <inertia ixx="0.0406" ixy="0" ixz="0" iyy="0.0416" iyz="0" izz="0.0813"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.32 0.32 0.05"/></geometry>
    </visual>
    <visual>
      <origin xyz="0.16 0.16 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.01"/></geometry>
    </visual>
    <visual>
      <origin xyz="-0.16 0.16 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.01"/></geometry>
    </visual>
    <visual>
      <origin xyz="-0.16 -0.16 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.01"/></geometry>
    </visual>
    <visual>
      <origin xyz="0.16 -0.16 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.01"/></geometry>
    </visual>
  </link>
</robot>
