/// @file local_qp.h
/// The condensed local QP about an NLP solution (paper eqs. 6-7, in the form of
/// doc/formulation.md "Local QP" that carries the NLP's gradient):
///
///     min 1/2 Ubar' H Ubar + h(theta)' Ubar   s.t.  Gamma Ubar <= gamma(theta)
///     theta = [xbar0 ; rbar ; dbar],  h(theta) = h0 + Hx xbar0 + Hr rbar + Hd dbar,
///     gamma(theta) = gamma0 + Gx0 xbar0 + Gd0 dbar   (input rows do not depend on theta),
///
/// where dbar = d - d* is the change of the external disturbance (model.h, Vector6) from the
/// one the NLP was solved for: with d in theta, every law is affine in it and the validity
/// tests see it (offset-free tracking, not in the paper).
#pragma once

#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/qp_solver.h"

#include <Eigen/Core>

namespace npe {

/// Local QP data; rows of Gamma: numStateRows state rows (k-major), then 4N upper input
/// rows (Ubar <= U_max - U*), then 4N lower input rows (-Ubar <= U* - U_min).
struct LocalQp {
  Eigen::MatrixXd AA, BB;  ///< condensed prediction matrices along the nominal trajectory
  Eigen::MatrixXd H;       ///< Gauss-Newton Hessian BB' QQ BB + RR (4N x 4N)
  Eigen::VectorXd h0;      ///< gradient of the NLP cost at U*: BB' QQ E* + RR (U* - U_h)
  Eigen::MatrixXd Hx;      ///< dh/dxbar0 = BB' QQ AA (4N x 12)
  /// dh/drbar (4N x 12N): -BB' QQ and the step targets' derivatives. Block column k (the
  /// reference of step k + 1) is zero below row 4 (k + 2) (causality, with the acceleration
  /// of step k + 2 reading this step's velocity), which the law's solves rely on.
  Eigen::MatrixXd Hr;
  Eigen::MatrixXd Gamma;   ///< constraint rows (m x 4N)
  Eigen::VectorXd gamma0;  ///< right-hand side at theta = 0 (m), = -g(X*, U*)
  Eigen::MatrixXd Gx0;     ///< dgamma/dxbar0 (m x 12): -Gx AA on state rows, 0 on input rows
  Eigen::MatrixXd DD;      ///< dX/dd along the nominal trajectory (12N x 6)
  Eigen::MatrixXd Hd;      ///< dh/ddbar = BB' QQ DD (4N x 6)
  Eigen::MatrixXd Gd0;     ///< dgamma/ddbar (m x 6): -Gx DD on state rows, 0 on input rows
  Trajectory nominal;      ///< x0*, X*, A[k], B[k]

  void resize(const MpcProblem& problem);
  int numRows() const { return static_cast<int>(Gamma.rows()); }
};

/// Builds the local QP about (x0*, r*, d*, U*). `qp` is resized if needed (allocates on the
/// first call only). Worker thread.
void buildLocalQp(const MpcProblem& problem, const Vector12& x0, const Eigen::VectorXd& refs,
                  const Vector6& d, const Eigen::VectorXd& U, LocalQp& qp);

/// The local QP with soft state rows (doc/formulation.md "Elastic rows"): each row i of a soft
/// set S gets a slack c_i >= 0 priced rho c_i + eps c_i^2 / 2 (nlp.elastic_linear,
/// nlp.elastic_quadratic), the other rows stay hard. S: the rows violated at Ubar = 0, then any
/// hard row whose multiplier exceeds rho (at c = 0 the penalty's slope is rho: it would rather
/// be violated), or every state row if the hard ones cannot hold. Worker side (allocates).
class ElasticQp {
 public:
  explicit ElasticQp(const MpcProblem& problem);
  /// Solves with q's H and Gamma and the gradient h and right-hand side gamma given (q's h0,
  /// gamma0 at theta = 0, or h(theta), gamma(theta)). False if no QP was solved.
  bool solve(const LocalQp& q, const Eigen::VectorXd& h, const Eigen::VectorXd& gamma);
  const Eigen::VectorXd& step() const { return step_; }  ///< Ubar
  /// The QP's objective less its value at Ubar = 0 with the least slacks there (<= 0).
  double predictedChange() const { return predicted_; }
  /// The rows (the local QP's numbering) active with no slack, and the state rows with a
  /// slack above `tol` (ascending): the law's active and elastic rows there.
  void sets(double tol, std::vector<int>& active, std::vector<int>& elastic) const;

 private:
  const MpcProblem& problem_;
  QpSolver solver_;
  std::vector<int> soft_, slot_;
  Eigen::MatrixXd H_, G_;
  Eigen::VectorXd h_, g_, step_;
  double predicted_ = 0.0;
};

}  // namespace npe
