<!-- SPDX-License-Identifier: Apache-2.0 -->
<!--
  Simulator, controller and (with output) recorder of braitenberg_ros, as braitenberg.launch.py:
  ros2 launch braitenberg_ros braitenberg.launch.xml [scenario:=FILE] [mode:=lockstep|realtime]
    [episodes:=N] [namespace:=NS] [output:=BAG|none] [use_sim_time:=true|false]
    [robots:=N] [publish_clock:=true|false] [start_timeout:=S]
  robots:=N > 1 includes braitenberg.launch.py with the same arguments (a simulator and a
  controller per robot in <namespace>/robot<r>, one time axis; docs/ros-robots.md).
  publish_clock:=false: the simulator follows the lockstep time source already on the domain.
  With a recorder the simulator waits for recorder/ready (wait_for) and the launch ends when
  the recorder has written `episodes` complete episodes; without one, when the simulator exits
  after its last episode (exit_when_done).
  Failures are loud, as in the Python file: braitenberg_checks.launch.py (included first)
  checks the arguments before any node starts and ends the launch with status 1 when a node
  exits non-zero, naming the argument or the node (on_exit="shutdown" alone would exit 0).
-->
<launch>
  <arg name="scenario" default="$(find-pkg-share braitenberg_ros)/config/fig2a_additive.yaml"
       description="scenario file (a ROS 2 parameters file for every node)"/>
  <arg name="mode" default="lockstep" description="lockstep or realtime"/>
  <arg name="episodes" default="1" description="episodes to run (0 = until stopped)"/>
  <arg name="namespace" default="" description="namespace of the robot"/>
  <arg name="output" default="none"
       description="bag directory to record into (must not exist); none = no recorder"/>
  <arg name="use_sim_time" default="true"
       description="controller and recorder take time from /clock"/>
  <arg name="robots" default="1"
       description="robots, each in namespace/robot(r) when more than one, one time axis"/>
  <arg name="publish_clock" default="true"
       description="the simulator is the time source (/clock); false = follow the one on the domain"/>
  <arg name="start_timeout" default="60"
       description="the simulator exits 1, naming what it waited for and who held it, if its first episode cannot start within this many seconds (0 = no bound)"/>

  <include file="$(dirname)/braitenberg_checks.launch.py"/>

  <group if="$(eval 'int(&quot;$(var robots)&quot;) &gt; 1')">
    <include file="$(dirname)/braitenberg.launch.py">
      <arg name="scenario" value="$(var scenario)"/>
      <arg name="mode" value="$(var mode)"/>
      <arg name="episodes" value="$(var episodes)"/>
      <arg name="namespace" value="$(var namespace)"/>
      <arg name="output" value="$(var output)"/>
      <arg name="use_sim_time" value="$(var use_sim_time)"/>
      <arg name="robots" value="$(var robots)"/>
      <arg name="publish_clock" value="$(var publish_clock)"/>
      <arg name="start_timeout" value="$(var start_timeout)"/>
    </include>
  </group>

  <group if="$(eval '&quot;$(var output)&quot;.strip().lower() not in (&quot;&quot;, &quot;none&quot;) and int(&quot;$(var robots)&quot;) == 1')">
    <push-ros-namespace namespace="$(var namespace)"/>
    <node pkg="braitenberg_ros" exec="simulator" name="simulator" output="screen">
      <param from="$(var scenario)"/>
      <param name="mode" value="$(var mode)"/>
      <param name="episodes" value="$(var episodes)"/>
      <param name="scenario_file" value="$(var scenario)"/>
      <param name="publish_clock" value="$(var publish_clock)"/>
      <param name="start_timeout" value="$(var start_timeout)"/>
      <param name="wait_for" value="[recorder]"/>
    </node>
    <node pkg="braitenberg_ros" exec="controller" name="controller" output="screen">
      <param from="$(var scenario)"/>
      <param name="mode" value="$(var mode)"/>
      <param name="episodes" value="$(var episodes)"/>
      <param name="scenario_file" value="$(var scenario)"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
    </node>
    <node pkg="braitenberg_ros" exec="recorder" name="recorder" output="screen" on_exit="shutdown">
      <param from="$(var scenario)"/>
      <param name="mode" value="$(var mode)"/>
      <param name="episodes" value="$(var episodes)"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
      <param name="output" value="$(var output)"/>
      <param name="scenario_file" value="$(var scenario)"/>
    </node>
  </group>

  <group if="$(eval 'not (&quot;$(var output)&quot;.strip().lower() not in (&quot;&quot;, &quot;none&quot;)) and int(&quot;$(var robots)&quot;) == 1')">
    <push-ros-namespace namespace="$(var namespace)"/>
    <node pkg="braitenberg_ros" exec="simulator" name="simulator" output="screen" on_exit="shutdown">
      <param from="$(var scenario)"/>
      <param name="mode" value="$(var mode)"/>
      <param name="episodes" value="$(var episodes)"/>
      <param name="scenario_file" value="$(var scenario)"/>
      <param name="publish_clock" value="$(var publish_clock)"/>
      <param name="start_timeout" value="$(var start_timeout)"/>
      <param name="exit_when_done" value="$(eval '$(var episodes) > 0')"/>
    </node>
    <node pkg="braitenberg_ros" exec="controller" name="controller" output="screen">
      <param from="$(var scenario)"/>
      <param name="mode" value="$(var mode)"/>
      <param name="episodes" value="$(var episodes)"/>
      <param name="scenario_file" value="$(var scenario)"/>
      <param name="use_sim_time" value="$(var use_sim_time)"/>
    </node>
  </group>
</launch>
