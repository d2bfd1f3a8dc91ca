<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>braitenberg_ros</name>
  <version>0.1.0</version>
  <description>
    Braitenberg vehicle 3a with noisy sensors on ROS 2 Jazzy: a simulator node, a
    controller node implementing the connection function F(s), an MCAP recorder,
    batch ensemble engines and an offline analysis against the drift-diffusion
    moment equations (Rano, Khamassi, Wong-Lin), with the paper's errors corrected.
  </description>
  <maintainer email="braitenberg-ros@example.org">braitenberg_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Placeholders, like the README's "<this repository>": set them where the repository is published. -->
  <url type="website">https://example.org/braitenberg_ros</url>
  <url type="repository">https://example.org/braitenberg_ros.git</url>
  <url type="bugtracker">https://example.org/braitenberg_ros/issues</url>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <!-- bags.cdr reads message layouts (rosidl_parser.definition), as the generated messages do -->
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>launch_xml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- mcap (>= 1.6) has no rosdep key: pip install mcap (docs/ros.md, "Install into a ROS 2 Jazzy
       installation"). -->
  <exec_depend>domain_coordinator</exec_depend>
  <!-- braitenberg sweep: dask[distributed], pyarrow and xarray have no rosdep key (pip) -->
  <exec_depend>python3-pandas</exec_depend>
  <exec_depend>python3-bokeh-pip</exec_depend>

  <!-- Each test_depend has a test behind it (test/test_package_xml.py checks the list). -->
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-catkin-pkg</test_depend>
  <test_depend>domain_coordinator</test_depend>
  <test_depend>mcap-ros2-support</test_depend>
  <test_depend>python3-colcon-common-extensions</test_depend>
  <test_depend>python3-mypy</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-types-pyyaml</test_depend>
  <!-- No rosdep key for rosbags or ruff: pip install rosbags ruff for the tests. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
