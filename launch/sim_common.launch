<!-- Simulator + npe_controller + reference player for one scenario. Included by the
     per-scenario launch files; usable directly with scenario:=FILE. -->
<launch>
  <arg name="scenario" doc="scenario file (config/scenarios/*.yaml)"/>
  <arg name="controller" default="npe" doc="npe | lmpc | pd | nmpc"/>
  <arg name="rviz" default="false" doc="start rviz with config/npe_rviz.rviz"/>
  <arg name="record" default="" doc="bag path to record the analysis topics to; empty = no bag"/>
  <arg name="table_in" default="" doc="table file loaded at start (empty = start empty)"/>
  <arg name="table_out" default="" doc="table file saved at shutdown (empty = not saved)"/>
  <arg name="duration" default="0" doc="[s] flight length after the start delay; 0 = the scenario's"/>
  <arg name="config" default="$(find npe_control)/config/npe.yaml" doc="controller settings"/>
  <arg name="use_sim_time" default="false" doc="the simulator publishes /clock"/>
  <arg name="realtime_priority" default="0"
       doc="SCHED_FIFO priority of the controller's query thread and the simulator loop (0 = off)"/>
  <arg name="player_required" default="true" doc="the whole launch ends when the player ends"/>

  <param name="/use_sim_time" value="$(arg use_sim_time)"/>

  <node pkg="npe_control" type="quadrotor_sim" name="quadrotor_sim" output="screen">
    <rosparam command="load" file="$(find npe_control)/config/ros/quadrotor_sim.yaml"/>
    <param name="scenario" value="$(arg scenario)"/>
    <param name="config" value="$(arg config)"/>
    <param name="realtime_priority" value="$(arg realtime_priority)"/>
  </node>

  <node pkg="npe_control" type="npe_controller" name="npe_controller" output="screen">
    <rosparam command="load" file="$(find npe_control)/config/ros/npe_controller.yaml"/>
    <param name="controller" value="$(arg controller)"/>
    <param name="config" value="$(arg config)"/>
    <param name="table_in" value="$(arg table_in)"/>
    <param name="table_out" value="$(arg table_out)"/>
    <param name="realtime_priority" value="$(arg realtime_priority)"/>
  </node>

  <node pkg="npe_control" type="reference_player" name="reference_player" output="screen"
        required="$(arg player_required)">
    <rosparam command="load" file="$(find npe_control)/config/ros/reference_player.yaml"/>
    <param name="scenario" value="$(arg scenario)"/>
    <param name="config" value="$(arg config)"/>
    <param name="duration" value="$(arg duration)"/>
  </node>

  <node if="$(eval record != '')" pkg="rosbag" type="record" name="recorder" output="log"
        args="-O $(arg record) /odometry /reference /setpoint /command/wrench /npe/status"/>

  <node if="$(arg rviz)" pkg="rviz" type="rviz" name="rviz"
        args="-d $(find npe_control)/config/npe_rviz.rviz"/>
</launch>
