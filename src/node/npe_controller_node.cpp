// npe_controller: the ROS wiring around the core's Supervisor and Controller (npe, lmpc, pd,
// nmpc): parameters, callbacks, services, publishers, timers. What a tick does is
// core/supervisor.h; the inputs' hand-over, the status, the markers, /diagnostics and the
// paths are node/inputs.h, node/status.h, node/markers.h, node/diagnostics.h and
// node/paths.h.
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
#include "npe_control/node/conversions.h"
#include "npe_control/node/diagnostics.h"
#include "npe_control/node/inputs.h"
#include "npe_control/node/markers.h"
#include "npe_control/node/params.h"
#include "npe_control/node/paths.h"
#include "npe_control/node/realtime_buffer.h"
#include "npe_control/node/realtime_publisher.h"
#include "npe_control/node/request_mailbox.h"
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
#include <cstdint>
#include <cstdio>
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

// Requests from the service callbacks to the query thread.
enum Request : int { kNone = 0, kSave = 1, kClear = 2, kResetObserver = 3 };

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
  bool callQueryThread(Request request, std_srvs::Trigger::Response& res);
  void onMarkerTimer(const ros::WallTimerEvent&);
  void onLogTimer(const ros::WallTimerEvent&);
  void onDiagnosticsTimer(const ros::WallTimerEvent&);
  void onPathTimer(const ros::WallTimerEvent&);
  void queryLoop();
  void tick(SteadyClock::time_point now);
  void serveRequest();
  void logPublishing() const;

  ros::NodeHandle nh_, pnh_;
  std::string controller_name_ = "npe", config_path_, table_in_, table_out_;
  std::string world_frame_ = "world", body_frame_ = "base_link", twist_frame_name_ = "child";
  OdometryConvention odometry_convention_;
  SupervisorSettings supervision_;
  HealthThresholds health_;
  double rate_hz_ = 200.0, marker_rate_hz_ = 5.0, path_rate_hz_ = 10.0, max_reference_jump_m_ = 5.0;
  int path_length_ = 5000, realtime_priority_ = 0;

  std::unique_ptr<Supervisor> supervisor_;  // the query thread's after start()
  NpeScheduler* npe_ = nullptr;             // the controller's table, if it has one
  bool save_running_ = false;               // query thread: a background save started

  std::unique_ptr<InputGate> inputs_;  // callbacks -> query thread

  // Query thread.
  std::thread query_thread_;
  std::atomic<bool> running_{false};
  bool stopped_ = false;
  SteadyClock::time_point t0_;
  RateLoop<> loop_{200.0};
  // Prototypes of the RealtimePublishers' messages (frames, controller name).
  geometry_msgs::WrenchStamped wrench_msg_, disturbance_msg_;
  ControllerStatus status_msg_;
  ros::Publisher wrench_pub_, status_pub_, marker_pub_, disturbance_pub_;
  // The query thread fills, their threads publish (start() to stop()).
  std::unique_ptr<RealtimePublisher<geometry_msgs::WrenchStamped>> disturbance_rt_;
  std::unique_ptr<RealtimePublisher<ControllerStatus>> status_rt_;
  std::uint64_t dropped_logged_ = 0;  // log timer: skipped + replaced already warned of
  std::uint64_t log_ticks_ = 0;       // log timer (2 Hz) calls
  std::unique_ptr<MarkerFeed> markers_;
  std::unique_ptr<DiagnosticsFeed> diagnostics_;
  std::unique_ptr<PathFeed> paths_;
  std::atomic<int> mode_{static_cast<int>(ControlMode::kNoOdometry)};  // for the log timer
  std::atomic<double> odometry_age_s_{0.0};

  RequestMailbox requests_;  // services -> query thread, answered between two ticks

  // Marker timer.
  ReferenceSamples reference_markers_;
  visualization_msgs::MarkerArray marker_msg_;
  diagnostic_msgs::DiagnosticArray diagnostics_msg_;  // diagnostics timer
  nav_msgs::Path predicted_msg_, reference_msg_;      // path timer
  ros::Publisher diagnostics_pub_, predicted_pub_, reference_pub_;

  std::vector<ros::Subscriber> subs_;
  std::vector<ros::ServiceServer> services_;
  ros::WallTimer marker_timer_, log_timer_, diagnostics_timer_, path_timer_;
};

