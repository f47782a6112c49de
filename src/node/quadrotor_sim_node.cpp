// quadrotor_sim: QuadrotorPlant (Simbody) stepped in real time at a fixed rate on absolute
// steady-clock deadlines (RateLoop, the same loop as npe_controller's query thread). The
// command/wrench callback copies the wrench into a RealtimeBuffer that the stepping loop reads
// without waiting; each step publishes the plant's (noisy) odometry (twist in child_frame_id, the
// body frame), tf world -> base_link, and /clock when use_sim_time is set.
#include "npe_control/core/rate_loop.h"
#include "npe_control/core/settings.h"
#include "npe_control/node/conversions.h"
#include "npe_control/node/params.h"
#include "npe_control/node/realtime_buffer.h"
#include "npe_control/sim/odometry_delay.h"
#include "npe_control/sim/quadrotor_plant.h"
#include "npe_control/sim/scenario.h"

#include <geometry_msgs/TransformStamped.h>
#include <geometry_msgs/WrenchStamped.h>
#include <nav_msgs/Odometry.h>
#include <ros/package.h>
#include <ros/ros.h>
#include <rosgraph_msgs/Clock.h>
#include <tf2_ros/transform_broadcaster.h>
#include <visualization_msgs/MarkerArray.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <memory>
#include <string>

namespace npe {
namespace {

using SteadyClock = std::chrono::steady_clock;

struct CommandSample {
  Eigen::Vector4d u = Eigen::Vector4d::Zero();
  SteadyClock::time_point received{};
  bool valid = false;
};

class QuadrotorSimNode {
 public:
  QuadrotorSimNode(ros::NodeHandle& nh, ros::NodeHandle& pnh) : nh_(nh), pnh_(pnh) {}
  bool init();
  void run();  // until shutdown

 private:
  void step(SteadyClock::time_point now);  // one period of the plant, at `now`
  void onWrench(const geometry_msgs::WrenchStamped::ConstPtr& msg);
  void publishVehicleMarker(const ros::Time& stamp);

  ros::NodeHandle nh_, pnh_;
  std::string scenario_path_, config_path_, world_frame_ = "world", body_frame_ = "base_link";
  double rate_hz_ = 200.0, command_timeout_s_ = 0.1, marker_rate_hz_ = 10.0;
  int seed_ = 0, realtime_priority_ = 0;
  bool sim_time_ = false;
  Scenario scenario_;
  VehicleParams vehicle_;
  std::unique_ptr<QuadrotorPlant> plant_;
  RealtimeBuffer<CommandSample> command_;
  std::atomic<long> bad_commands_{0};
  RateLoop<> loop_{200.0};  // at rate_hz_ after init()
  long steps_ = 0, misses_logged_ = 0;
  bool timed_out_logged_ = false;

