<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>harpy_control</name>
  <version>0.1.0</version>
  <description>The control node: estimator, planner and leg controller chained in one loop per tick, over a hardware interface (topics, the simulator in-process, or the fake bus).</description>
  <maintainer email="harpy-dev@example.org">Harpy walking stack developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>harpy_msgs_py</exec_depend>
  <exec_depend>harpy_cp_planner</exec_depend>
  <exec_depend>harpy_leg_control</exec_depend>
  <exec_depend>harpy_sim_node</exec_depend>
  <exec_depend>harpy_driver_template</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
