<!-- The lissajous scenario (config/scenarios/lissajous.yaml) flown in the simulator.
     Example: roslaunch npe_control sim_lissajous.launch controller:=npe rviz:=true record:=/tmp/lissajous.bag -->
<launch>
  <arg name="controller" default="npe" doc="npe | lmpc | pd | nmpc"/>
  <arg name="rviz" default="false" doc="start rviz"/>
  <arg name="record" default="" doc="bag path (empty = no recording)"/>
  <arg name="table_in" default="" doc="table file loaded at start"/>
  <arg name="table_out" default="" doc="table file saved at shutdown"/>
  <arg name="duration" default="0" doc="[s] flight length; 0 = the scenario's duration"/>
  <arg name="use_sim_time" default="false" doc="the simulator publishes /clock"/>
  <arg name="realtime_priority" default="0" doc="SCHED_FIFO priority of the 200 Hz loops (0 = off)"/>
  <include file="$(find npe_control)/launch/sim_common.launch">
    <arg name="scenario" value="$(find npe_control)/config/scenarios/lissajous.yaml"/>
    <arg name="controller" value="$(arg controller)"/>
    <arg name="rviz" value="$(arg rviz)"/>
    <arg name="record" value="$(arg record)"/>
    <arg name="table_in" value="$(arg table_in)"/>
    <arg name="table_out" value="$(arg table_out)"/>
    <arg name="duration" value="$(arg duration)"/>
    <arg name="use_sim_time" value="$(arg use_sim_time)"/>
    <arg name="realtime_priority" value="$(arg realtime_priority)"/>
  </include>
</launch>
