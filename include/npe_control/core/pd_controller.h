/// @file pd_controller.h
/// Cascaded PD baseline of the paper's Sect. IV (not used by NPE itself): a position PD
/// gives a desired acceleration, hence a thrust and a desired roll/pitch; an attitude PD
/// gives the moments.
#pragma once

#include "npe_control/core/model.h"
#include "npe_control/core/settings.h"

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace npe {

/// Diagnostics of the last PdController::compute().
struct PdInfo {
  Eigen::Vector3d acceleration =
      Eigen::Vector3d::Zero();  ///< desired a after the tilt limit [m/s^2]
  double roll_des_rad = 0.0;    ///< commanded roll [rad], |.| <= max_tilt_rad
  double pitch_des_rad = 0.0;   ///< commanded pitch [rad], |.| <= max_tilt_rad
  bool tilt_limited = false;    ///< the horizontal acceleration was cut by max_tilt_rad
  bool saturated = false;       ///< some input entry was clamped to its bound
  bool fallback = false;        ///< non-finite input: hover thrust and zero moments returned
};

/// Cascaded PD controller (settings.pd):
///
///     a     = kp_p (p_ref - p) + kd_p (v_ref - v) + g e3            (per-axis gains)
///             - (d_force - D v) / m           (disturbance and the model's drag cancelled)
///     a    -> tilt limited: |a_xy| <= a_z tan(max_tilt), a_z >= 0.1 g
///     F     = m a . (R(xi) e3)       (projection on the current body z: the thrust that
///                                     produces the wanted acceleration along the axis the
///                                     rotors point; it shrinks while the attitude is wrong)
///     roll_d, pitch_d such that Rz(yaw_ref) Ry(pitch_d) Rx(roll_d) e3 = a / |a| (exact ZYX,
///                                     no small-angle approximation)
///     tau   = J (kp_att e_att - kd_att w) + w x J w,  e_att = [roll_d - roll,
///              pitch_d - pitch, wrap(yaw_ref - yaw)]
///
/// then every entry clamped to [u_min, u_max] (MpcProblem bounds: thrust in
/// [thrust_min_weight, thrust_max_weight] m g, |tau| <= torque_max_nm).
///
/// Thread rules: construct on any thread (may throw on bad settings); compute() is
/// real-time safe (no allocation, no exception) but not thread-safe: one instance per thread.
class PdController {
 public:
  /// @throws std::invalid_argument on a non-positive mass or max_tilt_rad outside (0, 1.5].
  explicit PdController(const NpeSettings& settings);

  /// One control tick.
  /// @param x0 measured state [p v xi w] (world, ZYX Euler angles, body rates)
  /// @param p_ref reference position [m], @param v_ref reference velocity [m/s] (world)
  /// @param yaw_ref reference yaw [rad] (any angle)
  /// @param u [out] [F tau_x tau_y tau_z] [N, N m], finite and within the input bounds.
  /// @param d disturbance estimate [world force [N]; body torque [N m]] (model.h), cancelled
  ///        by feed-forward: -d_force / m on the commanded acceleration, -d_torque on tau
  ///        (and the model's drag, model.drag_nspm, at the measured velocity).
  void compute(const Vector12& x0, const Eigen::Vector3d& p_ref, const Eigen::Vector3d& v_ref,
               double yaw_ref, Vector4& u, const Vector6& d = Vector6::Zero());

  const PdInfo& info() const { return info_; }
  const Vector4& uMin() const { return u_min_; }
  const Vector4& uMax() const { return u_max_; }

 private:
  PdSettings gains_;
  double mass_, gravity_, tan_tilt_;
  Eigen::Vector3d drag_;  // model.drag_nspm: its force at the measured velocity is cancelled
  Eigen::Matrix3d inertia_;
  Vector4 u_min_, u_max_;
  PdInfo info_;
};

}  // namespace npe