bool NpeControllerNode::init() {
  const std::string share = ros::package::getPath("npe_control");
  const std::string default_config =
      share.empty() ? defaultConfigPath() : share + "/config/npe.yaml";
  config_path_ = default_config;
  // Every key of config/ros/npe_controller.yaml, with its unit and range; others are refused.
  ParamReader params("npe_controller", privateParams(pnh_));
  params.read("controller", controller_name_);
  params.read("config", config_path_);
  params.read("table_in", table_in_);
  params.read("table_out", table_out_);
  params.read("rate", rate_hz_, Range::closed(1.0, 2000.0), "Hz");
  params.read("odometry_timeout", supervision_.odometry_timeout_s, Range::above(0.0), "s");
  params.read("hover_hold_time", supervision_.hover_hold_time_s, Range::atLeast(0.0), "s");
  params.read("compensate_odometry_delay", supervision_.compensate_odometry_delay);
  params.read("max_reference_jump", max_reference_jump_m_, Range::above(0.0), "m");
  params.read("marker_rate", marker_rate_hz_, Range::aboveUpTo(0.0, 100.0), "Hz");
  params.read("path_rate", path_rate_hz_, Range::aboveUpTo(0.0, 100.0), "Hz");
  params.read("path_length", path_length_, Range::closed(2, 1000000));
  params.read("world_frame", world_frame_);
  params.read("body_frame", body_frame_);
  params.read("odometry_twist_frame", twist_frame_name_, {"child", "world"});
  params.read("realtime_priority", realtime_priority_, Range::closed(0, 99));
  readHealthThresholds(params, health_);
  if (!params.ok()) {
    ROS_FATAL("%s", params.error().c_str());
    return false;
  }
  const std::string bad_thresholds = validateThresholds(health_, supervision_.odometry_timeout_s);
  if (!bad_thresholds.empty()) {
    ROS_FATAL("npe_controller: %s", bad_thresholds.c_str());
    return false;
  }
  if (config_path_.empty()) config_path_ = default_config;
  if (!isControllerName(controller_name_)) {
    ROS_FATAL("npe_controller: parameter ~controller: '%s' is not one of npe, lmpc, pd, nmpc",
              controller_name_.c_str());
    return false;
  }
  if (world_frame_.empty() || body_frame_.empty()) {
    ROS_FATAL("npe_controller: parameters ~world_frame and ~body_frame must not be empty");
    return false;
  }
  odometry_convention_.world_frame = world_frame_;
  odometry_convention_.body_frame = body_frame_;
  parseTwistFrame(twist_frame_name_, odometry_convention_.twist_frame);  // checked by read()
  inputs_ = std::make_unique<InputGate>(odometry_convention_, supervision_.odometry_timeout_s,
                                        max_reference_jump_m_);
  NpeSettings settings;
  try {
    settings = loadSettings(config_path_);
    SchedulerOptions options;
    options.mode = WorkerMode::kThreaded;
    options.control_dt_s = 1.0 / rate_hz_;
    supervisor_ = std::make_unique<Supervisor>(makeController(controller_name_, settings, options),
                                               settings, supervision_);
  } catch (const std::exception& e) {
    ROS_FATAL("npe_controller: %s", e.what());
    return false;
  }
  npe_ = supervisor_->controller().scheduler();
  if (controller_name_ == "nmpc")
    ROS_WARN(
        "npe_controller: controller nmpc solves the NLP inside the query thread: it cannot keep "
        "%.0f Hz (deadline misses are counted in npe/status)",
        rate_hz_);
  if (npe_ && !table_in_.empty()) {
    std::string why;
    if (npe_->loadTable(table_in_, &why))
      ROS_INFO("npe_controller: loaded %d table elements from %s", npe_->table().size(),
               table_in_.c_str());
    else
      ROS_WARN("npe_controller: table_in %s refused (%s): starting with an empty table",
               table_in_.c_str(), why.c_str());
  }
  markers_ = std::make_unique<MarkerFeed>(controller_name_, npe_ != nullptr,
                                          settings.table.max_size, path_length_);
  paths_ = std::make_unique<PathFeed>(settings, rate_hz_, path_rate_hz_);
  diagnostics_ =
      std::make_unique<DiagnosticsFeed>(health_, rate_hz_, ros::this_node::getName().substr(1));
  loop_ = RateLoop<>(rate_hz_);
  wrench_msg_.header.frame_id = body_frame_;
  status_msg_.header.frame_id = world_frame_;
  status_msg_.controller = controller_name_;
  // The estimate's force is in the world frame, its torque in the body frame (model.h): the
  // message carries the world frame's name; its torque is NOT a world-frame torque.
  disturbance_msg_.header.frame_id = world_frame_;

  wrench_pub_ = nh_.advertise<geometry_msgs::WrenchStamped>("command/wrench", 10);
  status_pub_ = nh_.advertise<ControllerStatus>("npe/status", 50);
  marker_pub_ = nh_.advertise<visualization_msgs::MarkerArray>("npe/markers", 2);
  disturbance_pub_ = nh_.advertise<geometry_msgs::WrenchStamped>("npe/disturbance", 50);
  diagnostics_pub_ = nh_.advertise<diagnostic_msgs::DiagnosticArray>("/diagnostics", 10);
  predicted_pub_ = nh_.advertise<nav_msgs::Path>("npe/predicted_path", 2);
  reference_pub_ = nh_.advertise<nav_msgs::Path>("npe/reference_path", 2);
  // The prototypes carry the frames and the controller's name: both copies of each message
  // are preallocated. The message still pending at stop() is published only before shutdown.
  const auto publisher = [](const ros::Publisher& pub) {
    return [pub](const auto& msg) {
      if (ros::ok()) pub.publish(msg);
    };
  };
  status_rt_ =
      std::make_unique<RealtimePublisher<ControllerStatus>>(publisher(status_pub_), status_msg_);
  disturbance_rt_ = std::make_unique<RealtimePublisher<geometry_msgs::WrenchStamped>>(
      publisher(disturbance_pub_), disturbance_msg_);
  const auto hints = ros::TransportHints().tcpNoDelay();
  subs_.push_back(nh_.subscribe("odometry", 5, &NpeControllerNode::onOdometry, this, hints));
  subs_.push_back(nh_.subscribe("reference", 5, &NpeControllerNode::onReference, this, hints));
  subs_.push_back(nh_.subscribe("setpoint", 5, &NpeControllerNode::onSetpoint, this, hints));
  using Srv = boost::function<bool(std_srvs::Trigger::Request&, std_srvs::Trigger::Response&)>;
  const auto service = [this](const char* name, Request request) {
    services_.push_back(nh_.advertiseService(
        name, Srv([this, request](std_srvs::Trigger::Request&, std_srvs::Trigger::Response& res) {
          return callQueryThread(request, res);
        })));
  };
  service("npe/save_table", kSave);
  service("npe/clear_table", kClear);
  service("npe/reset_observer", kResetObserver);
  marker_timer_ = nh_.createWallTimer(ros::WallDuration(1.0 / marker_rate_hz_),
                                      &NpeControllerNode::onMarkerTimer, this);
  log_timer_ = nh_.createWallTimer(ros::WallDuration(0.5), &NpeControllerNode::onLogTimer, this);
  ROS_INFO(
      "npe_controller: controller %s, config %s, N = %d, dt = %.3f s, %.0f Hz, odometry_timeout "
      "%.3f s, odometry twist in the %s frame (%s), table_out '%s', disturbance observer %s",
      controller_name_.c_str(), config_path_.c_str(), supervisor_->horizon(),
      supervisor_->stepSeconds(), rate_hz_, supervision_.odometry_timeout_s,
      toString(odometry_convention_.twist_frame),
      odometry_convention_.twist_frame == TwistFrame::kChild ? body_frame_.c_str()
                                                             : world_frame_.c_str(),
      table_out_.c_str(), supervisor_->observer().enabled() ? "on" : "off");
  return true;
}

