#include "npe_control/node/replay.h"

#include "npe_control/ControllerStatus.h"
#include "npe_control/core/controller.h"
#include "npe_control/node/inputs.h"

#include <geometry_msgs/WrenchStamped.h>
#include <rosbag/bag.h>
#include <rosbag/view.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <stdexcept>

namespace npe {
namespace {

using SteadyClock = std::chrono::steady_clock;

// The tick's state as npe/status carries it: only odometry that converts to exactly this
// (same message, same conversion) is the one the tick flew on.
constexpr double kSameState = 1e-9;

// How far after a tick the recorder may have received a message the tick used [s].
constexpr double kLateReceipt = 0.05;
// The same, for a message found by its stamp (unique) [s].
constexpr double kStampWindow = 1.0;
// Stamps through npe/status's ros::Time and a double of seconds since 1970 [s].
constexpr double kSameStamp = 1e-6;

// When the bag has neither status nor commands, ticks at the node's default rate [Hz].
constexpr double kDefaultRateHz = 200.0;

// Without recorded job latencies [ticks].
constexpr int kDefaultLatencyTicks = 2;

SteadyClock::time_point steadyAt(double s) {
  return SteadyClock::time_point(
      std::chrono::duration_cast<SteadyClock::duration>(std::chrono::duration<double>(s)));
}

int median(std::vector<int> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// How far r1 of a candidate reference is from the recorded r1 (position [m] + yaw [rad]).
double referenceError(const ReferenceSamples& candidate, double t_s, double dt_s,
                      const RecordedTick& k) {
  const ReferencePoint r1 = candidate.sample(t_s + dt_s);
  return (r1.position_m - k.reference).norm() + std::fabs(wrapAngle(r1.yaw_rad - k.reference_yaw));
}

// One past the last reference message (from `next`) the recorded tick k had received: the
// candidate (none more, or up to a message received by tick_start + kLateReceipt) whose r1
// is closest to the recorded r1 (none more: the reference in effect, or before any the held
// pose `hold`, if known); among equally close ones, the one nearest to receipt order
// (`by_time`). *matched: some message, or the reference in effect, gives the recorded r1.
std::size_t matchReference(const RecordedFlight& flight, std::size_t next, std::size_t by_time,
                           double tick_start, const RecordedTick& k, double dt_s,
                           const std::string& world_frame, InputGate& gate,
                           const ReferencePoint* hold, bool* matched) {
  // [m + rad] r1 this close is the one the tick flew on: the tick's clock is known only to
  // its time so far, so on a moving reference the same message is off by speed x that.
  constexpr double kFound = 1e-3;
  constexpr double kTie = 1e-9;  // candidates this close to the best are equally good
  ReferenceSamples candidate;
  gate.referenceInEffect(candidate);
  std::vector<std::pair<std::size_t, double>> errors;  // (feed_to, error)
  if (candidate.count > 0) {
    errors.emplace_back(next, referenceError(candidate, tick_start, dt_s, k));
  } else if (hold) {  // no reference yet: the held pose
    errors.emplace_back(next, (hold->position_m - k.reference).norm() +
                                  std::fabs(wrapAngle(hold->yaw_rad - k.reference_yaw)));
  }
  for (std::size_t j = next;
       j < flight.references.size() && flight.references[j].received_s <= tick_start + kLateReceipt;
       ++j) {
    const RecordedFlight::Reference& r = flight.references[j];
    const ReferenceCheck check =
        r.is_setpoint ? referenceFromPose(r.setpoint, r.received_s, world_frame, candidate)
                      : referenceFromTrajectory(r.trajectory, r.received_s, world_frame, candidate);
    if (check == ReferenceCheck::kOk)
      errors.emplace_back(j + 1, referenceError(candidate, tick_start, dt_s, k));
  }
  double best = 1e300;
  for (const auto& e : errors) best = std::min(best, e.second);
  *matched = best <= kFound;
  if (!*matched) return by_time;
  std::size_t choice = by_time;
  long distance = -1;
  for (const auto& e : errors) {
    if (e.second > best + kTie) continue;
    const long from_time = std::labs(static_cast<long>(e.first) - static_cast<long>(by_time));
    if (distance < 0 || from_time < distance) choice = e.first, distance = from_time;
  }
  return choice;
}

// The odometry as the recorded tick judged it: its age decides the mode, and the node's
// receipt times are not in the bag (the recorder's may be earlier or later; a node starved
// of CPU gets its messages late). With a status, the age is moved just enough for
// decideMode() to find the recorded mode: fresh when it flew, stale when it held hover
// thrust (the newest message taken as refused), older than hover_hold_time when it cut the
// thrust.
OdometryInput recordedMode(OdometryInput in, const RecordedTick& k, double t_s,
                           const SupervisorSettings& supervision) {
  if (!k.has_status || !in.have_good) return in;
  switch (static_cast<ControlMode>(k.mode)) {
    case ControlMode::kControl:
      in.last_was_bad = false;
      in.received_s = std::max(in.received_s, t_s - supervision.odometry_timeout_s + in.delay_s);
      break;
    case ControlMode::kStaleHover:
      in.last_was_bad = true;
      in.received_s = std::max(in.received_s, t_s - supervision.hover_hold_time_s + in.delay_s);
      break;
    case ControlMode::kStaleZero:
      in.last_was_bad = true;
      in.received_s =
          std::min(in.received_s, t_s - supervision.hover_hold_time_s - 1e-3 + in.delay_s);
      break;
    case ControlMode::kNoOdometry:
      break;
  }
  return in;
}

}  // namespace

RecordedFlight readFlight(const std::string& path, const ReplayTopics& topics) {
  RecordedFlight f;
  std::map<std::int64_t, Vector4> commands;  // command/wrench by header stamp [ns]
  std::vector<RecordedTick> status_ticks;
  try {
    rosbag::Bag bag(path, rosbag::bagmode::Read);
    rosbag::View view(bag, rosbag::TopicQuery({topics.odometry, topics.reference, topics.setpoint,
                                               topics.command, topics.status}));
    for (const rosbag::MessageInstance& m : view) {
      const double t = m.getTime().toSec();
      const std::string& topic = m.getTopic();
      if (topic == topics.odometry) {
        if (auto o = m.instantiate<nav_msgs::Odometry>()) f.odometry.push_back({t, *o});
      } else if (topic == topics.reference) {
        if (auto r = m.instantiate<trajectory_msgs::MultiDOFJointTrajectory>())
          f.references.push_back({t, false, *r, geometry_msgs::PoseStamped()});
      } else if (topic == topics.setpoint) {
        if (auto p = m.instantiate<geometry_msgs::PoseStamped>())
          f.references.push_back({t, true, trajectory_msgs::MultiDOFJointTrajectory(), *p});
      } else if (topic == topics.command) {
        if (auto w = m.instantiate<geometry_msgs::WrenchStamped>()) {
          Vector4 u;
          if (inputFromWrench(w->wrench, u)) commands[w->header.stamp.toNSec()] = u;
        }
      } else if (topic == topics.status) {
        const auto s = m.instantiate<npe_control::ControllerStatus>();
        if (!s) {
          ++f.status_ignored;
          continue;
        }
        RecordedTick k;
        k.stamp_s = s->header.stamp.toSec();
        k.elapsed_ms = s->control_step_ms;
        k.late_ms = s->wakeup_late_ms;
        k.has_status = true;
        k.has_command = true;
        for (int i = 0; i < 4; ++i) k.u(i) = s->command[i];
        k.id = s->active_id;
        k.mode = s->mode;
        for (int i = 0; i < 3; ++i) {
          k.position(i) = s->position[i];
          k.velocity(i) = s->velocity[i];
          k.attitude(i) = s->attitude[i];
        }
        k.job_posted = s->job_posted;
        k.nlp_running = s->nlp_running;
        k.element_added = s->element_added;
        for (int i = 0; i < 3; ++i) {
          k.d(i) = s->disturbance_force[i];
          k.d(3 + i) = s->disturbance_torque[i];
        }
        for (int i = 0; i < 3; ++i) k.reference(i) = s->reference_position[i];
        k.reference_yaw = s->reference_yaw;
        k.odometry_stamp_s = s->odometry_stamp.toSec();
        k.reference_stamp_s = s->reference_stamp.toSec();
        k.odometry_age_ms = s->odometry_age_ms;
        k.number = static_cast<long>(s->ticks);
        k.safe_ticks = static_cast<long>(s->safe_ticks);
        status_ticks.push_back(k);
        if (f.controller.empty()) f.controller = s->controller;
      }
    }
  } catch (const rosbag::BagException& e) {
    throw std::runtime_error(path + ": " + e.what());
  }
  if (f.odometry.empty()) throw std::runtime_error(path + ": no " + topics.odometry + " messages");

  const auto by_stamp = [](const RecordedTick& a, const RecordedTick& b) {
    return a.stamp_s < b.stamp_s;
  };
  if (!status_ticks.empty()) {
    f.tick_source = "npe/status";
    f.ticks = std::move(status_ticks);
    std::stable_sort(f.ticks.begin(), f.ticks.end(), by_stamp);
    const RecordedTick& first = f.ticks.front();
    const long flown_before = first.number - first.safe_ticks -
                              (first.mode == static_cast<int>(ControlMode::kControl) ? 1 : 0);
    f.starts_mid_flight = flown_before > 0;
    // Job latencies: from the tick that posted a job to the one that took its result (an
    // element arrived, or nlp_running fell), which may post the next job at once; counted
    // in controlled ticks, the only ones that step the scheduler (and take a result).
    long posted = -1, controlled = 0, posted_controlled = 0;
    bool running = false;
    for (std::size_t k = 0; k < f.ticks.size(); ++k) {
      const RecordedTick& t = f.ticks[k];
      if (t.mode == static_cast<int>(ControlMode::kControl)) ++controlled;
      if (posted >= 0 && (t.element_added || (running && !t.nlp_running))) {
        f.job_posted_at.push_back(posted);
        f.job_latency_ticks.push_back(static_cast<int>(controlled - 1 - posted_controlled));
        posted = -1;
      }
      if (t.job_posted) {
        posted = static_cast<long>(k);
        posted_controlled = controlled - 1;
      }
      running = t.nlp_running;
    }
  } else if (!commands.empty()) {
    f.tick_source = "command/wrench";
    for (const auto& c : commands) {
      RecordedTick k;
      k.stamp_s = ros::Time().fromNSec(c.first).toSec();  // as a stamp's toSec()
      k.has_command = true;
      k.u = c.second;
      f.ticks.push_back(k);
    }
  } else {
    f.tick_source = "200 Hz";
    const double t0 = f.odometry.front().received_s, t1 = f.odometry.back().received_s;
    const long n = static_cast<long>(std::floor((t1 - t0) * kDefaultRateHz)) + 1;
    for (long i = 0; i < n; ++i) {
      RecordedTick k;
      k.stamp_s = t0 + i / kDefaultRateHz;
      f.ticks.push_back(k);
    }
  }
  return f;
}

ReplayResult replayFlight(const RecordedFlight& flight, const NpeSettings& settings,
                          const ReplayOptions& options) {
  ReplayResult out;
  out.controller = options.controller.empty()
                       ? (flight.controller.empty() ? std::string("npe") : flight.controller)
                       : options.controller;
  out.latency_ticks = options.latency_ticks >= 0 ? options.latency_ticks : -1;
  out.median_latency_ticks =
      flight.job_latency_ticks.empty() ? kDefaultLatencyTicks : median(flight.job_latency_ticks);
  if (flight.ticks.empty()) return out;

  // The ticks' starts on ROS time (the reference samples' time); the gate's receipt times
  // count from the first one.
  const auto start_of = [](const RecordedTick& k) { return k.stamp_s - 1e-3 * k.elapsed_ms; };
  const double t_first = start_of(flight.ticks.front());
  // The gate's receipt times on the Supervisor's clock (below): what the node's steady
  // clock said, as far as the bag knows; the odometry's age and its measurement time
  // (receipt less its delay) are then on the clock the ticks run on.
  const SteadyClock::time_point t0 = steadyAt(0.0);
  // The Supervisor's clock, which NPE's back-off after a failed job, its table ages and the
  // observer's steps run on: the node's deadlines, start + m period, and how late each tick
  // woke (the status's wakeup_late_ms). Every use of it is a difference, so the node's own
  // start cancels; the stamps, taken after some of the tick's work, would move a 50 ms
  // back-off across a tick now and then. Without status: the stamps.
  const std::size_t n = flight.ticks.size();
  std::vector<double> clock(n);
  for (std::size_t i = 0; i < n; ++i) clock[i] = start_of(flight.ticks[i]) - t_first;
  if (flight.ticks.front().has_status && n > 1) {
    std::vector<double> steps(n - 1);
    for (std::size_t i = 1; i < n; ++i) steps[i - 1] = clock[i] - clock[i - 1];
    std::nth_element(steps.begin(), steps.begin() + steps.size() / 2, steps.end());
    const double median_step = steps[steps.size() / 2];
    out.rate_hz = median_step > 0.0 ? std::max(1.0, std::round(1.0 / median_step))  // whole Hz
                                    : kDefaultRateHz;
    const double period = 1.0 / out.rate_hz;
    long m = 0;
    const std::vector<double> stamped = clock;
    clock[0] = 1e-3 * flight.ticks[0].late_ms;
    for (std::size_t i = 1; i < n; ++i) {
      // Less the lateness, a start is its deadline and the bit of the tick before the
      // controller: whole periods apart.
      const double deadlines = (stamped[i] - 1e-3 * flight.ticks[i].late_ms) -
                               (stamped[i - 1] - 1e-3 * flight.ticks[i - 1].late_ms);
      m += std::max(1L, std::lround(deadlines / period));
      clock[i] = m * period + 1e-3 * flight.ticks[i].late_ms;
    }
  }
  SchedulerOptions scheduler;
  scheduler.mode = WorkerMode::kDeterministic;
  scheduler.control_dt_s = 1.0 / (out.rate_hz > 0.0 ? out.rate_hz : kDefaultRateHz);
  scheduler.deliver_after_ticks = out.latency_ticks;
  // Recorded latencies: a job posted at the tick where the flight posted one arrives when
  // that one did; the others after the median.
  std::map<long, int> recorded_latency;  // tick index -> latency [ticks]
  for (std::size_t j = 0; j < flight.job_posted_at.size(); ++j)
    recorded_latency[flight.job_posted_at[j]] = flight.job_latency_ticks[j];
  long tick_index = 0;  // of the tick being replayed
  if (out.latency_ticks < 0)
    scheduler.deliver_after_ticks_for_job = [&]() {
      const auto it = recorded_latency.find(tick_index);
      if (it == recorded_latency.end()) {
        ++out.jobs_at_median_latency;
        return out.median_latency_ticks;
      }
      ++out.jobs_at_recorded_latency;
      return it->second;
    };
  Supervisor supervisor(makeController(out.controller, settings, scheduler), settings,
                        options.supervision);
  NpeScheduler* npe = supervisor.controller().scheduler();
  if (npe && !options.table_in.empty()) {
    std::string why;
    if (!npe->loadTable(options.table_in, &why)) throw std::runtime_error(why);
  }
  out.table_size_start = npe ? npe->table().size() : 0;
  InputGate gate(options.convention, options.supervision.odometry_timeout_s,
                 options.max_reference_jump_m);
  const double settings_dt = supervisor.stepSeconds();

  std::size_t next_odometry = 0, next_reference = 0;
  long last_fed = -1;                                 // the odometry message last given to the gate
  double last_stamp_s = -1.0, last_measured_s = 0.0;  // of the previous tick's odometry
  const auto feedOdometry = [&](std::size_t i, double tick_start) {
    const RecordedFlight::Odometry& o = flight.odometry[i];
    const double received = std::min(o.received_s, tick_start);  // before the tick used it
    gate.offerOdometry(o.msg, received, steadyAt(clock[tick_index] - (tick_start - received)));
    last_fed = static_cast<long>(i);
  };
  const auto flownOn = [&](std::size_t i, const RecordedTick& k) {
    Vector12 x;
    if (stateFromOdometry(flight.odometry[i].msg, options.convention.twist_frame, x) !=
        OdometryCheck::kOk)
      return false;
    return (x.segment<3>(kPx) - k.position).cwiseAbs().maxCoeff() <= kSameState &&
           (x.segment<3>(kVx) - k.velocity).cwiseAbs().maxCoeff() <= kSameState &&
           (x.segment<3>(kRoll) - k.attitude).cwiseAbs().maxCoeff() <= kSameState;
  };

  out.ticks.reserve(flight.ticks.size());
  for (; tick_index < static_cast<long>(flight.ticks.size()); ++tick_index) {
    const RecordedTick& k = flight.ticks[tick_index];
    const double tick_start = start_of(k);
    // Odometry: the message the recorded tick flew on, if the status says which; else
    // every message received before the tick.
    bool matched = false;
    const auto odometryStamped = [&](std::size_t i) {
      return std::fabs(flight.odometry[i].msg.header.stamp.toSec() - k.odometry_stamp_s) <=
             kSameStamp;
    };
    // (In a safe tick too: the node held an older state than the bag's newest.)
    if (k.has_status && k.mode != static_cast<int>(ControlMode::kNoOdometry) &&
        k.odometry_stamp_s > 0.0) {
      if (last_fed >= 0 && odometryStamped(static_cast<std::size_t>(last_fed))) {
        matched = true;
      } else {
        for (std::size_t i = next_odometry;
             i < flight.odometry.size() &&
             flight.odometry[i].received_s <= tick_start + kStampWindow;
             ++i) {
          if (!odometryStamped(i)) continue;
          for (; next_odometry <= i; ++next_odometry) feedOdometry(next_odometry, tick_start);
          matched = true;
          break;
        }
      }
    }
    // Stamped but not in the bag (the recorder connected to the odometry's publisher after
    // the node did, or dropped it): a message made of the status's state, with the body
    // rates of the bag's next message (the status has none).
    bool made = false;
    if (!matched && k.has_status && k.mode == static_cast<int>(ControlMode::kControl) &&
        k.odometry_stamp_s > 0.0) {
      Vector12 x = Vector12::Zero();
      x.segment<3>(kPx) = k.position;
      x.segment<3>(kVx) = k.velocity;
      x.segment<3>(kRoll) = k.attitude;
      Vector12 next;
      if (next_odometry < flight.odometry.size() &&
          stateFromOdometry(flight.odometry[next_odometry].msg, options.convention.twist_frame,
                            next) == OdometryCheck::kOk)
        x.segment<3>(kWx) = next.segment<3>(kWx);
      nav_msgs::Odometry msg;
      odometryFromState(x, options.convention.twist_frame, msg);
      msg.header.stamp = ros::Time(k.odometry_stamp_s);
      msg.header.frame_id = options.convention.world_frame;
      msg.child_frame_id = options.convention.body_frame;
      gate.offerOdometry(msg, tick_start, steadyAt(clock[tick_index]));
      made = true;
      ++out.odometry_made;
    }
    if (!matched && !made && k.has_status && k.mode == static_cast<int>(ControlMode::kControl)) {
      if (last_fed >= 0 && flownOn(static_cast<std::size_t>(last_fed), k)) {
        matched = true;
      } else {
        for (std::size_t i = next_odometry;
             i < flight.odometry.size() &&
             flight.odometry[i].received_s <= tick_start + kLateReceipt;
             ++i) {
          if (!flownOn(i, k)) continue;
          for (; next_odometry <= i; ++next_odometry) feedOdometry(next_odometry, tick_start);
          matched = true;
          break;
        }
      }
    }
    // A tick that had no valid odometry yet (its node was not yet connected to the
    // odometry's publisher, or refused it) gets none.
    const bool none_yet = k.has_status && k.mode == static_cast<int>(ControlMode::kNoOdometry);
    if (!matched && !made && !none_yet)
      for (; next_odometry < flight.odometry.size() &&
             flight.odometry[next_odometry].received_s <= tick_start;
           ++next_odometry)
        feedOdometry(next_odometry, tick_start);
    // A tick that flew on odometry the bag does not hold (the recorder connected to its
    // publisher after the node did) and none before it: the first message the bag has, so
    // that the flight starts at the same tick (on the ground, where it matters, the
    // vehicle hardly moves in between).
    if (k.has_status && k.mode == static_cast<int>(ControlMode::kControl) && last_fed < 0 &&
        !made && next_odometry < flight.odometry.size() &&
        flight.odometry[next_odometry].received_s <= tick_start + kStampWindow)
      feedOdometry(next_odometry++, tick_start);
    out.odometry_matched += matched ? 1 : 0;
    // References: in order, up to the one the tick flew on (with the status), else up to
    // the last one received before the tick started.
    std::size_t by_time = next_reference;
    while (by_time < flight.references.size() &&
           flight.references[by_time].received_s <= tick_start)
      ++by_time;
    std::size_t feed_to = by_time;  // one past the last message to give the gate
    bool reference_matched = false;
    if (k.has_status && k.reference_stamp_s > 0.0) {
      ReferenceSamples in_effect;
      gate.referenceInEffect(in_effect);
      if (in_effect.count > 0 && std::fabs(in_effect.stamp_s - k.reference_stamp_s) <= kSameStamp) {
        feed_to = next_reference;  // later ones had not reached the node yet
        reference_matched = true;
      }
      for (std::size_t j = next_reference;
           !reference_matched && j < flight.references.size() &&
           flight.references[j].received_s <= tick_start + kStampWindow;
           ++j) {
        const RecordedFlight::Reference& r = flight.references[j];
        const double stamp =
            (r.is_setpoint ? r.setpoint.header.stamp : r.trajectory.header.stamp).toSec();
        if (std::fabs(stamp - k.reference_stamp_s) > kSameStamp) continue;
        feed_to = j + 1;
        reference_matched = true;
      }
    }
    if (k.has_status && !reference_matched) {
      // Before any reference the tick holds the first valid pose: the previous tick's r1,
      // or at the first valid odometry that odometry's pose.
      ReferencePoint hold;
      const OdometryInput now = gate.odometry(t0);
      const bool have_hold = now.have_good;
      if (supervisor.counters().ticks > 0 && !out.ticks.empty() &&
          out.ticks.back().mode != ControlMode::kNoOdometry) {
        hold.position_m = supervisor.references().segment<3>(kPx);
        hold.yaw_rad = supervisor.references()(kYaw);
      } else if (have_hold) {
        hold.position_m = now.x.segment<3>(kPx);
        hold.yaw_rad = now.x(kYaw);
      }
      feed_to = matchReference(flight, next_reference, by_time, tick_start, k, settings_dt,
                               options.convention.world_frame, gate, have_hold ? &hold : nullptr,
                               &reference_matched);
    }
    for (; next_reference < feed_to; ++next_reference) {
      const RecordedFlight::Reference& r = flight.references[next_reference];
      double jump = 0.0;
      if (r.is_setpoint)
        gate.offerSetpoint(r.setpoint, r.received_s, &jump);
      else
        gate.offerTrajectory(r.trajectory, r.received_s, &jump);
    }
    out.reference_matched += reference_matched ? 1 : 0;

    OdometryInput odometry = gate.odometry(t0);
    // The measurement's age as the node had it (its receipt times are not in the bag): the
    // age decides the mode and is what the state is predicted over, and the measurement
    // time steps the observer. The same message as in the previous tick keeps its time
    // exactly (a new one is a new observer update).
    if (k.has_status && k.odometry_age_ms >= 0.0 && odometry.have_good) {
      if (!(odometry.stamp_s == last_stamp_s && odometry.stamp_s > 0.0))
        last_measured_s = clock[tick_index] - 1e-3 * k.odometry_age_ms;
      last_stamp_s = odometry.stamp_s;
      odometry.received_s = last_measured_s;
      odometry.delay_s = 0.0;
    }
    odometry = recordedMode(odometry, k, clock[tick_index], options.supervision);
    const TickResult& r =
        supervisor.tick(clock[tick_index], tick_start, odometry, gate.reference());
    ReplayedTick t;
    t.t_s = tick_start - t_first;
    t.recorded = k;
    t.mode = r.mode;
    t.id = r.control.controller_id;
    t.u = r.u;
    t.query_ms = r.control.query_ms;
    t.intermediate_ms = r.control.intermediate_ms;
    t.control_step_ms = r.control.control_step_ms;
    t.job_posted = r.control.job_posted;
    t.element_added = r.control.element_added;
    t.table_size = npe ? npe->table().size() : 0;
    t.odometry_matched = matched;
    t.reference_matched = reference_matched;
    t.position = odometry.x.segment<3>(kPx);
    t.reference = supervisor.references().segment<3>(kPx);
    t.d = r.d;
    // The recorded states answer the recorded commands, not these: the observer is given
    // those, or it would split the same force between command and estimate differently
    // (an open-loop replay cannot tell them apart) and keep the split.
    if (k.has_command && options.observe_recorded_commands) supervisor.setHeldCommand(k.u);
    t.d = r.d;
    out.ticks.push_back(t);
  }
  if (npe) {
    out.table_size_end = npe->table().size();
    out.elements_added = npe->counters().elements_added;
    out.nlp_solves = npe->counters().nlp_solves;
  }
  return out;
}

ReplayComparison compareReplay(const ReplayResult& result) {
  ReplayComparison c;
  Vector4 sum2 = Vector4::Zero(), rec2 = Vector4::Zero(), same2 = Vector4::Zero(),
          other2 = Vector4::Zero();
  long same = 0, other = 0, with_status = 0;
  for (const ReplayedTick& t : result.ticks) {
    if (!t.recorded.has_command) continue;
    ++c.ticks;
    const Vector4 e = t.u - t.recorded.u;
    sum2 += e.cwiseAbs2();
    rec2 += t.recorded.u.cwiseAbs2();
    c.max_difference = c.max_difference.cwiseMax(e.cwiseAbs());
    if (e.cwiseAbs().maxCoeff() <= 1e-9) ++c.identical;
    if (!t.recorded.has_status) continue;
    ++with_status;
    if (t.id == t.recorded.id) {
      ++same;
      same2 += e.cwiseAbs2();
    } else {
      ++other;
      other2 += e.cwiseAbs2();
    }
  }
  if (c.ticks == 0) return c;
  c.rms_difference = (sum2 / c.ticks).cwiseSqrt();
  c.rms_recorded = (rec2 / c.ticks).cwiseSqrt();
  if (with_status > 0) c.same_id = same;

  if (same > 0) c.rms_same_id = (same2 / same).cwiseSqrt();
  if (other > 0) c.rms_other_id = (other2 / other).cwiseSqrt();
  return c;
}

}  // namespace npe
