<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>harpy_bringup</name>
  <version>0.1.0</version>
  <description>In-process executor graph, MCAP recorder, bag tools and the harpy CLI.</description>
  <maintainer email="harpy-dev@example.org">Harpy walking stack developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>harpy_msgs_py</exec_depend>
  <exec_depend>harpy_sim_node</exec_depend>
  <exec_depend>harpy_cp_planner</exec_depend>
  <exec_depend>harpy_leg_control</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
