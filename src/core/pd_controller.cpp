#include "npe_control/core/pd_controller.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace npe {

PdController::PdController(const NpeSettings& s)
    : gains_(s.pd),
      mass_(s.vehicle.mass_kg),
      gravity_(s.model.gravity_mps2),
      tan_tilt_(std::tan(s.pd.max_tilt_rad)),
      drag_(s.model.drag_nspm),
      inertia_(s.vehicle.inertia_kgm2) {
  if (!(mass_ > 0.0)) throw std::invalid_argument("PdController: vehicle mass must be > 0");
  if (!(s.pd.max_tilt_rad > 0.0 && s.pd.max_tilt_rad <= 1.5))
    throw std::invalid_argument("PdController: pd.max_tilt_rad must be in (0, 1.5]");
  // Same input box as the MPCs (MpcProblem), without building a whole problem.
  const double weight = mass_ * gravity_;
  u_min_ << s.bounds.thrust_min_weight * weight, -s.bounds.torque_max_nm;
  u_max_ << s.bounds.thrust_max_weight * weight, s.bounds.torque_max_nm;
}

void PdController::compute(const Vector12& x0, const Eigen::Vector3d& p_ref,
                           const Eigen::Vector3d& v_ref, double yaw_ref, Vector4& u,
                           const Vector6& d) {
  info_ = PdInfo();
  if (!x0.allFinite() || !p_ref.allFinite() || !v_ref.allFinite() || !std::isfinite(yaw_ref) ||
      !d.allFinite()) {
    info_.fallback = true;
    u << std::min(std::max(mass_ * gravity_, u_min_[0]), u_max_[0]), 0.0, 0.0, 0.0;
    return;
  }
  Eigen::Vector3d a = gains_.kp_position.cwiseProduct(p_ref - x0.segment<3>(kPx)) +
                      gains_.kd_position.cwiseProduct(v_ref - x0.segment<3>(kVx));
  a.z() += gravity_;
  a -= (d.head<3>() - drag_.cwiseProduct(x0.segment<3>(kVx))) / mass_;
  // The rotors can only push along +body z: keep a_z positive so the direction is defined
  // (a command to fall faster than 0.9 g becomes minimum thrust, upright).
  a.z() = std::max(a.z(), 0.1 * gravity_);
  const double a_xy = std::hypot(a.x(), a.y());
  const double a_xy_max = a.z() * tan_tilt_;
  if (a_xy > a_xy_max) {
    // Keep the vertical acceleration (altitude is the safety-critical axis), cut the
    // horizontal part so the thrust direction stays within max_tilt of vertical.
    a.head<2>() *= a_xy_max / a_xy;
    info_.tilt_limited = true;
  }
  info_.acceleration = a;

  // Thrust direction in the frame yawed by yaw_ref: b = Rz(yaw_ref)' a / |a| must equal
  // Ry(pitch) Rx(roll) e3 = [cos(roll) sin(pitch), -sin(roll), cos(roll) cos(pitch)].
  const double cy = std::cos(yaw_ref), sy = std::sin(yaw_ref);
  const Eigen::Vector3d b =
      Eigen::Vector3d(cy * a.x() + sy * a.y(), -sy * a.x() + cy * a.y(), a.z()) / a.norm();
  const double roll_d = std::asin(std::max(-1.0, std::min(1.0, -b.y())));
  const double pitch_d = std::atan2(b.x(), b.z());
  info_.roll_des_rad = roll_d;
  info_.pitch_des_rad = pitch_d;

  const Eigen::Vector3d body_z = rotationFromEuler(x0[kRoll], x0[kPitch], x0[kYaw]).col(2);
  const double thrust = mass_ * a.dot(body_z);

  const Eigen::Vector3d e_att(roll_d - x0[kRoll], pitch_d - x0[kPitch],
                              wrapAngle(yaw_ref - x0[kYaw]));
  const Eigen::Vector3d w = x0.segment<3>(kWx);
  const Eigen::Vector3d tau =
      inertia_ * (gains_.kp_attitude.cwiseProduct(e_att) - gains_.kd_attitude.cwiseProduct(w)) +
      w.cross(inertia_ * w) - d.tail<3>();

  Vector4 raw;
  raw << thrust, tau;
  u = raw.cwiseMax(u_min_).cwiseMin(u_max_);
  info_.saturated = (u.array() != raw.array()).any();
}

}  // namespace npe
