#include "npe_control/core/mpc_problem.h"

#include "npe_control/core/riccati.h"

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

Vector12 MpcProblem::stateError(const Vector12& x, const Eigen::Ref<const Vector12>& r) {
  Vector12 e = x - r;
  e[kYaw] = wrapAngle(e[kYaw]);
  return e;
}

double MpcProblem::cost(const std::vector<Vector12, Eigen::aligned_allocator<Vector12>>& x,
                        const Eigen::Ref<const Eigen::VectorXd>& refs,
                        const Eigen::Ref<const Eigen::VectorXd>& U) const {
  double j = 0.0;
  for (int k = 0; k < horizon_; ++k) {
    const Vector12 e = stateError(x[k + 1], refs.segment<kNx>(kNx * k));
    const Vector4 du = U.segment<kNu>(kNu * k) - u_hover_;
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
