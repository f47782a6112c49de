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

/// What the vehicle must do at one step to follow the reference (MpcProblem::stepTarget).
struct StepTarget {
  double roll = 0.0, pitch = 0.0;  ///< [rad] attitude that points the thrust along f
  double thrust = 0.0;             ///< |f + m g e3| [N], the input target's thrust
  double lift = 0.0;               ///< its vertical part m g + f_z [N], kept >= 0.1 m g
  double x = 0.0, y = 0.0;         ///< its horizontal parts [N] in the reference yaw's frame
  double xz = 0.0;                 ///< |(x, lift)| [N]
  Eigen::Vector3d accel = Eigen::Vector3d::Zero();  ///< a_k after the clamp [m/s^2], world
};

/// Derivatives of (roll, pitch, thrust) of a StepTarget. a_k depends on the velocities of
/// reference steps lo and hi (MpcProblem::accelSteps): d/dv_lo = -dv; the drag on the
/// velocity of step k itself.
struct StepTargetJacobian {
  int lo = 1, hi = 1;
  Eigen::Matrix3d dv = Eigen::Matrix3d::Zero();      ///< d / d v_hi through a_k [rad s/m, N s/m]
  Eigen::Matrix3d dv_own = Eigen::Matrix3d::Zero();  ///< d / d v_k through the drag
  Eigen::Vector3d dyaw = Eigen::Vector3d::Zero();    ///< d / d yaw_k [1, N/rad]
  Eigen::Matrix<double, 3, kNd> dd = Eigen::Matrix<double, 3, kNd>::Zero();  ///< d / d d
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
  /// Terminal cost Pf at yaw 0 (zero if weights.terminal_cost is false).
  const Matrix12& Pf() const { return Pf_; }
  /// Weight of predicted state k (1..N) at yaw 0: Q, or Q + Pf for k = N. The linear MPCs,
  /// which solve in the frame yawed by x0's yaw, use it as it is.
  const Matrix12& weight(int k) const { return k == horizon_ ? QN_ : Q_; }
  /// The last state's weight of the NLP and the local QP, W_N = Q + T' Pf T, with T turning
  /// the position and velocity errors into the frame yawed by yaw_n, the last reference's
  /// yaw (terminalYaw()); roll, pitch and body rates are in that frame already. Pf is the
  /// cost-to-go of the hover linearisation at yaw 0, which couples x with pitch and y with
  /// roll: unturned, it asks a vehicle headed elsewhere to correct x by the wrong tilt
  /// (doc/formulation.md "NLP"). At yaw_n = 0, weight(N).
  Matrix12 terminalWeight(double yaw_n) const;
  /// W_N e and (d W_N / d yaw_n) e without forming a matrix; c, s = cos, sin of yaw_n.
  Vector12 terminalWeightTimes(const Vector12& e, double c, double s) const;
  Vector12 terminalWeightYawDerivativeTimes(const Vector12& e, double c, double s) const;
  /// The yaw of the last of the references (12N) that terminalWeight() is turned by.
  static double terminalYaw(const Eigen::Ref<const Eigen::VectorXd>& refs) {
    return refs[refs.size() - kNx + kYaw];
  }
  const Vector12& qDiag() const { return settings_.weights.q; }  ///< Q = diag(qDiag())
  const Vector4& rDiag() const { return r_; }
  const Vector4& uHover() const { return u_hover_; }
  const Vector4& uMin() const { return u_min_; }
  const Vector4& uMax() const { return u_max_; }
  /// Stacked bounds over the horizon (4N).
  const Eigen::VectorXd& UMin() const { return U_min_; }
  const Eigen::VectorXd& UMax() const { return U_max_; }
  /// The cost target of step k (1..N; doc/formulation.md "Cost targets", not in the paper):
  /// the force the vehicle must produce there, f = m a_k - f_d, with a_k the reference's
  /// acceleration (StepTarget::accel) and f_d the disturbance force, and the attitude and
  /// thrust that produce it at the reference's yaw. Its roll and pitch are the reference of
  /// the state's roll and pitch (reference()), its thrust and -tau_d the input target
  /// (inputTarget()). Without them the cost trades tracking for input effort whenever the
  /// vehicle must tilt or push: a steady offset under a disturbance, a lag on a turn.
  /// jac (optional) receives the derivatives. near (optional): a target whose force points
  /// nearly the same way (the previous step's): roll and pitch by their differences from
  /// its, with a short series in place of the library's atan2 (within a few ulp of it).
  /// No allocation.
  StepTarget stepTarget(const Eigen::Ref<const Eigen::VectorXd>& refs, int k, const Vector6& d,
                        StepTargetJacobian* jac = nullptr, const StepTarget* near = nullptr) const;
  /// Reference of step k (1-based, refs holds 12N) with the step target's roll and pitch
  /// added (the given references' roll and pitch are 0).
  Vector12 reference(const Eigen::Ref<const Eigen::VectorXd>& refs, int k, const Vector6& d) const;
  /// The input the cost of step k's input (u[k-1]) is taken about: the step target's thrust
  /// and the torque -tau_d that cancels the disturbance torque.
  Vector4 inputTarget(const Eigen::Ref<const Eigen::VectorXd>& refs, int k, const Vector6& d) const;
  /// reference() and inputTarget() of step k at once (one stepTarget()).
  void targets(const Eigen::Ref<const Eigen::VectorXd>& refs, int k, const Vector6& d, Vector12& r,
               Vector4& u) const;
  /// targets() of every step, stacked: X (12N) the references, U (4N) the input targets,
  /// each step's angles from the step before's (stepTarget's `near`). No allocation.
  void horizonTargets(const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
                      Eigen::Ref<Eigen::VectorXd> X, Eigen::Ref<Eigen::VectorXd> U) const;
  /// The reference steps (1-based) whose velocities give a_k = (v_hi - v_lo) / dt (a
  /// backward difference, a_1 = a_2; lo == hi: no acceleration, N = 1 or feed-forward off).
  void accelSteps(int k, int& lo, int& hi) const;
  /// Hover input repeated over the horizon (4N).
  const Eigen::VectorXd& UHover() const { return U_hover_; }

  /// e = x - r with the yaw difference wrapped to (-pi, pi].
  static Vector12 stateError(const Vector12& x, const Eigen::Ref<const Vector12>& r);

  /// Cost J of paper eq. 1 (doc/formulation.md "NLP") for states x[0..N], references (12N),
  /// inputs (4N), about the step targets (reference(), inputTarget()).
  double cost(const std::vector<Vector12, Eigen::aligned_allocator<Vector12>>& x,
              const Eigen::Ref<const Eigen::VectorXd>& refs,
              const Eigen::Ref<const Eigen::VectorXd>& U, const Vector6& d = Vector6::Zero()) const;

  /// Values of all state rows g (numStateRows, row = k * rowsPerStep + i, for x[k+1]);
  /// feasible iff g <= 0. No allocation.
  void stateConstraints(const std::vector<Vector12, Eigen::aligned_allocator<Vector12>>& x,
                        Eigen::Ref<Eigen::VectorXd> g) const;

  /// The elastic NLP's penalty (doc/formulation.md "Elastic rows") of state-row values g:
  /// the sum over g_i > 0 of rho g_i + eps g_i^2 / 2 (nlp.elastic_linear, elastic_quadratic).
  double elasticPenalty(const Eigen::Ref<const Eigen::VectorXd>& g) const;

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
