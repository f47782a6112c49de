/// @file disturbance_observer.h
/// Estimate of the external wrench d = [force (world) ; torque (body)] acting on the
/// vehicle, from the measured state and the applied command: a steady-state (Luenberger)
/// simplification of the Kalman-filter force/torque observer of ethz-asl mav_control_rw
/// (KF_disturbance_observer). The controllers add d to their prediction model.
#pragma once

#include "npe_control/core/model.h"
#include "npe_control/core/settings.h"

#include <Eigen/Core>

#include <array>
#include <cstdint>

namespace npe {

/// Why DisturbanceObserver::update() refused a measurement (kNone: it was used).
enum class ObserverRejection : std::uint8_t {
  kNone = 0,
  kNonFinite,          ///< t, x or u not finite (or the update would not be): nothing changed
  kTimeNotIncreasing,  ///< t <= the previous update's time: nothing changed
  kGap,                ///< t - t_prev > max_gap_s: re-initialised, estimate kept
  kDisabled,           ///< settings.enabled is false (not counted)
};

/// Disturbance observer on the model of the controllers (paper eq. 14 plus d):
///
///     v' = F/m R(xi) e3 - g e3 + f / m             (world frame)
///     w' = J^-1 (tau + tau_d - w x J w)            (body frame)
///
/// Per axis a 2-state observer [v_hat, f_hat] (world) and per body axis [w_hat, tau_hat],
/// with the disturbance modelled as constant. Each update at time t with the measured state
/// x and the command u applied since the previous update (state x_prev, time t_prev):
///
///     dt = t - t_prev,  a = derivative(x_prev, u)  (velocity and rate rows)
///     v_pred = v_hat + dt (a_v + f_hat / m),        e_v = v - v_pred
///     v_hat = v_pred + l1 e_v,                      f_hat += m k e_v
///     w_pred = w_hat + dt (a_w + J^-1 tau_hat),     e_w = w - w_pred
///     w_hat = w_pred + l1 e_w,                      tau_hat += J k e_w
///
/// The gains put both poles of each channel's error dynamics at exp(-omega dt), the exact
/// discrete equivalent of the critically damped continuous design s^2 + 2 omega s + omega^2:
/// l1 = 1 - exp(-2 omega dt), k = (1 - exp(-omega dt))^2 / dt, which are l1 = 2 omega dt and
/// k = omega^2 dt to first order. Unlike those first-order gains (unstable for omega dt >
/// 0.83) they stay stable for every dt, so a late update cannot excite the observer. A step
/// in the disturbance is followed without overshoot, to 2 % in about 5.8 / omega seconds
/// (omega = force_bandwidth_radps, torque_bandwidth_radps).
///
/// Thrust effectiveness s (achieved / commanded thrust: a plant heavier than the model, a
/// weaker motor constant or a sagging battery). A constant force cannot follow that error:
/// it is (s - 1) F R e3, so it changes with every thrust change and turn, and a constant-
/// force estimate lags it (on a heavy vehicle the lag was the largest tracking error left).
/// The prediction above uses s_hat F for the thrust, and after each update a share
/// 1 - exp(-omega_s dt) of the force estimate's vertical (world z) component moves into
/// s_hat, as the thrust along R e3 that would explain it:
///
///     s_hat' = clamp(s_hat + share f_z / (F e3' R e3), range),   f_hat -= (s_hat' - s_hat) F R e3
///
/// which keeps the explained force s_hat F R e3 + f_hat unchanged at this instant. So f_hat
/// settles to a horizontal force (wind, drag) and s_hat to the effectiveness, exactly when
/// the external force is horizontal, at any tilt. A vertical external force cannot be told
/// from an effectiveness (at hover they look the same) and ends in s_hat, as in a
/// hover-thrust estimator; the force explained is the same either way. The Supervisor
/// divides the commanded thrust by s_hat, so every controller's model (effectiveness 1)
/// holds for the plant. Skipped while F < 0.25 m g (on the ground the thrust says little)
/// or tilted by more than 60 degrees.
/// omega_s = thrust_effectiveness_bandwidth_radps (0: s_hat stays 1).
///
/// Limits: each entry of f_hat is clamped to +-force_max_n, of tau_hat to +-torque_max_nm.
/// An axis whose update is clamped also takes its velocity (rate) estimate from the
/// measurement, so the part of the innovation the clamped estimate cannot explain is not
/// stored anywhere (anti-windup): when the disturbance drops back inside the limit, the
/// estimate leaves the limit at the next update.
///
/// Refused updates (return false, lastRejection(), rejections() counts them): non-finite
/// t, x or u, or a non-finite result; t <= t_prev (after a clock that jumped back, call
/// reset()); t - t_prev > max_gap_s, which re-initialises v_hat, w_hat and x_prev from the
/// measurement but keeps the estimate. The first update after construction or reset() only
/// initialises (returns true, estimate unchanged).
///
/// Thread rules: construct on any thread (may throw). update(), reset() and the accessors
/// are real-time safe (no allocation, no exception, no lock) but not thread-safe: one
/// instance per thread (the control thread owns it).
class DisturbanceObserver {
 public:
  /// @param settings observer settings (NpeSettings::observer)
  /// @param model prediction model: mass, inertia, gravity and derivative() (copied)
  /// @throws std::invalid_argument if a bandwidth is outside (0, 50], a limit is not > 0,
  ///         max_gap_s is outside (0, 1], the effectiveness bandwidth outside [0, 5] or its
  ///         range not 0 < min <= 1 <= max <= 2. Setup time only.
  DisturbanceObserver(const ObserverSettings& settings, const QuadrotorModel& model);
  /// The observer of `settings.observer` on the model of settings.vehicle and
  /// settings.model.gravity_mps2.
  explicit DisturbanceObserver(const NpeSettings& settings);

