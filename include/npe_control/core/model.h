/// @file model.h
/// The quadrotor prediction model (paper eq. 14) and its RK4 discretisation with exact
/// Jacobians (doc/formulation.md "Model").
#pragma once

#include "npe_control/core/vehicle.h"

#include <Eigen/Core>

namespace npe {

constexpr int kNx = 12;  ///< state size [p v xi w]
constexpr int kNu = 4;   ///< input size [F tau_x tau_y tau_z]
constexpr int kNd = 6;   ///< disturbance size [f_world (3) tau_body (3)]

using Vector12 = Eigen::Matrix<double, kNx, 1>;
using Vector4 = Eigen::Matrix<double, kNu, 1>;
/// External disturbance d = [force in the world frame [N] ; torque in the body frame [N m]],
/// constant over a prediction horizon (estimated by DisturbanceObserver).
using Vector6 = Eigen::Matrix<double, kNd, 1>;
using Matrix12 = Eigen::Matrix<double, kNx, kNx>;
using Matrix12x4 = Eigen::Matrix<double, kNx, kNu>;
using Matrix12x6 = Eigen::Matrix<double, kNx, kNd>;

/// Indices into the state vector.
enum StateIndex : int {
  kPx = 0,
  kPy,
  kPz,
  kVx,
  kVy,
  kVz,
  kRoll,
  kPitch,
  kYaw,
  kWx,
  kWy,
  kWz,
};

/// Wraps an angle to (-pi, pi].
double wrapAngle(double angle_rad);

/// Rotation body -> world from ZYX Euler angles: R = Rz(yaw) Ry(pitch) Rx(roll).
Eigen::Matrix3d rotationFromEuler(double roll, double pitch, double yaw);

/// One RK4 stage as QuadrotorModel::stepStages() records it for stepAdjoint(): the stage's
/// state and the sines and cosines of its attitude, all that reverse mode needs.
struct RkStage {
  Vector12 z;
  double cr, sr, cp, sp, cy, sy;  ///< cos / sin of roll, pitch, yaw of z
  double tp, sec;                 ///< sp / cp and 1 / cp, shared by f and its adjoint
};

/// Continuous and discrete quadrotor dynamics. Immutable after construction, so one
/// instance may be shared by threads. No allocation in any method.
class QuadrotorModel {
 public:
  /// @param mass_kg > 0, @param inertia SPD body inertia [kg m^2], @param gravity [m/s^2],
  /// @param dt_s discrete step [s] > 0, @param substeps RK4 stages per step >= 1,
  /// @param drag_nspm linear air drag per world axis [N s/m] >= 0.
  QuadrotorModel(double mass_kg, const Eigen::Matrix3d& inertia, double gravity_mps2, double dt_s,
                 int substeps = 1, const Eigen::Vector3d& drag_nspm = Eigen::Vector3d::Zero());
  QuadrotorModel(const VehicleParams& vehicle, double gravity_mps2, double dt_s, int substeps = 1,
                 const Eigen::Vector3d& drag_nspm = Eigen::Vector3d::Zero());

  /// x' = f(x, u, d) (paper eq. 14, plus the external disturbance d and a linear drag, which
  /// the paper's model does not have): v' gains (d_force - D v) / m with D = diag(drag),
  /// w' gains J^-1 d_torque.
  Vector12 derivative(const Vector12& x, const Vector4& u,
                      const Vector6& d = Vector6::Zero()) const;
  /// f and its exact Jacobians df/dx, df/du (neither depends on d: it enters additively).
  void derivativeJacobians(const Vector12& x, const Vector4& u, Vector12& f, Matrix12& fx,
                           Matrix12x4& fu, const Vector6& d = Vector6::Zero()) const;

