// npe_controller: the ROS wiring around the core's Supervisor and Controller (npe, lmpc, pd,
// nmpc): parameters, callbacks, services, publishers, timers. What a tick does is
// core/supervisor.h; what the node makes of parameters, inputs, ticks and requests is
// node/controller_params.h, inputs.h, status.h, markers.h, diagnostics.h, paths.h,
// service_requests.h and log_feed.h, which need no ROS master.
//
// Threads:
//  - query thread: a RateLoop at `rate`; each tick reads the newest odometry and reference
//    without waiting, runs one Supervisor tick (which owns the controller, hence the table,
//    and the observer), publishes command/wrench itself (the control loop's latency: a
//    hand-off delayed it by up to a period and dropped some under load), fills npe/status
//    and npe/disturbance (RealtimePublisher: try-lock, never waits), then carries out a
//    pending save/clear/reset-observer request.
//  - one publisher thread per RealtimePublisher: publishes what the query thread filled
//    (roscpp's publish() serialises, hence allocates, and locks).
//  - the scheduler's worker thread (npe, threaded mode): NLP + local QP.
//  - ROS spinner threads: the callbacks (through the InputGate), the marker, log,
//    diagnostics and path timers.
#include "npe_control/ControllerStatus.h"
#include "npe_control/core/controller.h"
#include "npe_control/core/rate_loop.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/supervisor.h"
#include "npe_control/core/timing.h"
#include "npe_control/node/controller_params.h"
#include "npe_control/node/conversions.h"
#include "npe_control/node/diagnostics.h"
#include "npe_control/node/inputs.h"
#include "npe_control/node/log_feed.h"
#include "npe_control/node/markers.h"
#include "npe_control/node/params.h"
#include "npe_control/node/paths.h"
#include "npe_control/node/realtime_buffer.h"
#include "npe_control/node/service_requests.h"
#include "npe_control/node/status.h"

#include <diagnostic_msgs/DiagnosticArray.h>
#include <geometry_msgs/PoseStamped.h>
#include <geometry_msgs/WrenchStamped.h>
#include <nav_msgs/Odometry.h>
#include <nav_msgs/Path.h>
#include <ros/package.h>
#include <ros/ros.h>
#include <std_srvs/Trigger.h>
#include <trajectory_msgs/MultiDOFJointTrajectory.h>
#include <visualization_msgs/MarkerArray.h>

#include <atomic>
#include <chrono>
#include <csignal>
#include <memory>
#include <string>
#include <thread>
#include <vector>

namespace npe {
namespace {

using SteadyClock = std::chrono::steady_clock;
using npe_control::ControllerStatus;

double secondsSince(SteadyClock::time_point since, SteadyClock::time_point now) {
  return std::chrono::duration<double>(now - since).count();
}

class NpeControllerNode {
 public:
  NpeControllerNode(ros::NodeHandle& nh, ros::NodeHandle& pnh) : nh_(nh), pnh_(pnh) {}
  ~NpeControllerNode() { stop(); }
  bool init();  ///< parameters, controller, table; false + ROS_FATAL on error
  void start();
  void stop();  ///< stops the query thread and the worker, saves table_out; idempotent

 private:
  void onOdometry(const nav_msgs::Odometry::ConstPtr& msg);
  void onReference(const trajectory_msgs::MultiDOFJointTrajectory::ConstPtr& msg);
  void onSetpoint(const geometry_msgs::PoseStamped::ConstPtr& msg);
  void logRefused(ReferenceCheck check, double jump_m, const char* what,
                  const std::string& frame_id);
  void onMarkerTimer(const ros::WallTimerEvent&);
  void onLogTimer(const ros::WallTimerEvent&);
  void onDiagnosticsTimer(const ros::WallTimerEvent&);
  void onPathTimer(const ros::WallTimerEvent&);
  void queryLoop();
  void tick(SteadyClock::time_point now);

  ros::NodeHandle nh_, pnh_;
  ControllerParams p_;

  std::unique_ptr<Supervisor> supervisor_;  // the query thread's after start()
  NpeScheduler* npe_ = nullptr;             // the controller's table, if it has one

  std::unique_ptr<InputGate> inputs_;  // callbacks -> query thread