void NpeControllerNode::start() {
  t0_ = SteadyClock::now();
  running_.store(true);
  // The publisher threads one priority level below the query thread.
  const int publisher_priority = realtime_priority_ > 1 ? realtime_priority_ - 1 : 0;
  std::string refused = status_rt_->start(publisher_priority);
  disturbance_rt_->start(publisher_priority);
  if (!refused.empty())
    ROS_WARN("npe_controller: SCHED_FIFO priority %d for the publisher threads refused (%s)",
             publisher_priority, refused.c_str());
  query_thread_ = std::thread(&NpeControllerNode::queryLoop, this);
  // After t0_ is set: the reports read it. Once a second, as diag_* thresholds count.
  diagnostics_timer_ =
      nh_.createWallTimer(ros::WallDuration(1.0), &NpeControllerNode::onDiagnosticsTimer, this);
  path_timer_ = nh_.createWallTimer(ros::WallDuration(1.0 / path_rate_hz_),
                                    &NpeControllerNode::onPathTimer, this);
}

void NpeControllerNode::stop() {
  if (stopped_) return;
  stopped_ = true;
  running_.store(false);
  if (query_thread_.joinable()) query_thread_.join();
  if (status_rt_) {  // init() succeeded
    status_rt_->stop();
    disturbance_rt_->stop();
    logPublishing();
  }
  if (npe_) npe_->stop();
  if (!npe_ || table_out_.empty()) return;
  std::string why;
  if (npe_->saveTable(table_out_, &why))
    ROS_INFO("npe_controller: saved %d table elements to %s", npe_->table().size(),
             table_out_.c_str());
  else
    ROS_ERROR("npe_controller: could not save the table to %s: %s", table_out_.c_str(),
              why.c_str());
}

