#include "npe_control/core/riccati.h"

#include <Eigen/Dense>

#include <stdexcept>

namespace npe {

Eigen::MatrixXd solveDare(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B,
                          const Eigen::MatrixXd& Q, const Eigen::MatrixXd& R) {
  const int n = static_cast<int>(A.rows());
  const Eigen::MatrixXd I = Eigen::MatrixXd::Identity(n, n);
  Eigen::MatrixXd a = A;
  Eigen::MatrixXd g = B * R.llt().solve(B.transpose());
  Eigen::MatrixXd h = Q;
  for (int it = 0; it < 200; ++it) {
    const Eigen::PartialPivLU<Eigen::MatrixXd> w(I + g * h);
    const Eigen::MatrixXd wa = w.solve(a);
    const Eigen::MatrixXd wg = w.solve(g);
    const Eigen::MatrixXd h_next = h + a.transpose() * h * wa;
    g = g + a * wg * a.transpose();
    a = a * wa;
    const double change = (h_next - h).cwiseAbs().maxCoeff();
    h = 0.5 * (h_next + h_next.transpose());
    if (!h.allFinite()) break;
    if (change <= 1e-12 * (1.0 + h.cwiseAbs().maxCoeff())) return h;
  }
  throw std::runtime_error("solveDare: no convergence (is (A, B) stabilisable?)");
}

double dareResidual(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B, const Eigen::MatrixXd& Q,
                    const Eigen::MatrixXd& R, const Eigen::MatrixXd& P) {
  const Eigen::MatrixXd bp = B.transpose() * P;
  const Eigen::MatrixXd rhs =
      Q + A.transpose() * P * A - (bp * A).transpose() * (R + bp * B).ldlt().solve(bp * A);
  return (rhs - P).cwiseAbs().maxCoeff();
}

}  // namespace npe
