// npe_controller: the ROS wrapper of the Controller (npe, lmpc, pd, nmpc; controller.h).
//
// Threads:
//  - query thread (this file's queryLoop): a RateLoop, 200 Hz on absolute steady-clock
//    deadlines, reads the newest odometry and reference from RealtimeBuffers without
//    waiting, runs one Supervisor tick (mode, reference samples, observer, Controller),
//    publishes command/wrench, npe/status and npe/disturbance, carries out save/clear/
//    reset-observer requests between ticks. Owns the scheduler (hence the table) and the
//    observer.
//  - the scheduler's worker thread (NpeScheduler, threaded mode): NLP + local QP.
//  - ROS spinner threads: callbacks copy messages into the buffers; the marker and log
//    timers read what the query thread hands them through lock-free or try-lock buffers.
#include "npe_control/ControllerStatus.h"
#include "npe_control/core/controller.h"
#include "npe_control/core/rate_loop.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/supervisor.h"
#include "npe_control/node/conversions.h"
#include "npe_control/node/params.h"
#include "npe_control/node/realtime_buffer.h"

#include <geometry_msgs/PoseStamped.h>
#include <geometry_msgs/WrenchStamped.h>
#include <nav_msgs/Odometry.h>
#include <ros/package.h>
#include <ros/ros.h>
#include <std_srvs/Trigger.h>
#include <trajectory_msgs/MultiDOFJointTrajectory.h>
#include <visualization_msgs/MarkerArray.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstring>
#include <limits>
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

/// The latest odometry as the callbacks leave it for the query thread.
struct OdometrySample {
  Vector12 x = Vector12::Zero();  ///< last GOOD state
  SteadyClock::time_point good_received{};
  bool have_good = false;     ///< some good message arrived
  bool last_was_bad = false;  ///< the newest message was refused
};

/// One point of the flown path (query thread -> marker timer).
struct PathSample {
  Eigen::Vector3d p;
  int id;
};

/// Table elements' nominal positions (query thread -> marker timer), preallocated.
struct TableSnapshot {
  std::vector<Eigen::Vector3d> positions;
  std::vector<std::uint32_t> ids;
  int size = 0;
};

/// Colour of a controller id: 0 (intermediate) red, -1 (baseline) white, elements by a
/// golden-ratio walk over the hues green..magenta so that neighbouring ids differ.
std_msgs::ColorRGBA colourOf(int id) {
  std_msgs::ColorRGBA c;
  c.a = 1.0f;
  if (id == 0) {
    c.r = 1.0f, c.g = 0.1f, c.b = 0.1f;
    return c;
  }
  if (id < 0) {
    c.r = c.g = c.b = 0.9f;
    return c;
  }
  const double h = 0.2 + 0.7 * std::fmod(0.618033988749895 * id, 1.0);  // hue in [0.2, 0.9)
  const double s = 0.9, v = 1.0;
  const int i = static_cast<int>(h * 6.0);
  const double f = h * 6.0 - i, p = v * (1 - s), q = v * (1 - f * s), t = v * (1 - (1 - f) * s);
  double r = 0, g = 0, b = 0;
  switch (i % 6) {
    case 0:
      r = v, g = t, b = p;
      break;
    case 1:
      r = q, g = v, b = p;
      break;
    case 2:
      r = p, g = v, b = t;
      break;
    case 3:
      r = p, g = q, b = v;
      break;
    case 4:
      r = t, g = p, b = v;
      break;
    default:
      r = v, g = p, b = q;
      break;
  }
  c.r = static_cast<float>(r), c.g = static_cast<float>(g), c.b = static_cast<float>(b);
  return c;
}

// Requests from the service callbacks to the query thread.
enum Request : int { kNone = 0, kSave = 1, kClear = 2, kResetObserver = 3 };

class NpeControllerNode {
 public:
  NpeControllerNode(ros::NodeHandle& nh, ros::NodeHandle& pnh) : nh_(nh), pnh_(pnh) {}
  ~NpeControllerNode() { stop(); }

  /// Reads parameters, builds the controller, loads the table. false + ROS_FATAL on error.
  bool init();
  /// Starts the query thread.
  void start();
  /// Stops the query thread and the worker, saves table_out. Idempotent.
  void stop();