// ---------------------------------------------------------------------------------------
// Callbacks: the InputGate checks and hands over; refusals are logged here.

void NpeControllerNode::onOdometry(const nav_msgs::Odometry::ConstPtr& msg) {
  const double now_s = ros::Time::now().toSec();
  const OdometryCheck check = inputs_->offerOdometry(*msg, now_s, SteadyClock::now());
  if (check != OdometryCheck::kOk)
    ROS_WARN_THROTTLE(1.0,
                      "npe_controller: refused odometry: %s (frame '%s', child_frame_id '%s', "
                      "stamp %.3f s, now %.3f s, odometry_timeout %.3f s)",
                      toString(check), msg->header.frame_id.c_str(), msg->child_frame_id.c_str(),
                      msg->header.stamp.toSec(), now_s, supervision_.odometry_timeout_s);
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

void NpeControllerNode::logRefused(ReferenceCheck check, double jump_m, const char* what,
                                   const std::string& frame_id) {
  char detail[96] = "";
  if (check == ReferenceCheck::kJump)
    std::snprintf(detail, sizeof(detail), " (%.3f m > %.3f m)", jump_m, max_reference_jump_m_);
  ROS_WARN_THROTTLE(1.0,
                    "npe_controller: refused %s: %s%s (frame '%s'); holding the last valid "
                    "reference",
                    what, toString(check), detail, frame_id.c_str());
}

bool NpeControllerNode::callQueryThread(Request request, std_srvs::Trigger::Response& res) {
  bool ok = false;
  if (request == kSave && table_out_.empty())
    res.message = "parameter table_out is empty: nowhere to save";
  else if (!npe_ && request != kResetObserver)  // every controller has the observer
    res.message = "controller " + controller_name_ + " has no table";
  else if (!requests_.call(request, std::chrono::seconds(10), running_, ok, res.message))
    res.message = "the query thread did not answer within 10 s";
  res.success = ok;
  return true;
}

// ---------------------------------------------------------------------------------------
// Query thread.

void NpeControllerNode::queryLoop() {
  const std::string refused = setThisThreadFifoPriority(realtime_priority_);
  if (!refused.empty())
    ROS_WARN("npe_controller: SCHED_FIFO priority %d refused (%s): normal scheduling",
             realtime_priority_, refused.c_str());
  loop_.run([this] { return running_.load(std::memory_order_relaxed) && ros::ok(); },
            [this](SteadyClock::time_point woke) {
              tick(woke);
              serveRequest();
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
  mode_.store(static_cast<int>(r.mode), std::memory_order_relaxed);
  odometry_age_s_.store(r.odometry_age_s, std::memory_order_relaxed);

  // The command at once; the others filled in place under a try-lock (a busy lock skips
  // this tick's message, counted).
  const ros::Time stamp = ros::Time::now();
  wrench_msg_.header.stamp = stamp;
  wrenchFromInput(r.u, wrench_msg_.wrench);
  wrench_pub_.publish(wrench_msg_);
  status_rt_->tryPublish([&](ControllerStatus& m) {
    m.header.stamp = stamp;
    fillStatus(*supervisor_, r, odometry, reference, inputs_->refused(), loop_.stats(),
               elapsedMs(now), m);
  });
  // The whole wrench the observer explains (force world frame, torque BODY frame).
  disturbance_rt_->tryPublish([&](geometry_msgs::WrenchStamped& m) {
    m.header.stamp = stamp;
    disturbanceWrench(r.explained, m.wrench);
  });
}

void NpeControllerNode::logPublishing() const {
  char text[2][160];
  const auto line = [](char* out, std::size_t size, const char* topic, const auto& pub) {
    const PublishDelayStats d = pub.delayStats();
    std::snprintf(out, size,
                  "%s %llu published, delay mean %.0f us max %.0f us, %llu skipped, %llu replaced",
                  topic, static_cast<unsigned long long>(d.count), d.mean_us, d.max_us,
                  static_cast<unsigned long long>(pub.skipped()),
                  static_cast<unsigned long long>(pub.replaced()));
  };
  line(text[0], sizeof(text[0]), "npe/status", *status_rt_);
  line(text[1], sizeof(text[1]), "npe/disturbance", *disturbance_rt_);
  ROS_INFO("npe_controller: fill-to-publish: %s; %s", text[0], text[1]);
}

void NpeControllerNode::serveRequest() {
  const int request = requests_.pending();
  // A background save answers the request that started it once it has finished; a
  // request withdrawn meanwhile (the caller gave up) leaves the result unread until now.
  char saved[256];
  bool saved_ok = false;
  const bool save_finished = save_running_ && npe_->takeSaveResult(saved_ok, saved, sizeof(saved));
  if (save_finished) save_running_ = false;
  if (request == kNone) return;
  std::string why;
  bool ok = true;
  if (request == kSave) {
    if (save_finished) {
      requests_.answer(saved_ok, saved);
    } else if (!save_running_) {
      // The snapshot is taken here; the file is written on the saver thread.
      save_running_ = npe_->requestSave(table_out_.c_str());
      if (!save_running_) requests_.answer(false, "a save or a free of elements is still running");
    }
    return;
  } else if (request == kClear) {
    const int n = npe_->table().size();
    npe_->clearTable();
    why = "cleared " + std::to_string(n) + " elements";
    markers_->markTableChanged();
  } else if (request == kResetObserver) {
    supervisor_->observer().reset();  // zero estimate; the next tick's update initialises it
    why = supervisor_->observer().enabled()
              ? "disturbance estimate reset to zero"
              : "disturbance estimate reset (the observer is disabled)";
  }
  requests_.answer(ok, why);
}

// ---------------------------------------------------------------------------------------
// Non-real-time side: markers, logs and diagnostics.

void NpeControllerNode::onMarkerTimer(const ros::WallTimerEvent&) {
  markers_->collect();
  if (marker_pub_.getNumSubscribers() == 0) return;
  inputs_->referenceInEffect(reference_markers_);
  markers_->build(world_frame_, ros::Time::now(), reference_markers_, marker_msg_);
  marker_pub_.publish(marker_msg_);
}

void NpeControllerNode::onLogTimer(const ros::WallTimerEvent&) {
  // The publishers' fill-to-publish delays and drops: 10 s after the start, then every 30 s.
  if (++log_ticks_ % 60 == 20) logPublishing();
  const std::uint64_t dropped = status_rt_->skipped() + status_rt_->replaced() +
                                disturbance_rt_->skipped() + disturbance_rt_->replaced();
  if (dropped > dropped_logged_) {
    ROS_WARN_THROTTLE(5.0,
                      "npe_controller: %llu npe/status or npe/disturbance messages not "
                      "published so far (publisher thread busy or late)",
                      static_cast<unsigned long long>(dropped));
    dropped_logged_ = dropped;
  }
  const auto mode = static_cast<ControlMode>(mode_.load());
  const double age = odometry_age_s_.load();
  if (mode == ControlMode::kNoOdometry) {
    ROS_WARN_THROTTLE(5.0, "npe_controller: no valid odometry yet: commanding zero thrust");
  } else if (mode == ControlMode::kStaleHover) {
    ROS_WARN_THROTTLE(1.0,
                      "npe_controller: odometry stale or invalid (last valid %.3f s ago, timeout "
                      "%.3f s): holding hover thrust with zero moments",
                      age, supervision_.odometry_timeout_s);
  } else if (mode == ControlMode::kStaleZero) {
    ROS_WARN_THROTTLE(1.0,
                      "npe_controller: odometry stale or invalid for %.1f s (> hover_hold_time "
                      "%.1f s): commanding zero thrust",
                      age, supervision_.hover_hold_time_s);
  }
}

void NpeControllerNode::onDiagnosticsTimer(const ros::WallTimerEvent&) {
  diagnostics_->report(secondsSince(t0_, SteadyClock::now()), inputs_->refused(), ros::Time::now(),
                       diagnostics_msg_);
  diagnostics_pub_.publish(diagnostics_msg_);
}

void NpeControllerNode::onPathTimer(const ros::WallTimerEvent&) {
  if (!paths_->build(world_frame_, ros::Time::now(), predicted_msg_, reference_msg_)) return;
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
