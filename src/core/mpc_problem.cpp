#include "npe_control/core/mpc_problem.h"

#include "npe_control/core/riccati.h"

#include <algorithm>
#include <cmath>

namespace npe {

MpcProblem::MpcProblem(const NpeSettings& s, int horizon)
    : settings_(s),
      model_(s.vehicle, s.model.gravity_mps2, s.model.dt_s, s.model.rk4_substeps),
      horizon_(horizon) {
  const BoundSettings& b = s.bounds;
  for (int i = 0; i < 3; ++i) {
    rows_.push_back({kVx + i, 1.0, b.velocity_max_mps[i]});
    rows_.push_back({kVx + i, -1.0, b.velocity_max_mps[i]});
  }
  rows_.push_back({kRoll, 1.0, b.roll_max_rad});
  rows_.push_back({kRoll, -1.0, b.roll_max_rad});
  rows_.push_back({kPitch, 1.0, b.pitch_max_rad});
  rows_.push_back({kPitch, -1.0, b.pitch_max_rad});

  Q_ = s.weights.q.asDiagonal();
  r_ = s.weights.r;
  const double weight = model_.mass() * model_.gravity();
  u_hover_ = model_.hoverInput();
  u_min_ << b.thrust_min_weight * weight, -b.torque_max_nm;
  u_max_ << b.thrust_max_weight * weight, b.torque_max_nm;
  U_min_ = u_min_.replicate(horizon_, 1);
  U_max_ = u_max_.replicate(horizon_, 1);
  U_hover_ = u_hover_.replicate(horizon_, 1);

  Pf_.setZero();
  if (s.weights.terminal_cost) {
    Vector12 x_next;
    Matrix12 A;
    Matrix12x4 B;
    model_.stepJacobians(Vector12::Zero(), u_hover_, x_next, A, B);
    Pf_ = solveDare(A, B, Q_, r_.asDiagonal().toDenseMatrix());
  }
  QN_ = Q_ + Pf_;
}

Eigen::Matrix<double, kNu, kNd> MpcProblem::inputTargetJacobian() {
  Eigen::Matrix<double, kNu, kNd> e = Eigen::Matrix<double, kNu, kNd>::Zero();
  e(0, 2) = -1.0;
  e.bottomRightCorner<3, 3>().diagonal().setConstant(-1.0);
  return e;
}

double MpcProblem::targetThrust(const Vector6& d) const {
  const double w = model_.mass() * model_.gravity();
  return std::max(w - d[2], 0.1 * w);
}

Eigen::Vector2d MpcProblem::tiltTarget(double yaw, const Vector6& d) const {
  const double c = std::cos(yaw), s = std::sin(yaw), t = targetThrust(d);
  return Eigen::Vector2d(-s * d[0] + c * d[1], -(c * d[0] + s * d[1])) / t;
}

Eigen::Matrix<double, 2, kNd> MpcProblem::tiltTargetJacobian(double yaw, const Vector6& d) const {
  const double c = std::cos(yaw), s = std::sin(yaw), t = targetThrust(d);
  const bool clamped = t > model_.mass() * model_.gravity() - d[2];  // held at 0.1 m g
  Eigen::Matrix<double, 2, kNd> j = Eigen::Matrix<double, 2, kNd>::Zero();
  j(0, 0) = -s / t;  // roll = f'_y / T, f'_y = -s f_x + c f_y
  j(0, 1) = c / t;
  j(1, 0) = -c / t;  // pitch = -f'_x / T, f'_x = c f_x + s f_y
  j(1, 1) = -s / t;
  // The tilt is j's horizontal block times f_xy (tiltTarget); dT / df_z = -1.
  if (!clamped) j.col(2) = j.leftCols<2>() * d.head<2>() / t;
  return j;
}

Vector12 MpcProblem::reference(const Eigen::Ref<const Eigen::VectorXd>& refs, int k,
                               const Vector6& d) const {
  Vector12 r = refs.segment<kNx>(kNx * (k - 1));
  const Eigen::Vector2d tilt = tiltTarget(r[kYaw], d);
  r[kRoll] += tilt[0];
  r[kPitch] += tilt[1];
  return r;
}

Vector12 MpcProblem::stateError(const Vector12& x, const Eigen::Ref<const Vector12>& r) {
  Vector12 e = x - r;
  e[kYaw] = wrapAngle(e[kYaw]);
  return e;
}

double MpcProblem::cost(const std::vector<Vector12, Eigen::aligned_allocator<Vector12>>& x,
                        const Eigen::Ref<const Eigen::VectorXd>& refs,
                        const Eigen::Ref<const Eigen::VectorXd>& U, const Vector6& d) const {
  double j = 0.0;
  const Vector4 u_target = inputTarget(d);
  for (int k = 0; k < horizon_; ++k) {
    const Vector12 e = stateError(x[k + 1], reference(refs, k + 1, d));
    const Vector4 du = U.segment<kNu>(kNu * k) - u_target;
    j += 0.5 * e.dot(weight(k + 1) * e) + 0.5 * du.dot(r_.cwiseProduct(du));
  }
  return j;
}

void MpcProblem::stateConstraints(
    const std::vector<Vector12, Eigen::aligned_allocator<Vector12>>& x,
    Eigen::Ref<Eigen::VectorXd> g) const {
  const int per = rowsPerStep();
  for (int k = 0; k < horizon_; ++k)
    for (int i = 0; i < per; ++i)
      g[k * per + i] = rows_[i].sign * x[k + 1][rows_[i].index] - rows_[i].bound;
}

Eigen::VectorXd MpcProblem::constantReference(const Eigen::Vector3d& p, double yaw) const {
  Eigen::VectorXd refs = Eigen::VectorXd::Zero(kNx * horizon_);
  for (int k = 0; k < horizon_; ++k) {
    refs.segment<3>(kNx * k + kPx) = p;
    refs[kNx * k + kYaw] = yaw;
  }
  return refs;
}

}  // namespace npe