  /// One measurement.
  /// @param t_s measurement time [s], increasing (any clock: only differences are used)
  /// @param x measured state [p v xi w] (world position and velocity, ZYX Euler angles,
  ///        body rates)
  /// @param u command [F tau_x tau_y tau_z] [N, N m] applied since the previous update (as
  ///        sent: the thrust the vehicle was asked for, before the effectiveness)
  /// @return true if the measurement was used (or initialised the observer); false if it
  ///         was refused (lastRejection() says why) or the observer is disabled.
  bool update(double t_s, const Vector12& x, const Vector4& u) noexcept;

  /// Zero estimate and effectiveness 1, history forgotten (the next update initialises).
  /// Counters are kept.
  void reset() noexcept;

  /// d_hat = [force (world) [N] ; torque (body) [N m]]; zero when disabled.
  Vector6 estimate() const noexcept;
  const Eigen::Vector3d& force() const noexcept { return force_; }    ///< [N] world
  const Eigen::Vector3d& torque() const noexcept { return torque_; }  ///< [N m] body
  /// s_hat, achieved / commanded thrust (1 until estimated; 1 when disabled).
  double thrustEffectiveness() const noexcept { return thrust_eff_; }

  bool enabled() const noexcept { return settings_.enabled; }
  /// True once an update has initialised the observer (since construction or reset()).
  bool initialized() const noexcept { return initialized_; }
  /// Reason of the last update() (kNone if it was used).
  ObserverRejection lastRejection() const noexcept { return last_rejection_; }
  /// Updates refused for `reason` since construction (kNone, kDisabled: 0).
  std::uint64_t rejections(ObserverRejection reason) const noexcept;
  /// Sum of rejections() over the reasons.
  std::uint64_t rejectionsTotal() const noexcept;
  const ObserverSettings& settings() const noexcept { return settings_; }

 private:
  bool reject(ObserverRejection reason) noexcept;
  void restartFrom(double t_s, const Vector12& x) noexcept;  // prediction starts at x

  ObserverSettings settings_;
  QuadrotorModel model_;
  Eigen::Matrix3d inertia_inv_;
  Eigen::Vector3d force_ = Eigen::Vector3d::Zero();   // f_hat [N], world
  Eigen::Vector3d torque_ = Eigen::Vector3d::Zero();  // tau_hat [N m], body
  Eigen::Vector3d v_hat_ = Eigen::Vector3d::Zero();   // [m/s] world
  Eigen::Vector3d w_hat_ = Eigen::Vector3d::Zero();   // [rad/s] body
  double thrust_eff_ = 1.0;                           // s_hat
  Vector12 x_prev_ = Vector12::Zero();
  double t_prev_ = 0.0;
  bool initialized_ = false;
  ObserverRejection last_rejection_ = ObserverRejection::kNone;
  // Refusals per ObserverRejection value (kNone and kDisabled stay 0).
  std::array<std::uint64_t, 5> rejected_{};
};

}  // namespace npe
