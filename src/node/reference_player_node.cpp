// reference_player: plays a scenario file's reference on `reference` as a
// MultiDOFJointTrajectory of N points at t + k dt (k = 1..N; N and dt from npe.yaml), at a
// fixed rate on ROS time (so it follows /clock under use_sim_time).
#include "npe_control/core/settings.h"
#include "npe_control/node/conversions.h"
#include "npe_control/node/params.h"
#include "npe_control/sim/scenario.h"

#include <ros/package.h>
#include <ros/ros.h>
#include <trajectory_msgs/MultiDOFJointTrajectory.h>

#include <string>

int main(int argc, char** argv) {
  ros::init(argc, argv, "reference_player");
  ros::NodeHandle nh, pnh("~");
  const std::string share = ros::package::getPath("npe_control");
  const std::string default_scenario = share + "/config/scenarios/takeoff_land.yaml";
  const std::string default_config = share + "/config/npe.yaml";
  std::string scenario_path = default_scenario, config_path = default_config, frame = "world";
  double rate_hz = 50.0, duration_s = 0.0, start_delay_s = 2.0;
  bool exit_at_end = true;
  // Every key of config/ros/reference_player.yaml, with its unit and range; others are refused.
  npe::ParamReader params("reference_player", npe::privateParams(pnh));
  params.read("scenario", scenario_path);
  params.read("config", config_path);
  params.read("rate", rate_hz, npe::Range::aboveUpTo(0.0, 1000.0), "Hz");
  params.read("duration", duration_s, npe::Range::any(), "s");
  params.read("start_delay", start_delay_s, npe::Range::atLeast(0.0), "s");
  params.read("exit_at_end", exit_at_end);
  params.read("world_frame", frame);
  if (!params.ok()) {
    ROS_FATAL("%s", params.error().c_str());
    return 1;
  }
  if (scenario_path.empty()) scenario_path = default_scenario;
  if (config_path.empty()) config_path = default_config;
  npe::Scenario scenario;
  int horizon = 0;
  double dt_s = 0.0;
  try {
    scenario = npe::loadScenario(scenario_path);
    const npe::NpeSettings settings = npe::loadSettings(config_path);
    horizon = settings.model.horizon;
    dt_s = settings.model.dt_s;
  } catch (const std::exception& e) {
    ROS_FATAL("reference_player: %s", e.what());
    return 1;
  }
  if (duration_s <= 0.0) duration_s = scenario.duration_s;

  ros::Publisher pub = nh.advertise<trajectory_msgs::MultiDOFJointTrajectory>("reference", 5);
  trajectory_msgs::MultiDOFJointTrajectory msg;
  msg.header.frame_id = frame;
  msg.joint_names.assign(1, "base_link");
  msg.points.resize(horizon);

  // Wait for ROS time to start (under use_sim_time it is 0 until the first /clock).
  while (ros::ok() && ros::Time::now().isZero()) ros::WallDuration(0.01).sleep();
  const ros::Time t_start = ros::Time::now() + ros::Duration(start_delay_s);
  ROS_INFO(
      "reference_player: scenario %s (%s reference), %.1f s from t = %.1f s, N = %d, dt = "
      "%.3f s, %.0f Hz",
      scenario.name.c_str(), scenario.reference.typeName(), duration_s, t_start.toSec(), horizon,
      dt_s, rate_hz);
  ros::Rate rate(rate_hz);
  while (ros::ok()) {
    const ros::Time now = ros::Time::now();
    const double t = (now - t_start).toSec();
    if (t > duration_s && exit_at_end) break;
    const double t_play = std::min(t, duration_s);  // after the end: hold the last sample
    msg.header.stamp = now;
    for (int k = 1; k <= horizon; ++k) {
      const npe::ReferencePoint r = scenario.reference.sample(t_play + k * dt_s);
      npe::trajectoryPoint(r.position_m, r.velocity_mps, r.yaw_rad, k * dt_s, msg.points[k - 1]);
    }
    pub.publish(msg);
    ros::spinOnce();
    rate.sleep();
  }
  ROS_INFO("reference_player: played %.1f s of %s", duration_s, scenario.name.c_str());
  return 0;
}