  /// One classic RK4 stage of length h [s] > 0 with u and d held: the integrator of step()
  /// and of every prediction over a time that is not the model's dt (the odometry's age,
  /// the worker's lead).
  Vector12 rk4(const Vector12& x, const Vector4& u, const Vector6& d, double h) const;
  /// One discrete step x+ = Phi(x, u, d): RK4 with zero-order hold on u and d, `substeps`
  /// stages of dt/substeps.
  Vector12 step(const Vector12& x, const Vector4& u, const Vector6& d = Vector6::Zero()) const;
  /// Phi(x, u, d) with A = dPhi/dx and B = dPhi/du obtained by differentiating the RK4 stages.
  void stepJacobians(const Vector12& x, const Vector4& u, Vector12& x_next, Matrix12& A,
                     Matrix12x4& B, const Vector6& d = Vector6::Zero()) const;
  /// dPhi/dd of a step from its B = dPhi/du, exactly: the torque enters w' like tau does
  /// (same continuous Jacobian J^-1), so its columns are B's torque columns; the force
  /// enters v' through a constant Jacobian, and p and v feed back into nothing but the drag
  /// of v' (linear), so its columns are those of the RK4 step of p' = v, v' = (f - D v) / m
  /// per axis: [dt^2 / 2m I ; dt / m I ; 0 ; 0] without drag.
  void disturbanceJacobian(const Matrix12x4& B, Matrix12x6& Bd) const;

  /// Phi(x, u, d) recording every RK4 stage (4 per sub-step: `stages` must point to
  /// 4 * substeps() entries), for adjoint products with stepAdjoint() at a fraction of the
  /// cost of forming A and B. No allocation. `previous`: the first stage of the sub-step
  /// before x (a rollout's previous step), or null; given, each sub-step's first stage takes
  /// its sines and cosines by the angle sums from the one before, as the later stages do
  /// (a rollout of N steps then calls the library's sin and cos once instead of N times;
  /// over 10 steps the sines and cosines stay within 1e-15 of the library's, test_model).
  void stepStages(const Vector12& x, const Vector4& u, Vector12& x_next, RkStage* stages,
                  const Vector6& d = Vector6::Zero(), const RkStage* previous = nullptr) const;
  /// Vector-Jacobian products of one step from its stages: x_bar = A' a, u_bar = B' a
  /// (reverse mode through the RK4 stages, each stage's f_x' and f_u' applied without
  /// forming them; equal to stepJacobians' A, B to rounding).
  void stepAdjoint(const RkStage* stages, const Vector4& u, const Vector12& a, Vector12& x_bar,
                   Vector4& u_bar) const;

  /// Hover input u_h = [m g 0 0 0].
  Vector4 hoverInput() const;

  double mass() const { return mass_; }
  double gravity() const { return gravity_; }
  double dt() const { return dt_; }
  int substeps() const { return substeps_; }
  const Eigen::Matrix3d& inertia() const { return inertia_; }
  const Eigen::Vector3d& drag() const { return drag_; }

 private:
  void stage(const Vector12& z, RkStage& st) const;  // z and its attitude's sines and cosines
  // The same for z whose angles are near base's: its sines and cosines by the angle sums
  // from base's (sinCosNear in model.cpp).
  void stageFrom(const Vector12& z, const RkStage& base, RkStage& st) const;
  // stageFrom(base.z + c k): a later RK4 stage of one step.
  void stageNear(const Vector12& k, double c, const RkStage& base, RkStage& st) const;
  Vector12 derivative(const RkStage& st, const Vector4& u, const Vector6& d) const;
  // lam' df/dx and lam' df/du at the stage (the transposed Jacobians of derivativeJacobians),
  // added: lam' df/dx to x_bar and, times c, to *g (if not null); lam' df/du to u_bar.
  void derivativeAdjoint(const RkStage& st, const Vector4& u, const Vector12& lam, double c,
                         Vector12& x_bar, Vector12* g, Vector4& u_bar) const;

  double mass_, gravity_, dt_;
  int substeps_;
  Eigen::Matrix3d inertia_, inertia_inv_;
  bool diagonal_inertia_ = false;                    // J and J^-1 diagonal (constructor)
  Eigen::Vector3d inertia_diag_, inertia_inv_diag_;  // their diagonals
  Eigen::Vector3d drag_;                             // [N s/m]
  Eigen::Vector3d drag_over_mass_;                   // drag_ / mass_ [1/s]
  double inv_mass_;              // 1 / mass_: products, not divisions, per stage
  Eigen::Vector3d bd_p_, bd_v_;  // position, velocity response of a step to a unit force
};

}  // namespace npe
