/// @file supervisor.h
/// One control tick around the controller, the same in npe_controller's 200 Hz thread and
/// in npe_eval: is the odometry fresh enough to fly on (the mode), which reference is in
/// effect (the newest valid one, else a hold of the first valid pose), its samples
/// r1..rN, the disturbance estimate (the one observer, in front of every controller), then
/// the controller's command or the safe command, and the counters the status reports.
/// ROS-free; the node's callbacks check each message and leave the result here.
#pragma once

#include "npe_control/core/controller.h"
#include "npe_control/core/disturbance_observer.h"
#include "npe_control/core/reference.h"
#include "npe_control/core/settings.h"

#include <Eigen/Core>

#include <array>
#include <cstdint>
#include <memory>

namespace npe {

/// Why the command is what it is (the values of ControllerStatus::mode).
enum class ControlMode : std::uint8_t {
  kControl = 0,     ///< the controller ran on valid odometry
  kNoOdometry = 1,  ///< no valid odometry yet: zero thrust
  kStaleHover = 2,  ///< odometry stale or refused, valid within hover_hold_time: hover thrust
  kStaleZero = 3,   ///< stale or refused for longer than hover_hold_time: zero thrust
};

/// When the odometry is too old to fly on (the node parameters of the same names,
/// doc/interfaces.md "npe_controller").
struct SupervisorSettings {
  double odometry_timeout_s = 0.1;  ///< [s] > 0: valid odometry older than this is stale
  /// [s] >= 0: how long after the last valid odometry hover thrust (zero moments) is held
  /// before the thrust is cut.
  double hover_hold_time_s = 2.0;
  /// The controller gets the state predicted from the odometry's measurement time to the
  /// tick (the model, the commands sent since, the disturbance estimate), not the state as
  /// measured: every estimator's output is late by its transport delay.
  bool compensate_odometry_delay = true;
};

/// The odometry as the tick finds it: the newest message the node's callbacks checked.
struct OdometryInput {
  Vector12 x = Vector12::Zero();  ///< the last VALID state
  double received_s = 0.0;        ///< [s] when that state arrived, on the tick's clock
  /// [s] >= 0: how old that state already was when it arrived (arrival minus its stamp):
  /// it was measured at received_s - delay_s.
  double delay_s = 0.0;
  bool have_good = false;     ///< some valid message has arrived
  bool last_was_bad = false;  ///< the newest message was refused
  double stamp_s = 0.0;       ///< [s] header stamp of the message x came from (0: none given)
};

/// Age of the odometry without any valid message [s] (older than any setting).
constexpr double kNoOdometryAge = 1e9;

/// The mode at time now_s [s]: kNoOdometry before any valid message; kControl while the
/// newest message was valid and its state is at most odometry_timeout_s old (since its
/// measurement: now_s - received_s + delay_s); otherwise
/// (refused newest message, or older) kStaleHover up to hover_hold_time_s after the last
/// valid state, kStaleZero after. *age_s (optional) gets the state's age [s]
/// (kNoOdometryAge without one).
ControlMode decideMode(const OdometryInput& odometry, double now_s,
                       const SupervisorSettings& settings, double* age_s = nullptr);

/// What one Supervisor::tick() did.
struct TickResult {
  ControlMode mode = ControlMode::kNoOdometry;
  double odometry_age_s = kNoOdometryAge;  ///< [s] since the state's measurement
  /// [s] how far the controller's state was predicted beyond the measured one (0: none).
  double predicted_s = 0.0;
  Vector4 u = Vector4::Zero();  ///< the command to send [F tau_x tau_y tau_z]
  Vector6 d = Vector6::Zero();  ///< the disturbance estimate given to the controller
  /// The observer's thrust effectiveness s_hat: u's thrust is the controller's divided by it.
  double thrust_effectiveness = 1.0;
  /// The whole wrench the observer explains beyond the model at this tick: d with the
  /// effectiveness's share of the thrust sent, (s_hat - 1) F R e3, added to the force
  /// (world [N]; torque body [N m]). What a user reads as "the disturbance".
  Vector6 explained = Vector6::Zero();
  ControlReport control;  ///< the controller's report; in a safe mode nothing ran (id -1)
};

/// Counters since construction.
struct SupervisorCounters {
  long ticks = 0;
  long safe_ticks = 0;          ///< ticks with the safe command (mode != kControl)
  long table_ticks = 0;         ///< ticks served by a table element (id >= 1)
  long intermediate_ticks = 0;  ///< ticks served by NPE's intermediate controller (id 0)
  long jobs_posted = 0;         ///< worker jobs started
};

/// The worker's jobs as the status reports them (zeros for the baselines).
struct JobRecord {
  bool running = false;         ///< a job is in progress (as of the last controller step)
  double nlp_ms = 0.0;          ///< the last finished job's NLP time [ms]
  double local_qp_ms = 0.0;     ///< its local QP time [ms] (of the last job with an element)
  double add_element_ms = 0.0;  ///< its law + insert time [ms] (likewise)
  double job_ms = 0.0;          ///< [ms] from posting the last finished job to its delivery
};

/// Thread rules: construct on any thread (allocates, may throw); tick() and everything
/// else on the control thread only. tick() is real-time safe when the controller's step()
/// is (npe, lmpc, pd): no allocation, lock or exception.
class Supervisor {
 public:
  /// @param controller the controller (owned), e.g. makeController()
  /// @param settings its settings: the observer's, the horizon N, the step dt, hover thrust
  /// @param supervision odometry timeout and hover hold
  /// @throws std::invalid_argument on a null controller or bad supervision settings, and
  ///         what the observer throws on bad settings. Setup time only.
  Supervisor(std::unique_ptr<Controller> controller, const NpeSettings& settings,
             const SupervisorSettings& supervision);

