#include "npe_control/node/status.h"

#include <utility>

namespace npe {

using npe_control::ControllerStatus;

namespace {

// The prototypes of the publishers' messages: both copies of each are preallocated.
ControllerStatus statusPrototype(const std::string& controller, const std::string& world_frame) {
  ControllerStatus s;
  s.header.frame_id = world_frame;
  s.controller = controller;
  return s;
}

geometry_msgs::WrenchStamped disturbancePrototype(const std::string& world_frame) {
  // The estimate's force is in the world frame, its torque in the body frame (model.h): the
  // message carries the world frame's name; its torque is NOT a world-frame torque.
  geometry_msgs::WrenchStamped w;
  w.header.frame_id = world_frame;
  return w;
}

}  // namespace

static_assert(static_cast<int>(ControlMode::kControl) == ControllerStatus::MODE_CONTROL &&
                  static_cast<int>(ControlMode::kNoOdometry) ==
                      ControllerStatus::MODE_NO_ODOMETRY &&
                  static_cast<int>(ControlMode::kStaleHover) ==
                      ControllerStatus::MODE_STALE_HOVER &&
                  static_cast<int>(ControlMode::kStaleZero) == ControllerStatus::MODE_STALE_ZERO,
              "ControllerStatus.msg's modes are ControlMode's values");

void fillStatus(const Supervisor& supervisor, const TickResult& tick, const OdometryInput& odometry,
                const ReferenceSamples* reference, const RefusalCounters& refused,
                const RateLoopStats& loop, double tick_ms, ControllerStatus& s) {
  const Vector12& x = odometry.x;
  const ControlReport& c = tick.control;
  const SupervisorCounters& n = supervisor.counters();
  const JobRecord& jobs = supervisor.jobs();
  const NpeScheduler* npe = supervisor.controller().scheduler();
  s.active_id = c.controller_id;
  s.table_size = npe ? static_cast<std::uint32_t>(npe->table().size()) : 0;
  s.nlp_running = jobs.running;
  s.query_ms = c.query_ms;
  s.intermediate_ms = c.intermediate_ms;
  s.control_step_ms = tick.mode == ControlMode::kControl ? c.control_step_ms : tick_ms;
  s.nlp_ms = jobs.nlp_ms;
  s.local_qp_ms = jobs.local_qp_ms;
  s.add_element_ms = jobs.add_element_ms;
  s.deadline_misses = static_cast<std::uint64_t>(loop.misses);
  s.mode = static_cast<std::uint8_t>(tick.mode);
  s.ticks = n.ticks;
  s.table_ticks = n.table_ticks;
  s.intermediate_ticks = n.intermediate_ticks;
  s.near_ticks = npe ? npe->counters().near_ticks : 0;
  s.local_intermediate_ticks = npe ? npe->counters().local_ticks : 0;
  s.safe_ticks = n.safe_ticks;
  s.jobs_posted = n.jobs_posted;
  s.elements_added = npe ? npe->counters().elements_added : 0;
  // The scheduler's nlp_failures are the NLPs not accepted; the message's field of that name
  // is every job without an element (ControllerStatus.msg), as job_failures.
  s.nlp_rejections = npe ? npe->counters().nlp_failures : 0;
  s.build_failures = npe ? npe->counters().build_failures : 0;
  s.job_failures = s.nlp_rejections + s.build_failures;
  s.nlp_failures = s.job_failures;
  s.refinements = npe ? static_cast<std::uint64_t>(npe->counters().refinements) : 0;
  s.backfills = npe ? static_cast<std::uint64_t>(npe->counters().backfills) : 0;
  s.region_elements = npe ? static_cast<std::uint64_t>(npe->counters().region_elements) : 0;
  s.bad_odometry = refused.odometryTotal();
  s.bad_reference = refused.referenceTotal();
  s.odometry_non_finite = refused.odometry(OdometryCheck::kNonFinite);
  s.odometry_bad_quaternion = refused.odometry(OdometryCheck::kBadQuaternion);
  s.odometry_wrong_frame = refused.odometry(OdometryCheck::kWrongFrame);
  s.odometry_wrong_child_frame = refused.odometry(OdometryCheck::kWrongChildFrame);
  s.odometry_stale = refused.odometry(OdometryCheck::kStale);
  s.odometry_future_stamp = refused.odometry(OdometryCheck::kFutureStamp);
  s.odometry_time_backwards = refused.odometry(OdometryCheck::kTimeBackwards);
  s.reference_empty = refused.reference(ReferenceCheck::kEmpty);
  s.reference_non_finite = refused.reference(ReferenceCheck::kNonFinite);
  s.reference_out_of_range = refused.reference(ReferenceCheck::kOutOfRange);
  s.reference_time_not_increasing = refused.reference(ReferenceCheck::kTimesNotIncreasing);
  s.reference_wrong_frame = refused.reference(ReferenceCheck::kWrongFrame);
  s.reference_jump = refused.reference(ReferenceCheck::kJump);
  s.worst_tick_ms = loop.worst_tick_ms;
  s.last_tick_ms = loop.last_tick_ms;
  s.wakeup_late_ms = loop.wakeup_late_ms;
  s.worst_wakeup_late_ms = loop.worst_wakeup_late_ms;
  s.job_posted = c.job_posted;
  s.element_added = c.element_added;
  s.fallback = c.fallback;
  s.job_ms = jobs.job_ms;
  for (int i = 0; i < 3; ++i) {
    s.disturbance_force[i] = tick.d(i);
    s.disturbance_torque[i] = tick.d(3 + i);
  }
  s.thrust_effectiveness = tick.thrust_effectiveness;
  s.observer_rejections = supervisor.observer().rejectionsTotal();
  const Eigen::VectorXd& refs = supervisor.references();
  for (int i = 0; i < 3; ++i) {
    s.position[i] = x(kPx + i);
    s.velocity[i] = x(kVx + i);
    s.attitude[i] = x(kRoll + i);
    s.reference_position[i] = refs(kPx + i);
  }
  s.reference_yaw = refs(kYaw);
  for (int i = 0; i < 4; ++i) s.command[i] = tick.u(i);
  s.odometry_stamp = ros::Time(odometry.stamp_s);
  s.reference_stamp = ros::Time(reference ? reference->stamp_s : 0.0);
  s.odometry_age_ms = tick.mode == ControlMode::kNoOdometry ? -1.0 : tick.odometry_age_s * 1e3;
}

void disturbanceWrench(const Vector6& d, geometry_msgs::Wrench& w) {
  w.force.x = d(0);
  w.force.y = d(1);
  w.force.z = d(2);
  w.torque.x = d(3);
  w.torque.y = d(4);
  w.torque.z = d(5);
}

StatusPublishers::StatusPublishers(const std::string& controller, const std::string& world_frame,
                                   StatusFn publish_status, DisturbanceFn publish_disturbance)
    : status_(std::move(publish_status), statusPrototype(controller, world_frame)),
      disturbance_(std::move(publish_disturbance), disturbancePrototype(world_frame)) {}

std::string StatusPublishers::start(int fifo_priority) {
  const std::string refused = status_.start(fifo_priority);
  disturbance_.start(fifo_priority);  // refused the same way, if at all
  return refused;
}

void StatusPublishers::stop() {
  status_.stop();
  disturbance_.stop();
}

void StatusPublishers::publish(const ros::Time& stamp, const Supervisor& supervisor,
                               const TickResult& tick, const OdometryInput& odometry,
                               const ReferenceSamples* reference, const RefusalCounters& refused,
                               const RateLoopStats& loop, double tick_ms) {
  status_.tryPublish([&](ControllerStatus& m) {
    m.header.stamp = stamp;
    fillStatus(supervisor, tick, odometry, reference, refused, loop, tick_ms, m);
  });
  // The whole wrench the observer explains (force world frame, torque BODY frame).
  disturbance_.tryPublish([&](geometry_msgs::WrenchStamped& m) {
    m.header.stamp = stamp;
    disturbanceWrench(tick.explained, m.wrench);
  });
}

}  // namespace npe