  double odometry_delay_s_ = -1.0;  // [s] < 0: the scenario's sim.odometry_delay_s
  std::unique_ptr<OdometryDelayLine> delay_line_;
  ros::Publisher odom_pub_, clock_pub_, marker_pub_;
  ros::Subscriber wrench_sub_;
  std::unique_ptr<tf2_ros::TransformBroadcaster> tf_;
  nav_msgs::Odometry odom_msg_;
  geometry_msgs::TransformStamped tf_msg_;
  rosgraph_msgs::Clock clock_msg_;
  visualization_msgs::MarkerArray vehicle_markers_;
};

bool QuadrotorSimNode::init() {
  const std::string share = ros::package::getPath("npe_control");
  const std::string default_scenario = share + "/config/scenarios/takeoff_land.yaml";
  const std::string default_config = share + "/config/npe.yaml";
  scenario_path_ = default_scenario;
  config_path_ = default_config;
  // Every key of config/ros/quadrotor_sim.yaml, with its unit and range; others are refused.
  ParamReader params("quadrotor_sim", privateParams(pnh_));
  params.read("scenario", scenario_path_);
  params.read("config", config_path_);
  params.read("rate", rate_hz_, Range::closed(10.0, 5000.0), "Hz");
  params.read("command_timeout", command_timeout_s_, Range::above(0.0), "s");
  params.read("marker_rate", marker_rate_hz_, Range::aboveUpTo(0.0, 100.0), "Hz");
  params.read("seed", seed_, Range::atLeast(0));
  params.read("realtime_priority", realtime_priority_, Range::closed(0, 99));
  params.read("world_frame", world_frame_);
  params.read("body_frame", body_frame_);
  params.read("odometry_delay", odometry_delay_s_, Range::closed(-1.0, 0.1), "s");
  if (!params.ok()) {
    ROS_FATAL("%s", params.error().c_str());
    return false;
  }
  if (scenario_path_.empty()) scenario_path_ = default_scenario;
  if (config_path_.empty()) config_path_ = default_config;
  loop_ = RateLoop<>(rate_hz_);
  nh_.param("/use_sim_time", sim_time_, false);
  try {
    scenario_ = loadScenario(scenario_path_);
    vehicle_ = loadSettings(config_path_).vehicle;
    plant_ = std::make_unique<QuadrotorPlant>(vehicle_, scenario_.sim,
                                              static_cast<std::uint64_t>(seed_));
    plant_->reset(scenario_.start_position_m, scenario_.start_yaw_rad);
    if (odometry_delay_s_ < 0.0) odometry_delay_s_ = scenario_.sim.odometry_delay_s;
    delay_line_ = std::make_unique<OdometryDelayLine>(odometry_delay_s_, 1.0 / rate_hz_);
  } catch (const std::exception& e) {
    ROS_FATAL("quadrotor_sim: %s", e.what());
    return false;
  }
  odom_pub_ = nh_.advertise<nav_msgs::Odometry>("odometry", 10);
  marker_pub_ = nh_.advertise<visualization_msgs::MarkerArray>("vehicle/markers", 2);
  if (sim_time_) clock_pub_ = nh_.advertise<rosgraph_msgs::Clock>("/clock", 10);
  wrench_sub_ = nh_.subscribe("command/wrench", 5, &QuadrotorSimNode::onWrench, this,
                              ros::TransportHints().tcpNoDelay());
  tf_ = std::make_unique<tf2_ros::TransformBroadcaster>();
  odom_msg_.header.frame_id = world_frame_;
  odom_msg_.child_frame_id = body_frame_;
  tf_msg_.header.frame_id = world_frame_;
  tf_msg_.child_frame_id = body_frame_;

  // The vehicle for rviz: a body box and four rotor discs, in the body frame.
  vehicle_markers_.markers.resize(5);
  for (int i = 0; i < 5; ++i) {
    auto& m = vehicle_markers_.markers[i];
    m.header.frame_id = body_frame_;
    m.ns = "vehicle";
    m.id = i;
    m.action = visualization_msgs::Marker::ADD;
    m.pose.orientation.w = 1.0;
    m.color.a = 1.0f;
    if (i == 0) {
      m.type = visualization_msgs::Marker::CUBE;
      m.scale.x = 0.12, m.scale.y = 0.12, m.scale.z = 0.05;
      m.color.r = 0.2f, m.color.g = 0.2f, m.color.b = 0.25f;
    } else {
      const Eigen::Vector3d& r = vehicle_.rotor_position_m[i - 1];
      m.type = visualization_msgs::Marker::CYLINDER;
      m.pose.position.x = r.x(), m.pose.position.y = r.y(), m.pose.position.z = r.z() + 0.02;
      m.scale.x = m.scale.y = 0.16, m.scale.z = 0.01;
      const bool front = r.x() > 0.0;  // front rotors orange, rear ones grey-blue
      m.color.r = front ? 1.0f : 0.3f, m.color.g = front ? 0.5f : 0.4f;
      m.color.b = front ? 0.0f : 0.7f;
      m.color.a = 0.8f;
    }
  }
  ROS_INFO("quadrotor_sim: scenario %s (%s), %.0f Hz, mass %.3f kg, start (%.2f, %.2f, %.2f)%s",
           scenario_.name.c_str(), scenario_path_.c_str(), rate_hz_, plant_->mass(),
           scenario_.start_position_m.x(), scenario_.start_position_m.y(),
           scenario_.start_position_m.z(), sim_time_ ? ", publishing /clock" : "");
  return true;
}

void QuadrotorSimNode::onWrench(const geometry_msgs::WrenchStamped::ConstPtr& msg) {
  CommandSample c;
  if (!inputFromWrench(msg->wrench, c.u)) {
    ++bad_commands_;
    ROS_WARN_THROTTLE(1.0,
                      "quadrotor_sim: refused a non-finite command/wrench (rotors keep the "
                      "last good command until command_timeout)");
    return;
  }
  c.received = SteadyClock::now();
  c.valid = true;
  command_.write(c);
}

void QuadrotorSimNode::publishVehicleMarker(const ros::Time& stamp) {
  for (auto& m : vehicle_markers_.markers) m.header.stamp = stamp;
  marker_pub_.publish(vehicle_markers_);
}

void QuadrotorSimNode::run() {
  const std::string refused = setThisThreadFifoPriority(realtime_priority_);
  if (!refused.empty())
    ROS_WARN("quadrotor_sim: SCHED_FIFO priority %d refused (%s): normal scheduling",
             realtime_priority_, refused.c_str());
  loop_.run([] { return ros::ok(); }, [this](SteadyClock::time_point now) { step(now); });
  ROS_INFO("quadrotor_sim: %ld steps, %ld overruns, %.1f s simulated", steps_, loop_.stats().misses,
           plant_->time());
}

void QuadrotorSimNode::step(SteadyClock::time_point now) {
  const double dt = 1.0 / rate_hz_;
  if (loop_.stats().misses > misses_logged_) {  // the previous step overran
    misses_logged_ = loop_.stats().misses;
    ROS_WARN_THROTTLE(10.0, "quadrotor_sim: %ld steps overran the %.1f ms period", misses_logged_,
                      dt * 1e3);
  }
  const CommandSample& c = command_.readFromRT();
  Eigen::Vector4d u = Eigen::Vector4d::Zero();
  const bool fresh =
      c.valid && std::chrono::duration<double>(now - c.received).count() <= command_timeout_s_;
  if (fresh) {
    u = c.u;
    timed_out_logged_ = false;
  } else if (c.valid && !timed_out_logged_) {
    ROS_WARN("quadrotor_sim: no command/wrench for %.3f s: rotors off", command_timeout_s_);
    timed_out_logged_ = true;
  }
  plant_->step(u, dt);
  ++steps_;
  if (plant_->failed()) {
    ROS_ERROR_THROTTLE(5.0, "quadrotor_sim: the simulation failed (non-finite state)");
  }
  const ros::Time stamp = sim_time_ ? ros::Time(1.0 + plant_->time()) : ros::Time::now();
  if (sim_time_) {
    clock_msg_.clock = stamp;
    clock_pub_.publish(clock_msg_);
  }
  // Published odometry_delay after its measurement, stamped with the measurement time.
  delay_line_->push(stamp.toSec(), plant_->odometry());
  double measured_s = 0.0;
  QuadrotorPlant::State x;
  if (delay_line_->output(stamp.toSec(), &measured_s, &x)) {
    odom_msg_.header.stamp = ros::Time(measured_s);
    odometryFromState(x, TwistFrame::kChild, odom_msg_);  // as nav_msgs/Odometry defines
    odom_pub_.publish(odom_msg_);
  }
  tf_msg_.header.stamp = stamp;
  tf_msg_.transform.translation.x = odom_msg_.pose.pose.position.x;
  tf_msg_.transform.translation.y = odom_msg_.pose.pose.position.y;
  tf_msg_.transform.translation.z = odom_msg_.pose.pose.position.z;
  tf_msg_.transform.rotation = odom_msg_.pose.pose.orientation;
  tf_->sendTransform(tf_msg_);
  const int marker_every = std::max(1, static_cast<int>(std::lround(rate_hz_ / marker_rate_hz_)));
  if (steps_ % marker_every == 0) publishVehicleMarker(stamp);
}

}  // namespace
}  // namespace npe

int main(int argc, char** argv) {
  ros::init(argc, argv, "quadrotor_sim");
  ros::NodeHandle nh, pnh("~");
  npe::QuadrotorSimNode node(nh, pnh);
  if (!node.init()) return 1;
  ros::AsyncSpinner spinner(1);
  spinner.start();
  node.run();
  spinner.stop();
  return 0;
}