  // Query thread.
  std::thread query_thread_;
  std::atomic<bool> running_{false};
  bool stopped_ = false;
  SteadyClock::time_point t0_;
  RateLoop<> loop_{200.0};
  geometry_msgs::WrenchStamped wrench_msg_;
  ros::Publisher wrench_pub_;
  // Filled by the query thread; published by the timers, npe/status and npe/disturbance by
  // threads of their own.
  std::unique_ptr<StatusPublishers> status_;
  std::unique_ptr<MarkerFeed> markers_;
  std::unique_ptr<DiagnosticsFeed> diagnostics_;
  std::unique_ptr<PathFeed> paths_;
  std::unique_ptr<LogFeed> log_;
  std::unique_ptr<ServiceRequests> requests_;  // services -> query thread, between two ticks

  // Timers.
  ReferenceSamples reference_markers_;
  visualization_msgs::MarkerArray marker_msg_;
  diagnostic_msgs::DiagnosticArray diagnostics_msg_;
  nav_msgs::Path predicted_msg_, reference_msg_;
  ros::Publisher status_pub_, disturbance_pub_, marker_pub_, diagnostics_pub_, predicted_pub_,
      reference_pub_;

  std::vector<ros::Subscriber> subs_;
  std::vector<ros::ServiceServer> services_;
  ros::WallTimer marker_timer_, log_timer_, diagnostics_timer_, path_timer_;
};

bool NpeControllerNode::init() {
  const std::string share = ros::package::getPath("npe_control");
  const std::string default_config =
      share.empty() ? defaultConfigPath() : share + "/config/npe.yaml";
  // Every key of config/ros/npe_controller.yaml, with its unit and range; others are refused.
  const std::string refused = readControllerParams(privateParams(pnh_), default_config, p_);
  if (!refused.empty()) {
    ROS_FATAL("%s", refused.c_str());
    return false;
  }
  inputs_ = std::make_unique<InputGate>(p_.odometry, p_.supervision.odometry_timeout_s,
                                        p_.max_reference_jump_m);
  NpeSettings settings;
  try {
    supervisor_ = makeSupervisor(p_, settings);
  } catch (const std::exception& e) {
    ROS_FATAL("npe_controller: %s", e.what());
    return false;
  }
  npe_ = supervisor_->controller().scheduler();
  if (p_.controller == "nmpc")
    ROS_WARN(
        "npe_controller: controller nmpc solves the NLP inside the query thread: it cannot keep "
        "%.0f Hz (deadline misses are counted in npe/status)",
        p_.rate_hz);
  requests_ = std::make_unique<ServiceRequests>(*supervisor_, p_.controller, p_.table_out,
                                                [this] { markers_->markTableChanged(); });
  if (npe_ && !p_.table_in.empty()) {
    std::string line;
    if (requests_->loadTable(p_.table_in, line))
      ROS_INFO("npe_controller: %s", line.c_str());
    else
      ROS_WARN("npe_controller: %s", line.c_str());
  }
  markers_ = std::make_unique<MarkerFeed>(p_.controller, npe_ != nullptr, settings.table.max_size,
                                          p_.path_length);
  paths_ = std::make_unique<PathFeed>(settings, p_.rate_hz, p_.path_rate_hz);
  diagnostics_ =
      std::make_unique<DiagnosticsFeed>(p_.health, p_.rate_hz, ros::this_node::getName().substr(1));
  log_ = std::make_unique<LogFeed>(p_.supervision);
  loop_ = RateLoop<>(p_.rate_hz);
  wrench_msg_.header.frame_id = p_.odometry.body_frame;

  wrench_pub_ = nh_.advertise<geometry_msgs::WrenchStamped>("command/wrench", 10);
  status_pub_ = nh_.advertise<ControllerStatus>("npe/status", 50);
  marker_pub_ = nh_.advertise<visualization_msgs::MarkerArray>("npe/markers", 2);
  disturbance_pub_ = nh_.advertise<geometry_msgs::WrenchStamped>("npe/disturbance", 50);
  diagnostics_pub_ = nh_.advertise<diagnostic_msgs::DiagnosticArray>("/diagnostics", 10);
  predicted_pub_ = nh_.advertise<nav_msgs::Path>("npe/predicted_path", 2);
  reference_pub_ = nh_.advertise<nav_msgs::Path>("npe/reference_path", 2);
  // The message still pending at stop() is published only before shutdown.
  const auto publisher = [](const ros::Publisher& pub) {
    return [pub](const auto& msg) {
      if (ros::ok()) pub.publish(msg);
    };
  };
  status_ = std::make_unique<StatusPublishers>(p_.controller, p_.odometry.world_frame,
                                               publisher(status_pub_), publisher(disturbance_pub_));
  const auto hints = ros::TransportHints().tcpNoDelay();
  subs_.push_back(nh_.subscribe("odometry", 5, &NpeControllerNode::onOdometry, this, hints));
  subs_.push_back(nh_.subscribe("reference", 5, &NpeControllerNode::onReference, this, hints));
  subs_.push_back(nh_.subscribe("setpoint", 5, &NpeControllerNode::onSetpoint, this, hints));
  using Srv = boost::function<bool(std_srvs::Trigger::Request&, std_srvs::Trigger::Response&)>;
  const auto service = [this](const char* name, ServiceRequest request) {
    services_.push_back(nh_.advertiseService(
        name, Srv([this, request](std_srvs::Trigger::Request&, std_srvs::Trigger::Response& res) {
          res.success = requests_->call(request, running_, res.message);
          return true;
        })));
  };
  service("npe/save_table", ServiceRequest::kSave);
  service("npe/clear_table", ServiceRequest::kClear);
  service("npe/reset_observer", ServiceRequest::kResetObserver);
  marker_timer_ = nh_.createWallTimer(ros::WallDuration(1.0 / p_.marker_rate_hz),
                                      &NpeControllerNode::onMarkerTimer, this);
  log_timer_ = nh_.createWallTimer(ros::WallDuration(0.5), &NpeControllerNode::onLogTimer, this);
  ROS_INFO("npe_controller: %s", describeStartup(p_, *supervisor_).c_str());
  return true;
}

void NpeControllerNode::start() {
  t0_ = SteadyClock::now();
  running_.store(true);
  // The publisher threads one priority level below the query thread.
  const int publisher_priority = p_.realtime_priority > 1 ? p_.realtime_priority - 1 : 0;
  const std::string refused = status_->start(publisher_priority);
  if (!refused.empty())
    ROS_WARN("npe_controller: SCHED_FIFO priority %d for the publisher threads refused (%s)",
             publisher_priority, refused.c_str());
  query_thread_ = std::thread(&NpeControllerNode::queryLoop, this);
  // After t0_ is set: the reports read it. Once a second, as diag_* thresholds count.
  diagnostics_timer_ =
      nh_.createWallTimer(ros::WallDuration(1.0), &NpeControllerNode::onDiagnosticsTimer, this);
  path_timer_ = nh_.createWallTimer(ros::WallDuration(1.0 / p_.path_rate_hz),
                                    &NpeControllerNode::onPathTimer, this);
}

void NpeControllerNode::stop() {
  if (stopped_) return;
  stopped_ = true;
  running_.store(false);
  if (query_thread_.joinable()) query_thread_.join();
  if (status_) {  // init() succeeded
    status_->stop();
    ROS_INFO(
        "npe_controller: %s",
        publishingSummary(countsOf(status_->status()), countsOf(status_->disturbance())).c_str());
  }
  if (npe_) npe_->stop();
  if (!npe_ || p_.table_out.empty()) return;
  std::string line;
  if (requests_->saveTable(line))
    ROS_INFO("npe_controller: %s", line.c_str());
  else
    ROS_ERROR("npe_controller: %s", line.c_str());
}

// ---------------------------------------------------------------------------------------
// Callbacks: the InputGate checks and hands over; refusals are logged here.

void NpeControllerNode::onOdometry(const nav_msgs::Odometry::ConstPtr& msg) {
  const double now_s = ros::Time::now().toSec();
  const OdometryCheck check = inputs_->offerOdometry(*msg, now_s, SteadyClock::now());
  if (check != OdometryCheck::kOk)
    ROS_WARN_THROTTLE(1.0, "npe_controller: %s", inputs_->refusal(check, *msg, now_s).c_str());
}

void NpeControllerNode::onReference(const trajectory_msgs::MultiDOFJointTrajectory::ConstPtr& msg) {
  double jump_m = 0.0;
  const ReferenceCheck check = inputs_->offerTrajectory(*msg, ros::Time::now().toSec(), &jump_m);
  if (check != ReferenceCheck::kOk) logRefused(check, jump_m, "reference", msg->header.frame_id);
}

void NpeControllerNode::onSetpoint(const geometry_msgs::PoseStamped::ConstPtr& msg) {
  double jump_m = 0.0;
  const ReferenceCheck check = inputs_->offerSetpoint(*msg, ros::Time::now().toSec(), &jump_m);
  if (check != ReferenceCheck::kOk) logRefused(check, jump_m, "setpoint", msg->header.frame_id);
}

// One throttle for references and setpoints.
void NpeControllerNode::logRefused(ReferenceCheck check, double jump_m, const char* what,
                                   const std::string& frame_id) {
  ROS_WARN_THROTTLE(1.0, "npe_controller: %s",
                    inputs_->refusal(check, jump_m, what, frame_id).c_str());
}

// ---------------------------------------------------------------------------------------
// Query thread.

void NpeControllerNode::queryLoop() {
  const std::string refused = setThisThreadFifoPriority(p_.realtime_priority);
  if (!refused.empty())
    ROS_WARN("npe_controller: SCHED_FIFO priority %d refused (%s): normal scheduling",
             p_.realtime_priority, refused.c_str());
  loop_.run([this] { return running_.load(std::memory_order_relaxed) && ros::ok(); },
            [this](SteadyClock::time_point woke) {
              tick(woke);
              requests_->serve();
            });
}

void NpeControllerNode::tick(SteadyClock::time_point now) {
  const double t_ros = ros::Time::now().toSec();  // the reference's clock (its stamps)
  const OdometryInput odometry = inputs_->odometry(t0_);
  const ReferenceSamples* reference = inputs_->reference();
  const TickResult& r = supervisor_->tick(secondsSince(t0_, now), t_ros, odometry, reference);
  markers_->addTick(*supervisor_, r, odometry);
  diagnostics_->addTick(*supervisor_, r, loop_.stats(), secondsSince(t0_, now));
  paths_->addTick(*supervisor_, r, odometry);
  log_->addTick(r);

  // The command at once; the others filled in place under a try-lock (a busy lock skips
  // this tick's message, counted).
  const ros::Time stamp = ros::Time::now();
  wrench_msg_.header.stamp = stamp;
  wrenchFromInput(r.u, wrench_msg_.wrench);
  wrench_pub_.publish(wrench_msg_);
  status_->publish(stamp, *supervisor_, r, odometry, reference, inputs_->refused(), loop_.stats(),
                   elapsedMs(now));
}

// ---------------------------------------------------------------------------------------
// Non-real-time side: markers, logs and diagnostics.

void NpeControllerNode::onMarkerTimer(const ros::WallTimerEvent&) {
  markers_->collect();
  if (marker_pub_.getNumSubscribers() == 0) return;
  inputs_->referenceInEffect(reference_markers_);
  markers_->build(p_.odometry.world_frame, ros::Time::now(), reference_markers_, marker_msg_);
  marker_pub_.publish(marker_msg_);
}

void NpeControllerNode::onLogTimer(const ros::WallTimerEvent&) {
  const LogFeed::Lines& l =
      log_->report(countsOf(status_->status()), countsOf(status_->disturbance()));
  if (l.publishing) ROS_INFO("npe_controller: %s", l.publishing_text.c_str());
  if (l.dropped) ROS_WARN_THROTTLE(5.0, "npe_controller: %s", l.dropped_text.c_str());
  // One throttle per mode, as each mode's warning is its own line.
  if (l.mode == ControlMode::kNoOdometry)
    ROS_WARN_THROTTLE(5.0, "npe_controller: %s", l.mode_text.c_str());
  else if (l.mode == ControlMode::kStaleHover)
    ROS_WARN_THROTTLE(1.0, "npe_controller: %s", l.mode_text.c_str());
  else if (l.mode == ControlMode::kStaleZero)
    ROS_WARN_THROTTLE(1.0, "npe_controller: %s", l.mode_text.c_str());
}

void NpeControllerNode::onDiagnosticsTimer(const ros::WallTimerEvent&) {
  diagnostics_->report(secondsSince(t0_, SteadyClock::now()), inputs_->refused(), ros::Time::now(),
                       diagnostics_msg_);
  diagnostics_pub_.publish(diagnostics_msg_);
}

void NpeControllerNode::onPathTimer(const ros::WallTimerEvent&) {
  if (!paths_->build(p_.odometry.world_frame, ros::Time::now(), predicted_msg_, reference_msg_))
    return;
  predicted_pub_.publish(predicted_msg_);
  reference_pub_.publish(reference_msg_);
}

}  // namespace
}  // namespace npe

// SIGTERM (systemd, docker stop, kill) shuts down like roscpp's own SIGINT handler does, so
// the table is saved to table_out instead of being lost.
void onSigterm(int) { ros::requestShutdown(); }

int main(int argc, char** argv) {
  ros::init(argc, argv, "npe_controller");
  std::signal(SIGTERM, onSigterm);
  ros::NodeHandle nh, pnh("~");
  npe::NpeControllerNode node(nh, pnh);
  if (!node.init()) return 1;
  ros::AsyncSpinner spinner(2);
  spinner.start();
  node.start();
  ros::waitForShutdown();
  spinner.stop();
  node.stop();
  return 0;
}
