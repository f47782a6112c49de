#include "npe_control/core/condensing.h"

namespace npe {

void Trajectory::resize(int horizon) {
  x.assign(horizon + 1, Vector12::Zero());
  A.assign(horizon, Matrix12::Identity());
  B.assign(horizon, Matrix12x4::Zero());
}

void rolloutStates(const QuadrotorModel& model, const Vector12& x0,
                   const Eigen::Ref<const Eigen::VectorXd>& U,
                   std::vector<Vector12, Eigen::aligned_allocator<Vector12>>& x, const Vector6& d) {
  const int n = static_cast<int>(U.size()) / kNu;
  x[0] = x0;
  for (int k = 0; k < n; ++k) x[k + 1] = model.step(x[k], U.segment<kNu>(kNu * k), d);
}

void rolloutJacobians(const QuadrotorModel& model, const Vector12& x0,
                      const Eigen::Ref<const Eigen::VectorXd>& U, Trajectory& traj,
                      const Vector6& d) {
  const int n = traj.horizon();
  traj.x[0] = x0;
  for (int k = 0; k < n; ++k)
    model.stepJacobians(traj.x[k], U.segment<kNu>(kNu * k), traj.x[k + 1], traj.A[k], traj.B[k], d);
}

void condenseDisturbance(const QuadrotorModel& model, const Trajectory& traj,
                         Eigen::Ref<Eigen::MatrixXd> DD) {
  Matrix12x6 bd;
  for (int k = 0; k < traj.horizon(); ++k) {
    model.disturbanceJacobian(traj.B[k], bd);
    DD.block<kNx, kNd>(kNx * k, 0) = bd;
    if (k > 0)
      DD.block<kNx, kNd>(kNx * k, 0).noalias() +=
          traj.A[k].lazyProduct(DD.block<kNx, kNd>(kNx * (k - 1), 0));
  }
}

void condense(const Trajectory& traj, Eigen::Ref<Eigen::MatrixXd> AA,
              Eigen::Ref<Eigen::MatrixXd> BB) {
  const int n = traj.horizon();
  AA.block<kNx, kNx>(0, 0) = traj.A[0];
  for (int k = 1; k < n; ++k)
    AA.block<kNx, kNx>(kNx * k, 0).noalias() =
        traj.A[k].lazyProduct(AA.block<kNx, kNx>(kNx * (k - 1), 0));  // small: no GEMM
  for (int j = 0; j < n; ++j) {
    // Zero the blocks above the diagonal, then propagate column block j downwards.
    for (int k = 0; k < j; ++k) BB.block<kNx, kNu>(kNx * k, kNu * j).setZero();
    BB.block<kNx, kNu>(kNx * j, kNu * j) = traj.B[j];
    for (int k = j + 1; k < n; ++k)
      BB.block<kNx, kNu>(kNx * k, kNu * j).noalias() =
          traj.A[k].lazyProduct(BB.block<kNx, kNu>(kNx * (k - 1), kNu * j));
  }
}

}  // namespace npe
