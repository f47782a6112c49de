<?xml version="1.0"?>
<package format="3">
  <name>npe_control</name>
  <version>0.1.0</version>
  <description>
    Nonlinear Partial Enumeration (NPE): fast nonlinear model predictive control for
    quadrotors. A table of learned local affine controllers with KKT validity checks,
    an intermediate soft-constrained linear MPC, and a worker thread that solves the NLP.
  </description>
  <maintainer email="dev@npe-control.invalid">npe_control developers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>catkin</buildtool_depend>

  <!-- core library (ROS-free) -->
  <depend>eigen</depend>
  <depend>nlopt</depend>
  <depend>yaml-cpp</depend>
  <depend>urdfdom</depend>
  <!-- simulator library -->
  <depend>simbody</depend>

  <!-- ROS glue -->
  <depend>roscpp</depend>
  <depend>std_msgs</depend>
  <depend>std_srvs</depend>
  <depend>geometry_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>trajectory_msgs</depend>
  <depend>visualization_msgs</depend>
  <depend>tf2_ros</depend>
  <depend>diagnostic_msgs</depend>
  <build_depend>message_generation</build_depend>
  <exec_depend>message_runtime</exec_depend>

  <!-- ROS layer: nodes, launch files, bag analysis, rostests -->
  <depend>roslib</depend>
  <depend>rosgraph_msgs</depend>
  <depend>rosbag_storage</depend>
  <exec_depend>rosbag</exec_depend>
  <exec_depend>rviz</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>rospy</test_depend>
  <test_depend>std_srvs</test_depend>

  <test_depend>gtest</test_depend>
  <test_depend>rostest</test_depend>
  <test_depend>benchmark</test_depend>
</package>