 private:
  void onOdometry(const nav_msgs::Odometry::ConstPtr& msg);
  void onReference(const trajectory_msgs::MultiDOFJointTrajectory::ConstPtr& msg);
  void onSetpoint(const geometry_msgs::PoseStamped::ConstPtr& msg);
  /// Jump check of candidate_ and hand-over to the query thread (reference_cb_mutex_ held).
  void offerReference(ReferenceCheck check, double now_s, const char* what,
                      const std::string& frame_id);
  bool onSave(std_srvs::Trigger::Request& req, std_srvs::Trigger::Response& res);
  bool onClear(std_srvs::Trigger::Request& req, std_srvs::Trigger::Response& res);
  bool onResetObserver(std_srvs::Trigger::Request& req, std_srvs::Trigger::Response& res);
  bool callQueryThread(Request request, std_srvs::Trigger::Response& res);
  void onMarkerTimer(const ros::WallTimerEvent&);
  void onLogTimer(const ros::WallTimerEvent&);

  void queryLoop();
  void tick(SteadyClock::time_point now);
  void serveRequest();
  void snapshotTable();
  void saveAtShutdown();

  ros::NodeHandle nh_, pnh_;
  // Parameters.
  std::string controller_name_ = "npe", config_path_, table_in_, table_out_;
  std::string world_frame_ = "world", body_frame_ = "base_link", twist_frame_name_ = "child";
  OdometryConvention odometry_convention_;  // frames and twist frame of accepted odometry
  double odometry_timeout_s_ = 0.1, hover_hold_time_s_ = 2.0, rate_hz_ = 200.0;
  double marker_rate_hz_ = 5.0, max_reference_jump_m_ = 5.0;
  int path_length_ = 5000, path_decimation_ = 4, realtime_priority_ = 0;

  // The controller behind the observer, the reference sampling and the mode (the query
  // thread's after start()).
  NpeSettings settings_;
  std::unique_ptr<Supervisor> supervisor_;
  NpeScheduler* scheduler_ = nullptr;  // the controller's table, if it has one

  // Callback -> query thread.
  std::unique_ptr<RealtimeBuffer<OdometrySample>> odometry_;
  OdometrySample odometry_cb_;  // callback-side copy (one callback thread at a time)
  double last_odometry_stamp_s_ = -std::numeric_limits<double>::infinity();
  std::mutex odometry_cb_mutex_;  // guards odometry_cb_, last_odometry_stamp_s_
  std::unique_ptr<RealtimeBuffer<ReferenceSamples>> reference_;
  ReferenceSamples reference_cb_;  // the last accepted reference (callback side, markers)
  ReferenceSamples candidate_;     // callback-side scratch
  std::mutex reference_cb_mutex_;  // guards reference_cb_, candidate_; taken before odometry's
  // Refused messages by reason (the totals in npe/status are their sums).
  std::array<std::atomic<long>, static_cast<std::size_t>(OdometryCheck::kCount)>
      odometry_refused_{};
  std::array<std::atomic<long>, static_cast<std::size_t>(ReferenceCheck::kCount)>
      reference_refused_{};

  // Query thread state (touched by the query thread only after start()).
  std::thread query_thread_;
  std::atomic<bool> running_{false};
  bool stopped_ = false;
  SteadyClock::time_point t0_;
  int last_table_size_ = -1;
  bool table_dirty_ = true;
  geometry_msgs::WrenchStamped wrench_msg_;
  geometry_msgs::WrenchStamped disturbance_msg_;  // force world frame, torque body frame
  ControllerStatus status_msg_;
  ros::Publisher wrench_pub_, status_pub_, marker_pub_, disturbance_pub_;

  // Query thread -> non-real-time side.
  SpscRing<PathSample, 4096> path_ring_;
  std::unique_ptr<RealtimeToNonRtBuffer<TableSnapshot>> table_out_buf_;
  TableSnapshot table_rt_;  // query-thread scratch, preallocated
  std::atomic<int> mode_{ControllerStatus::MODE_NO_ODOMETRY};
  std::atomic<double> odometry_age_s_{0.0};
  RateLoop<> loop_{200.0};  // at rate_hz_ after init(); its timing goes into npe/status
  std::atomic<int> last_id_{0};
  std::atomic<int> table_size_{0};

