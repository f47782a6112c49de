/// @file local_intermediate.h
/// The intermediate controller near the newest element (not in the paper): that element's
/// local QP (paper eq. 7), a second-order model of the NLP about its solution, solved at the
/// current theta with soft state rows (doc/formulation.md "Local intermediate").
#pragma once

#include "npe_control/core/local_qp.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/qp_solver.h"

#include <Eigen/Core>

#include <memory>
#include <vector>

namespace npe {

/// What the last LocalIntermediate::compute() did.
struct LocalIntermediateInfo {
  bool solved = false;     ///< its QP was solved (else compute() returned false)
  int soft_rows = 0;       ///< state rows given a slack
  int rounds = 0;          ///< QP solves (a hard row whose multiplier exceeds rho joins S)
  double slack_max = 0.0;  ///< largest slack [state units]
};

/// A table element's local QP as the intermediate solves it: the law's point (x0*, r*, d*,
/// U*) and the QP's theta maps on the state rows, with the Hessian of the soft QP factorised
/// (by the worker, which builds it). Sizes are fixed by the problem: fill() allocates only
/// the first time. Handed from the worker to the query thread by swapping pointers.
struct LocalSnapshot {
  explicit LocalSnapshot(const MpcProblem& problem);
  /// Copies the local QP `q` about (x0, refs (12 N), d, U) and factorises the soft QP's
  /// Hessian. False (and not valid) if the data is not finite or the Hessian not positive
  /// definite. Worker thread.
  bool fill(const LocalQp& q, const Vector12& x0, const Eigen::VectorXd& refs, const Vector6& d,
            const Eigen::VectorXd& U, const NlpSettings& nlp);

  bool valid = false;
  Vector12 x0 = Vector12::Zero();
  Vector6 d = Vector6::Zero();
  Eigen::VectorXd refs;        ///< reduced references r* (7 N, TableElement::refs)
  Eigen::VectorXd U;           ///< U* (4 N)
  Eigen::MatrixXd Hx, Hr, Hd;  ///< dh/dtheta: x0 (n x 12), reduced r (n x 7 N), d (n x 6)
  Eigen::VectorXd h0;          ///< h at theta = 0
  Eigen::MatrixXd G;           ///< the soft QP's rows (LocalIntermediate)
  Eigen::VectorXd gamma0;      ///< their right-hand side at theta = 0
  Eigen::MatrixXd Gx, Gd;      ///< its theta maps (ns x 12, ns x 6)
  /// One solver per number of slack slots (slack_sizes, ascending, the last maxSoft()), each
  /// factorised with its part of the soft QP's Hessian blkdiag(H, eps I).
  std::vector<int> slack_sizes;
  std::vector<QpSolver> solvers;

 private:
  Eigen::MatrixXd hessian_;  // blkdiag(H, eps I), whose leading blocks the solvers factorise
};

/// Real-time part: compute() and the accessors do not allocate and do not throw. One
/// instance, on the query thread.
///
///     min 1/2 Ubar' H Ubar + h(theta)' Ubar + sum_{i in S} rho c_i + eps c_i^2 / 2
///     s.t. Gamma_i Ubar - c_i <= gamma_i(theta) (c_i only for i in S), c_S >= 0,
///          u_min <= U* + Ubar <= u_max,
///
/// rho, eps = nlp.elastic_linear, nlp.elastic_quadratic (the elastic NLP's penalty, which
/// the local QP models). S: the state rows violated at Ubar = 0, then any hard row whose
/// multiplier exceeds rho (at c = 0 the penalty's slope is rho, so such a row would rather
/// be violated), at most maxSoft() of them; the slack slots not in use are tied to no row
/// and cost a constant. With every row in S where it belongs, the solution is the soft
/// QP's over all rows (rows outside S hold with multipliers <= rho: c = 0 is optimal there).
class LocalIntermediate {
 public:
  /// Slack variables of the soft QP: 2 per step, as many as the LMPC's packed soft set.
  static int maxSoft(const MpcProblem& problem) { return 2 * problem.horizon(); }

  explicit LocalIntermediate(const MpcProblem& problem);

  /// Swaps the snapshot in use with `other` (pointers only: real-time safe). The one given
  /// back is the previous (or an empty one), for the worker to fill next.
  void swap(std::unique_ptr<LocalSnapshot>& other);
  bool ready() const { return snapshot_ && snapshot_->valid; }
  /// The command u (within the input bounds) at (x0, refs (12 N), d) from the snapshot's
  /// local QP. False (u untouched) if there is no snapshot or the QP was not solved.
  bool compute(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
               Vector4& u);
  /// U* + Ubar of the last successful compute() (4 N). No allocation.
  void plannedInputs(Eigen::Ref<Eigen::VectorXd> U) const { U = planned_; }
  /// The elastic NLP's objective (doc/formulation.md "Elastic rows") of the inputs U (4 N)
  /// from (x0, refs, d), on the nonlinear model: how the scheduler judges this controller's
  /// plan against the linear MPC's. No allocation.
  double objective(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                   const Vector6& d, const Eigen::Ref<const Eigen::VectorXd>& U);
  const LocalIntermediateInfo& info() const { return info_; }

 private:
  const MpcProblem& problem_;
  std::unique_ptr<LocalSnapshot> snapshot_;
  int n_, ns_, nc_;
  Eigen::VectorXd theta_, hz_, gz_, planned_;
  std::vector<int> soft_, slot_, warm_;
  LocalIntermediateInfo info_;
  std::vector<Vector12, Eigen::aligned_allocator<Vector12>> xs_;  // objective()'s rollout
  Eigen::VectorXd g_;
};

}  // namespace npe
