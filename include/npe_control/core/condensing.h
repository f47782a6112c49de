/// @file condensing.h
/// Rollout of the discrete model along an input sequence and the condensed prediction
/// matrices (paper Sect. II: x = AA xbar0 + BB u) along that trajectory.
#pragma once

#include "npe_control/core/model.h"

#include <Eigen/Core>
#include <Eigen/StdVector>

#include <vector>

namespace npe {

/// States and exact step Jacobians along an input sequence. Sized once by resize().
struct Trajectory {
  std::vector<Vector12, Eigen::aligned_allocator<Vector12>> x;      ///< x[0..N]
  std::vector<Matrix12, Eigen::aligned_allocator<Matrix12>> A;      ///< A[0..N-1]
  std::vector<Matrix12x4, Eigen::aligned_allocator<Matrix12x4>> B;  ///< B[0..N-1]

  explicit Trajectory(int horizon = 0) { resize(horizon); }
  void resize(int horizon);
  int horizon() const { return static_cast<int>(A.size()); }
};

/// x[k+1] = Phi(x[k], u[k], d) from x0 with U = [u0 .. u(N-1)] (4N) and the disturbance d
/// held over the horizon. No Jacobians. `x` must hold N+1 states. No allocation.
void rolloutStates(const QuadrotorModel& model, const Vector12& x0,
                   const Eigen::Ref<const Eigen::VectorXd>& U,
                   std::vector<Vector12, Eigen::aligned_allocator<Vector12>>& x,
                   const Vector6& d = Vector6::Zero());

/// Rollout with A[k], B[k] along it. `traj` must be sized for N = U.size() / 4. No allocation.
void rolloutJacobians(const QuadrotorModel& model, const Vector12& x0,
                      const Eigen::Ref<const Eigen::VectorXd>& U, Trajectory& traj,
                      const Vector6& d = Vector6::Zero());

/// DD = dX/dd along `traj` (12N x 6): DD[k] = A[k] DD[k-1] + Bd[k], Bd[k] =
/// QuadrotorModel::disturbanceJacobian(B[k]). DD must be pre-sized; no allocation.
void condenseDisturbance(const QuadrotorModel& model, const Trajectory& traj,
                         Eigen::Ref<Eigen::MatrixXd> DD);

/// Condensed matrices along `traj`: AA (12N x 12) with block k = A[k]..A[0], and BB
/// (12N x 4N) block lower triangular with BB[k][j] = A[k]..A[j+1] B[j]. AA and BB must be
/// pre-sized; no allocation. BB is also the exact Jacobian dX/dU of the rollout.
void condense(const Trajectory& traj, Eigen::Ref<Eigen::MatrixXd> AA,
              Eigen::Ref<Eigen::MatrixXd> BB);

}  // namespace npe
