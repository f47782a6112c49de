/// @file mpc_problem.h
/// The finite-horizon problem shared by the NLP (paper eq. 1), the local QP (eq. 7) and the
/// linear MPCs (eq. 13): weights, terminal cost, box constraints, stacked references.
#pragma once

#include "npe_control/core/condensing.h"
#include "npe_control/core/model.h"
#include "npe_control/core/settings.h"

#include <Eigen/Core>

#include <vector>

namespace npe {

/// One state box row applied at every predicted step: sign * x[index] <= bound.
struct StateRow {
  int index;     ///< StateIndex
  double sign;   ///< +1 upper bound, -1 lower bound
  double bound;  ///< [state units]
};

/// Immutable problem data; safe to share between threads after construction.
class MpcProblem {
 public:
  /// @param horizon number of steps (settings.model.horizon for the NLP, Nt for the
  /// intermediate controller). Computes Pf by the DARE at hover (yaw 0) if enabled.
  MpcProblem(const NpeSettings& settings, int horizon);

  const QuadrotorModel& model() const { return model_; }
  const NpeSettings& settings() const { return settings_; }
  int horizon() const { return horizon_; }
  int numInputs() const { return kNu * horizon_; }
  /// State rows per step (v and roll/pitch, both sides) and in total (per step * N).
  int rowsPerStep() const { return static_cast<int>(rows_.size()); }
  int numStateRows() const { return rowsPerStep() * horizon_; }
  const std::vector<StateRow>& stateRows() const { return rows_; }

  const Matrix12& Q() const { return Q_; }
  /// Terminal cost Pf (zero if weights.terminal_cost is false). The last step is weighted
  /// by Q + Pf.
  const Matrix12& Pf() const { return Pf_; }
  /// Weight of predicted state k (1..N): Q, or Q + Pf for k = N.
  const Matrix12& weight(int k) const { return k == horizon_ ? QN_ : Q_; }
  const Vector4& rDiag() const { return r_; }
  const Vector4& uHover() const { return u_hover_; }
  const Vector4& uMin() const { return u_min_; }
  const Vector4& uMax() const { return u_max_; }
  /// Stacked bounds over the horizon (4N).
  const Eigen::VectorXd& UMin() const { return U_min_; }
  const Eigen::VectorXd& UMax() const { return U_max_; }
  /// The input the cost is taken about under the disturbance d (offset-free tracking, not in
  /// the paper): hover thrust less the vertical disturbance force, and torques cancelling
  /// the disturbance torque, u_t(d) = u_h + E d with E = inputTargetJacobian(). At zero
  /// tilt this is the input that holds the vehicle still; with u_h alone the cost would
  /// trade a steady position offset for less input effort against the disturbance.
  Vector4 inputTarget(const Vector6& d) const { return u_hover_ + inputTargetJacobian() * d; }
  /// E = d u_t / d d (4 x 6): -1 from the world z force to thrust, -I from torque to torque.
  static Eigen::Matrix<double, kNu, kNd> inputTargetJacobian();
  /// Reference of step k (1-based, refs holds 12N) with tiltTarget() added to its roll and
  /// pitch (the given references' roll and pitch are 0).
  Vector12 reference(const Eigen::Ref<const Eigen::VectorXd>& refs, int k, const Vector6& d) const;
  /// The tilt that holds the vehicle against the horizontal disturbance force, the other half
  /// of the offset-free target: (roll, pitch) = (f'_y, -f'_x) / T with f' = Rz(yaw)' f and T the
  /// target thrust m g - f_z (not m g: a heavier vehicle needs a smaller tilt for the same
  /// force). First order in the tilt.
  Eigen::Vector2d tiltTarget(double yaw_rad, const Vector6& d) const;
  /// T = m g - f_z [N], kept >= 0.1 m g (a disturbance that lifts the vehicle saturates the
  /// tilt target instead of blowing it up).
  double targetThrust(const Vector6& d) const;
  /// d tiltTarget / d d (2 x 6) at (yaw_rad, d).
  Eigen::Matrix<double, 2, kNd> tiltTargetJacobian(double yaw_rad, const Vector6& d) const;
  /// Hover input repeated over the horizon (4N).
  const Eigen::VectorXd& UHover() const { return U_hover_; }

  /// e = x - r with the yaw difference wrapped to (-pi, pi].
  static Vector12 stateError(const Vector12& x, const Eigen::Ref<const Vector12>& r);

  /// Cost J of paper eq. 1 (doc/formulation.md "NLP") for states x[0..N], references (12N),
  /// inputs (4N), with the input cost about inputTarget(d).
  double cost(const std::vector<Vector12, Eigen::aligned_allocator<Vector12>>& x,
              const Eigen::Ref<const Eigen::VectorXd>& refs,
              const Eigen::Ref<const Eigen::VectorXd>& U, const Vector6& d = Vector6::Zero()) const;

  /// Values of all state rows g (numStateRows, row = k * rowsPerStep + i, for x[k+1]);
  /// feasible iff g <= 0. No allocation.
  void stateConstraints(const std::vector<Vector12, Eigen::aligned_allocator<Vector12>>& x,
                        Eigen::Ref<Eigen::VectorXd> g) const;

  /// A reference sequence (12N) holding position p, zero velocity and yaw at every step.
  Eigen::VectorXd constantReference(const Eigen::Vector3d& p, double yaw) const;

 private:
  NpeSettings settings_;
  QuadrotorModel model_;
  int horizon_;
  std::vector<StateRow> rows_;
  Matrix12 Q_, Pf_, QN_;
  Vector4 r_, u_hover_, u_min_, u_max_;
  Eigen::VectorXd U_min_, U_max_, U_hover_;
};

}  // namespace npe
