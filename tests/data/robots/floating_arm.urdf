<?xml version="1.0"?>
<!-- A free-floating base (no joint to the world: Drake adds a quaternion floating joint) carrying
     one revolute arm joint: the case the generic robot path rejects (dampc_drake/robots/robot_spec.py). -->
<robot name="floating_arm">
  <link name="base">
    <inertial><mass value="2.0"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
  </link>
  <link name="arm">
    <inertial><origin xyz="0 0 0.25"/><mass value="0.5"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="10"/>
  </joint>
</robot>