  /// One tick.
  /// @param t_s [s] the tick's monotonic clock: odometry age, observer, controller time
  /// @param reference_time_s [s] the reference's clock (ROS time in the node: reference
  ///        stamps are ROS times; t_s in npe_eval)
  /// @param odometry the newest odometry
  /// @param reference the reference in effect, nullptr while none was received: then the
  ///        first valid pose is held (zero velocity)
  /// The controller runs only in kControl, on references sampled at reference_time_s +
  /// k dt and the observer's estimate, updated first with each new measurement (at its
  /// measurement time, with the command that acted since the previous one; not in the
  /// safe modes: the state is old), and on the state predicted to t_s
  /// (compensate_odometry_delay; the measured state if off or not older than t_s). A safe tick
  /// commands hover thrust with zero moments (kStaleHover) or nothing (kNoOdometry, kStaleZero).
  /// Every controller plans with the model's thrust; the command sent asks for that thrust
  /// divided by the observer's thrust effectiveness (so the vehicle achieves it), at most the
  /// thrust bound bounds.thrust_max_weight m g. The hover thrust is divided likewise.
  const TickResult& tick(double t_s, double reference_time_s, const OdometryInput& odometry,
                         const ReferenceSource* reference);

  /// The command sent in this tick, when it is not the one this tick computed: a replay of
  /// a recorded flight, whose states answer the recorded commands. The observer and the
  /// prediction over the odometry's age use it from now on (as sent: after the division by
  /// the thrust effectiveness).
  void setHeldCommand(const Vector4& u) {
    result_.u = u;
    if (sent_count_ > 0) sent_[(sent_head_ + kSentCapacity - 1) % kSentCapacity].u = u;
  }

  Controller& controller() { return *controller_; }
  const Controller& controller() const { return *controller_; }
  DisturbanceObserver& observer() { return observer_; }
  const DisturbanceObserver& observer() const { return observer_; }
  /// r1..rN of the last tick (12 N).
  const Eigen::VectorXd& references() const { return refs_; }
  const SupervisorCounters& counters() const { return counters_; }
  const JobRecord& jobs() const { return jobs_; }
  int horizon() const { return horizon_; }
  double stepSeconds() const { return dt_s_; }  ///< [s] the references' spacing dt

 private:
  std::unique_ptr<Controller> controller_;
  SupervisorSettings supervision_;
  DisturbanceObserver observer_;
  QuadrotorModel model_;  // the prediction over the odometry's age
  int horizon_;
  double dt_s_;
  Vector4 u_hover_;
  double thrust_max_n_;  // [N] the sent thrust's bound
  Eigen::VectorXd refs_;
  Vector12 x_ = Vector12::Zero();  // the predicted state of this tick
  ReferenceSamples hold_;          // the first valid pose (count 0 until there is one)
  double job_posted_s_ = 0.0;
  TickResult result_;  // this tick's, and the command sent in the previous one
  // The commands sent, newest last (a ring; 64 ticks = 0.32 s at 200 Hz, longer than any
  // odometry age the controller flies on).
  struct Sent {
    double t_s;
    Vector4 u;
  };
  static constexpr int kSentCapacity = 64;
  std::array<Sent, kSentCapacity> sent_{};
  int sent_count_ = 0, sent_head_ = 0;   // head: the next slot to write
  double measured_s_ = -kNoOdometryAge;  // measurement time of the last observer update
  Vector4 commandAt(double t_s) const;   // the command in effect at t_s (zero before any)
  void explain(const Vector12& x);       // result_.explained at the attitude of x
  Vector12 predict(const Vector12& x, double from_s, double to_s, const Vector6& d) const;
  SupervisorCounters counters_;
  JobRecord jobs_;
};

}  // namespace npe