  // Services.
  std::mutex service_mutex_;  // one request at a time
  std::atomic<int> request_{kNone};
  std::atomic<bool> reply_ok_{false};
  char reply_text_[256] = {0};

  // Markers (non-real-time side).
  std::vector<PathSample> path_;
  TableSnapshot table_nrt_;
  visualization_msgs::MarkerArray markers_;

  std::vector<ros::Subscriber> subs_;
  std::vector<ros::ServiceServer> services_;
  ros::WallTimer marker_timer_, log_timer_;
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
  params.read("odometry_timeout", odometry_timeout_s_, Range::above(0.0), "s");
  params.read("hover_hold_time", hover_hold_time_s_, Range::atLeast(0.0), "s");
  params.read("max_reference_jump", max_reference_jump_m_, Range::above(0.0), "m");
  params.read("marker_rate", marker_rate_hz_, Range::aboveUpTo(0.0, 100.0), "Hz");
  params.read("path_length", path_length_, Range::closed(2, 1000000));
  params.read("world_frame", world_frame_);
  params.read("body_frame", body_frame_);
  params.read("odometry_twist_frame", twist_frame_name_, {"child", "world"});
  params.read("realtime_priority", realtime_priority_, Range::closed(0, 99));
  if (!params.ok()) {
    ROS_FATAL("%s", params.error().c_str());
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
  try {
    settings_ = loadSettings(config_path_);
    SchedulerOptions options;
    options.mode = WorkerMode::kThreaded;
    options.control_dt_s = 1.0 / rate_hz_;
    SupervisorSettings supervision;
    supervision.odometry_timeout_s = odometry_timeout_s_;
    supervision.hover_hold_time_s = hover_hold_time_s_;
    supervisor_ = std::make_unique<Supervisor>(makeController(controller_name_, settings_, options),
                                               settings_, supervision);
    scheduler_ = supervisor_->controller().scheduler();
    if (controller_name_ == "nmpc")
      ROS_WARN(
          "npe_controller: controller nmpc solves the NLP inside the query thread: it cannot "
          "keep %.0f Hz (deadline misses are counted in npe/status)",
          rate_hz_);
  } catch (const std::exception& e) {
    ROS_FATAL("npe_controller: %s", e.what());
    return false;
  }
  if (scheduler_ && !table_in_.empty()) {
    std::string why;
    if (scheduler_->loadTable(table_in_, &why)) {
      ROS_INFO("npe_controller: loaded %d table elements from %s", scheduler_->table().size(),
               table_in_.c_str());
    } else {
      ROS_WARN("npe_controller: table_in %s refused (%s): starting with an empty table",
               table_in_.c_str(), why.c_str());
    }
  }

  loop_ = RateLoop<>(rate_hz_);
  // Preallocate everything the query thread touches.
  odometry_ = std::make_unique<RealtimeBuffer<OdometrySample>>();
  reference_ = std::make_unique<RealtimeBuffer<ReferenceSamples>>();
  TableSnapshot empty;
  const std::size_t cap = static_cast<std::size_t>(settings_.table.max_size);
  empty.positions.reserve(cap);
  empty.ids.reserve(cap);
  table_rt_ = empty;
  table_rt_.positions.reserve(cap);
  table_rt_.ids.reserve(cap);
  table_out_buf_ = std::make_unique<RealtimeToNonRtBuffer<TableSnapshot>>(empty);
  table_nrt_.positions.reserve(cap);
  table_nrt_.ids.reserve(cap);
  path_.reserve(static_cast<std::size_t>(path_length_));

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
  const auto hints = ros::TransportHints().tcpNoDelay();
  subs_.push_back(nh_.subscribe("odometry", 5, &NpeControllerNode::onOdometry, this, hints));
  subs_.push_back(nh_.subscribe("reference", 5, &NpeControllerNode::onReference, this, hints));
  subs_.push_back(nh_.subscribe("setpoint", 5, &NpeControllerNode::onSetpoint, this, hints));
  services_.push_back(nh_.advertiseService("npe/save_table", &NpeControllerNode::onSave, this));
  services_.push_back(nh_.advertiseService("npe/clear_table", &NpeControllerNode::onClear, this));
  services_.push_back(
      nh_.advertiseService("npe/reset_observer", &NpeControllerNode::onResetObserver, this));
  marker_timer_ = nh_.createWallTimer(ros::WallDuration(1.0 / marker_rate_hz_),
                                      &NpeControllerNode::onMarkerTimer, this);
  log_timer_ = nh_.createWallTimer(ros::WallDuration(0.5), &NpeControllerNode::onLogTimer, this);
  ROS_INFO(
      "npe_controller: controller %s, config %s, N = %d, dt = %.3f s, %.0f Hz, odometry_timeout "
      "%.3f s, odometry twist in the %s frame (%s), table_out '%s', disturbance observer %s",
      controller_name_.c_str(), config_path_.c_str(), supervisor_->horizon(),
      supervisor_->stepSeconds(), rate_hz_, odometry_timeout_s_,
      toString(odometry_convention_.twist_frame),
      odometry_convention_.twist_frame == TwistFrame::kChild ? body_frame_.c_str()
                                                             : world_frame_.c_str(),
      table_out_.c_str(), supervisor_->observer().enabled() ? "on" : "off");
  return true;
}

void NpeControllerNode::start() {
  t0_ = SteadyClock::now();
  running_.store(true);
  query_thread_ = std::thread(&NpeControllerNode::queryLoop, this);
}

void NpeControllerNode::stop() {
  if (stopped_) return;
  stopped_ = true;
  running_.store(false);
  if (query_thread_.joinable()) query_thread_.join();
  if (scheduler_) scheduler_->stop();
  saveAtShutdown();
}

void NpeControllerNode::saveAtShutdown() {
  if (!scheduler_ || table_out_.empty()) return;
  std::string why;
  if (scheduler_->saveTable(table_out_, &why)) {
    ROS_INFO("npe_controller: saved %d table elements to %s", scheduler_->table().size(),
             table_out_.c_str());
  } else {
    ROS_ERROR("npe_controller: could not save the table to %s: %s", table_out_.c_str(),
              why.c_str());
  }
}

// ---------------------------------------------------------------------------------------
// Callbacks: convert, copy into a buffer, return.

void NpeControllerNode::onOdometry(const nav_msgs::Odometry::ConstPtr& msg) {
  const double now_s = ros::Time::now().toSec();
  std::lock_guard<std::mutex> lock(odometry_cb_mutex_);
  Vector12 x;
  const OdometryCheck check = checkOdometry(*msg, odometry_convention_, now_s, odometry_timeout_s_,
                                            &last_odometry_stamp_s_, x);
  if (check != OdometryCheck::kOk) {
    ++odometry_refused_[static_cast<std::size_t>(check)];
    ROS_WARN_THROTTLE(1.0,
                      "npe_controller: refused odometry: %s (frame '%s', child_frame_id '%s', "
                      "stamp %.3f s, now %.3f s, odometry_timeout %.3f s)",
                      toString(check), msg->header.frame_id.c_str(), msg->child_frame_id.c_str(),
                      msg->header.stamp.toSec(), now_s, odometry_timeout_s_);
    odometry_cb_.last_was_bad = true;
  } else {
    odometry_cb_.x = x;
    odometry_cb_.good_received = SteadyClock::now();
    odometry_cb_.have_good = true;
    odometry_cb_.last_was_bad = false;
  }
  odometry_->write(odometry_cb_);
}

void NpeControllerNode::onReference(const trajectory_msgs::MultiDOFJointTrajectory::ConstPtr& msg) {
  const double now_s = ros::Time::now().toSec();
  std::lock_guard<std::mutex> lock(reference_cb_mutex_);
  offerReference(referenceFromTrajectory(*msg, now_s, world_frame_, candidate_), now_s, "reference",
                 msg->header.frame_id);
}

void NpeControllerNode::onSetpoint(const geometry_msgs::PoseStamped::ConstPtr& msg) {
  const double now_s = ros::Time::now().toSec();
  std::lock_guard<std::mutex> lock(reference_cb_mutex_);
  offerReference(referenceFromPose(*msg, now_s, world_frame_, candidate_), now_s, "setpoint",
                 msg->header.frame_id);
}

void NpeControllerNode::offerReference(ReferenceCheck check, double now_s, const char* what,
                                       const std::string& frame_id) {
  double jump_m = 0.0;
  if (check == ReferenceCheck::kOk) {
    // Jumps are measured from what the reference in effect asks for now; before the first
    // reference that is where the vehicle is (the query thread holds that pose).
    Eigen::Vector3d current = candidate_.sample(now_s).position_m;
    if (reference_cb_.count > 0) {
      current = reference_cb_.sample(now_s).position_m;
    } else {
      std::lock_guard<std::mutex> lock(odometry_cb_mutex_);
      if (odometry_cb_.have_good) current = odometry_cb_.x.segment<3>(kPx);
    }
    check = checkReferenceJumps(candidate_, now_s, current, max_reference_jump_m_, &jump_m);
  }
  if (check != ReferenceCheck::kOk) {
    ++reference_refused_[static_cast<std::size_t>(check)];
    char detail[96] = "";
    if (check == ReferenceCheck::kJump)
      std::snprintf(detail, sizeof(detail), " (%.3f m > %.3f m)", jump_m, max_reference_jump_m_);
    ROS_WARN_THROTTLE(1.0,
                      "npe_controller: refused %s: %s%s (frame '%s'); holding the last valid "
                      "reference",
                      what, toString(check), detail, frame_id.c_str());
    return;
  }
  reference_cb_ = candidate_;
  reference_->write(reference_cb_);
}

bool NpeControllerNode::callQueryThread(Request request, std_srvs::Trigger::Response& res) {
  std::lock_guard<std::mutex> lock(service_mutex_);
  if (!scheduler_ && request != kResetObserver) {  // every controller has the observer
    res.success = false;
    res.message = "controller " + controller_name_ + " has no table";
    return true;
  }
  request_.store(request, std::memory_order_release);
  // The query thread answers between two ticks; poll (never make it wait on us).
  const auto give_up = SteadyClock::now() + std::chrono::seconds(10);
  while (request_.load(std::memory_order_acquire) != kNone) {
    if (SteadyClock::now() > give_up || !running_.load()) {
      int expected = request;
      if (request_.compare_exchange_strong(expected, kNone)) {
        res.success = false;
        res.message = "the query thread did not answer within 10 s";
        return true;
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  res.success = reply_ok_.load(std::memory_order_acquire);
  res.message = reply_text_;
  return true;
}

bool NpeControllerNode::onSave(std_srvs::Trigger::Request&, std_srvs::Trigger::Response& res) {
  if (table_out_.empty()) {
    res.success = false;
    res.message = "parameter table_out is empty: nowhere to save";
    return true;
  }
  return callQueryThread(kSave, res);
}

bool NpeControllerNode::onClear(std_srvs::Trigger::Request&, std_srvs::Trigger::Response& res) {
  return callQueryThread(kClear, res);
}

bool NpeControllerNode::onResetObserver(std_srvs::Trigger::Request&,
                                        std_srvs::Trigger::Response& res) {
  return callQueryThread(kResetObserver, res);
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

void NpeControllerNode::serveRequest() {
  const int request = request_.load(std::memory_order_acquire);
  if (request == kNone) return;
  std::string why;
  bool ok = true;
  if (request == kSave) {
    ok = scheduler_->saveTable(table_out_, &why);
    if (ok)
      why = "saved " + std::to_string(scheduler_->table().size()) + " elements to " + table_out_;
  } else if (request == kClear) {
    const int n = scheduler_->table().size();
    scheduler_->clearTable();
    why = "cleared " + std::to_string(n) + " elements";
    table_dirty_ = true;
  } else if (request == kResetObserver) {
    supervisor_->observer().reset();  // zero estimate; the next tick's update initialises it
    why = supervisor_->observer().enabled()
              ? "disturbance estimate reset to zero"
              : "disturbance estimate reset (the observer is disabled)";
  }
  std::snprintf(reply_text_, sizeof(reply_text_), "%s", why.c_str());
  reply_ok_.store(ok, std::memory_order_release);
  int expected = request;
  request_.compare_exchange_strong(expected, kNone, std::memory_order_acq_rel);
}

void NpeControllerNode::snapshotTable() {
  const auto& elements = scheduler_->table().elements();
  table_rt_.positions.clear();
  table_rt_.ids.clear();
  for (const auto& e : elements) {
    if (table_rt_.positions.size() == table_rt_.positions.capacity()) break;
    table_rt_.positions.push_back(e->x0.segment<3>(kPx));
    table_rt_.ids.push_back(e->id);
  }
  table_rt_.size = static_cast<int>(elements.size());
  if (table_out_buf_->tryWriteFromRT(table_rt_)) table_dirty_ = false;
}

void NpeControllerNode::tick(SteadyClock::time_point now) {
  const auto start = now;
  const double t_ros = ros::Time::now().toSec();
  const double t_s = secondsSince(t0_, now);
  const OdometrySample& odo = odometry_->readFromRT();
  const ReferenceSamples& received = reference_->readFromRT();

  OdometryInput input;
  input.x = odo.x;
  input.received_s = secondsSince(t0_, odo.good_received);
  input.have_good = odo.have_good;
  input.last_was_bad = odo.last_was_bad;
  const TickResult& r =
      supervisor_->tick(t_s, t_ros, input, received.count > 0 ? &received : nullptr);
  const std::uint8_t mode = static_cast<std::uint8_t>(r.mode);
  const Vector4& u = r.u;
  const Vector6& d = r.d;
  const ControlReport& res = r.control;
  const int id = res.controller_id;
  mode_.store(mode, std::memory_order_relaxed);
  odometry_age_s_.store(r.odometry_age_s, std::memory_order_relaxed);

  if (scheduler_) {  // the table's nominal points for the markers
    const int size = scheduler_->table().size();
    if (size != last_table_size_ || res.element_added) table_dirty_ = true;
    last_table_size_ = size;
    table_size_.store(size, std::memory_order_relaxed);
    if (table_dirty_) snapshotTable();
  }
  last_id_.store(id, std::memory_order_relaxed);

  // Publish.
  const ros::Time stamp = ros::Time::now();
  wrench_msg_.header.stamp = stamp;
  wrenchFromInput(u, wrench_msg_.wrench);
  wrench_pub_.publish(wrench_msg_);

  auto& s = status_msg_;
  s.header.stamp = stamp;
  s.active_id = id;
  s.table_size = static_cast<std::uint32_t>(table_size_.load(std::memory_order_relaxed));
  const SupervisorCounters& n = supervisor_->counters();
  const JobRecord& jobs = supervisor_->jobs();
  s.nlp_running = jobs.running;
  s.query_ms = res.query_ms;
  s.intermediate_ms = res.intermediate_ms;
  s.nlp_ms = jobs.nlp_ms;
  s.local_qp_ms = jobs.local_qp_ms;
  s.add_element_ms = jobs.add_element_ms;
  s.deadline_misses = static_cast<std::uint64_t>(loop_.stats().misses);
  s.mode = mode;
  s.ticks = n.ticks;
  s.table_ticks = n.table_ticks;
  s.intermediate_ticks = n.intermediate_ticks;
  s.safe_ticks = n.safe_ticks;
  s.jobs_posted = n.jobs_posted;
  // The status's nlp_failures counts every job that made no element: NLP or build failures.
  const SchedulerCounters* c = scheduler_ ? &scheduler_->counters() : nullptr;
  s.elements_added = c ? c->elements_added : 0;
  s.nlp_failures = c ? c->nlp_failures + c->build_failures : 0;
  const auto odometry = [this](OdometryCheck c) {
    return static_cast<std::uint64_t>(odometry_refused_[static_cast<std::size_t>(c)].load());
  };
  const auto reference = [this](ReferenceCheck c) {
    return static_cast<std::uint64_t>(reference_refused_[static_cast<std::size_t>(c)].load());
  };
  s.bad_odometry = 0;
  for (const auto& n : odometry_refused_) s.bad_odometry += static_cast<std::uint64_t>(n.load());
  s.bad_reference = 0;
  for (const auto& n : reference_refused_) s.bad_reference += static_cast<std::uint64_t>(n.load());
  s.odometry_non_finite = odometry(OdometryCheck::kNonFinite);
  s.odometry_bad_quaternion = odometry(OdometryCheck::kBadQuaternion);
  s.odometry_wrong_frame = odometry(OdometryCheck::kWrongFrame);
  s.odometry_wrong_child_frame = odometry(OdometryCheck::kWrongChildFrame);
  s.odometry_stale = odometry(OdometryCheck::kStale);
  s.odometry_future_stamp = odometry(OdometryCheck::kFutureStamp);
  s.odometry_time_backwards = odometry(OdometryCheck::kTimeBackwards);
  s.reference_empty = reference(ReferenceCheck::kEmpty);
  s.reference_non_finite = reference(ReferenceCheck::kNonFinite);
  s.reference_out_of_range = reference(ReferenceCheck::kOutOfRange);
  s.reference_time_not_increasing = reference(ReferenceCheck::kTimesNotIncreasing);
  s.reference_wrong_frame = reference(ReferenceCheck::kWrongFrame);
  s.reference_jump = reference(ReferenceCheck::kJump);
  s.worst_tick_ms = loop_.stats().worst_tick_ms;
  s.last_tick_ms = loop_.stats().last_tick_ms;
  s.wakeup_late_ms = loop_.stats().wakeup_late_ms;
  s.worst_wakeup_late_ms = loop_.stats().worst_wakeup_late_ms;
  s.job_posted = res.job_posted;
  s.element_added = res.element_added;
  s.fallback = res.fallback;
  s.job_ms = jobs.job_ms;
  for (int i = 0; i < 3; ++i) {
    s.disturbance_force[i] = d(i);
    s.disturbance_torque[i] = d(3 + i);
  }
  s.observer_rejections = supervisor_->observer().rejectionsTotal();
  s.refinements = c ? static_cast<std::uint64_t>(c->refinements) : 0;
  for (int i = 0; i < 3; ++i) {
    s.position[i] = odo.x(kPx + i);
    s.velocity[i] = odo.x(kVx + i);
    s.attitude[i] = odo.x(kRoll + i);
    s.reference_position[i] = supervisor_->references()(kPx + i);
  }
  s.reference_yaw = supervisor_->references()(kYaw);
  for (int i = 0; i < 4; ++i) s.command[i] = u(i);
  // The controller's own step; a safe tick, in which none ran, reports the tick's time.
  s.control_step_ms =
      mode == ControllerStatus::MODE_CONTROL
          ? res.control_step_ms
          : std::chrono::duration<double, std::milli>(SteadyClock::now() - start).count();
  status_pub_.publish(s);

  // The estimate this tick's controller used, at the status rate: force world frame [N],
  // torque BODY frame [N m] (frame_id is the world frame's name; see the README).
  disturbance_msg_.header.stamp = stamp;
  disturbance_msg_.wrench.force.x = d(0);
  disturbance_msg_.wrench.force.y = d(1);
  disturbance_msg_.wrench.force.z = d(2);
  disturbance_msg_.wrench.torque.x = d(3);
  disturbance_msg_.wrench.torque.y = d(4);
  disturbance_msg_.wrench.torque.z = d(5);
  disturbance_pub_.publish(disturbance_msg_);

  if (odo.have_good && n.ticks % path_decimation_ == 0)
    path_ring_.push(
        PathSample{odo.x.segment<3>(kPx), mode == ControllerStatus::MODE_CONTROL ? id : -2});
}

// ---------------------------------------------------------------------------------------
// Non-real-time side: markers and logs.

// Header, namespace, type and identity pose of one of the node's markers (action ADD).
void startMarker(visualization_msgs::Marker& m, const std::string& frame, const ros::Time& stamp,
                 const char* ns, int type) {
  m.header.frame_id = frame;
  m.header.stamp = stamp;
  m.ns = ns;
  m.id = 0;
  m.type = type;
  m.action = visualization_msgs::Marker::ADD;
  m.pose.orientation.w = 1.0;
}

void NpeControllerNode::onMarkerTimer(const ros::WallTimerEvent&) {
  PathSample p;
  while (path_ring_.pop(p)) {
    if (static_cast<int>(path_.size()) >= path_length_) path_.erase(path_.begin());
    path_.push_back(p);
  }
  table_out_buf_->readIfNew(table_nrt_);
  if (marker_pub_.getNumSubscribers() == 0) return;

  const ros::Time stamp = ros::Time::now();
  markers_.markers.resize(4);
  auto& path = markers_.markers[0];
  startMarker(path, world_frame_, stamp, "path", visualization_msgs::Marker::LINE_LIST);
  path.scale.x = 0.02;
  path.points.clear();
  path.colors.clear();
  for (std::size_t i = 1; i < path_.size(); ++i) {
    geometry_msgs::Point a, b;
    a.x = path_[i - 1].p.x(), a.y = path_[i - 1].p.y(), a.z = path_[i - 1].p.z();
    b.x = path_[i].p.x(), b.y = path_[i].p.y(), b.z = path_[i].p.z();
    std_msgs::ColorRGBA c = path_[i].id == -2 ? std_msgs::ColorRGBA() : colourOf(path_[i].id);
    if (path_[i].id == -2) c.r = c.g = c.b = 0.4f, c.a = 1.0f;  // safe command: grey
    path.points.push_back(a);
    path.points.push_back(b);
    path.colors.push_back(c);
    path.colors.push_back(c);
  }
  if (path.points.empty()) path.action = visualization_msgs::Marker::DELETE;

  auto& table = markers_.markers[1];
  startMarker(table, world_frame_, stamp, "table", visualization_msgs::Marker::SPHERE_LIST);
  table.scale.x = table.scale.y = table.scale.z = 0.06;
  table.points.clear();
  table.colors.clear();
  for (std::size_t i = 0; i < table_nrt_.positions.size(); ++i) {
    geometry_msgs::Point q;
    q.x = table_nrt_.positions[i].x(), q.y = table_nrt_.positions[i].y();
    q.z = table_nrt_.positions[i].z();
    table.points.push_back(q);
    std_msgs::ColorRGBA c = colourOf(static_cast<int>(table_nrt_.ids[i]));
    c.a = 0.8f;
    table.colors.push_back(c);
  }
  if (table.points.empty()) table.action = visualization_msgs::Marker::DELETE;

  auto& text = markers_.markers[2];
  startMarker(text, world_frame_, stamp, "label", visualization_msgs::Marker::TEXT_VIEW_FACING);
  if (!path_.empty()) {
    text.pose.position.x = path_.back().p.x();
    text.pose.position.y = path_.back().p.y();
    text.pose.position.z = path_.back().p.z() + 0.35;
  }
  text.scale.z = 0.09;
  text.color = colourOf(last_id_.load());
  const int id = last_id_.load();
  const int mode = mode_.load();
  char label[128];
  if (mode != ControllerStatus::MODE_CONTROL)
    std::snprintf(label, sizeof(label), "%s: SAFE (mode %d)", controller_name_.c_str(), mode);
  else if (scheduler_)
    std::snprintf(label, sizeof(label), "npe: %s %d | table %d",
                  id == 0 ? "intermediate" : "element", id, table_size_.load());
  else
    std::snprintf(label, sizeof(label), "%s", controller_name_.c_str());
  text.text = label;

  // The reference as received (r1..rN), green.
  auto& reference = markers_.markers[3];
  startMarker(reference, world_frame_, stamp, "reference", visualization_msgs::Marker::SPHERE_LIST);
  reference.scale.x = reference.scale.y = reference.scale.z = 0.04;
  reference.color.g = 0.9f, reference.color.r = 0.2f, reference.color.b = 0.2f;
  reference.color.a = 0.9f;
  reference.points.clear();
  {
    std::lock_guard<std::mutex> lock(reference_cb_mutex_);
    for (int k = 0; k < reference_cb_.count; ++k) {
      geometry_msgs::Point q;
      q.x = reference_cb_.position_m[k].x(), q.y = reference_cb_.position_m[k].y();
      q.z = reference_cb_.position_m[k].z();
      reference.points.push_back(q);
    }
  }
  if (reference.points.empty()) reference.action = visualization_msgs::Marker::DELETE;
  marker_pub_.publish(markers_);
}

void NpeControllerNode::onLogTimer(const ros::WallTimerEvent&) {
  const int mode = mode_.load();
  const double age = odometry_age_s_.load();
  if (mode == ControllerStatus::MODE_NO_ODOMETRY) {
    ROS_WARN_THROTTLE(5.0, "npe_controller: no valid odometry yet: commanding zero thrust");
  } else if (mode == ControllerStatus::MODE_STALE_HOVER) {
    ROS_WARN_THROTTLE(1.0,
                      "npe_controller: odometry stale or invalid (last valid %.3f s ago, timeout "
                      "%.3f s): holding hover thrust with zero moments",
                      age, odometry_timeout_s_);
  } else if (mode == ControllerStatus::MODE_STALE_ZERO) {
    ROS_WARN_THROTTLE(1.0,
                      "npe_controller: odometry stale or invalid for %.1f s (> hover_hold_time "
                      "%.1f s): commanding zero thrust",
                      age, hover_hold_time_s_);
  }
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
