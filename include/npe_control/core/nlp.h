/// @file nlp.h
/// The NMPC problem (paper eq. 1) solved with NLopt's LD_SLSQP, exact gradients from the
/// condensed sensitivities (dX/dU = BB).
#pragma once

#include "npe_control/core/condensing.h"
#include "npe_control/core/local_qp.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/qp_solver.h"

#include <Eigen/Core>

#include <chrono>
#include <memory>
#include <string>
#include <vector>

namespace nlopt {
class opt;
}

namespace npe {

/// Outcome of NlpSolver::solve(), judged by checking the point, not NLopt's code alone.
enum class NlpStatus {
  kSolved,        ///< rollout feasible (max g <= accept_max_violation), NLopt stopped normally
  kInfeasible,    ///< the returned point violates the state bounds
  kTimeLimit,     ///< NLopt hit time_limit_s or max_evaluations and the point is infeasible
  kFailed,        ///< NLopt error (exception, invalid arguments, NaN)
  kInvalidInput,  ///< non-finite x0 / references or wrong sizes
  /// The state bounds cannot all hold from x0 (the SQP's first subproblem had no solution):
  /// the point solves the elastic NLP (NlpSettings::elastic), the bounds' violation priced
  /// by the exact penalty, and its violated rows are the elastic rows of its element.
  kElastic,
};
const char* toString(NlpStatus status);

/// What happened in the last solve.
struct NlpInfo {
  NlpStatus status = NlpStatus::kInvalidInput;
  int nlopt_code = 0;          ///< nlopt_result (negative: failure)
  std::string nlopt_message;   ///< NLopt's text for the code or exception
  int evaluations = 0;         ///< cost evaluations (SLSQP's and the SQP's line searches)
  int sqp_iterations = 0;      ///< local QPs solved by the SQP before SLSQP
  bool sqp_converged = false;  ///< the SQP's point was taken (SLSQP not run)
  bool elastic = false;        ///< that SQP was the elastic one (NlpSettings::elastic)
  double cost = 0.0;           ///< J at the returned point
  double max_violation = 0.0;  ///< max(0, max g) of the nonlinear rollout
  double solve_time_ms = 0.0;  ///< wall time, steady clock
};

/// NLP solver for one MpcProblem. Allocates at construction; solve() allocates a little
/// inside NLopt. Worker thread only; not thread-safe.
class NlpSolver {
 public:
  explicit NlpSolver(const MpcProblem& problem);
  ~NlpSolver();
  NlpSolver(const NlpSolver&) = delete;
  NlpSolver& operator=(const NlpSolver&) = delete;

  /// Solves from state x0 with references refs (12N), starting from U_init (4N; clamped to
  /// the input bounds), with the disturbance d held over the horizon. The solution is
  /// solution(); it is written even when the status is not kSolved (the caller decides).
  /// Never throws.
  NlpStatus solve(const Vector12& x0, const Eigen::VectorXd& refs, const Eigen::VectorXd& U_init,
                  const Vector6& d = Vector6::Zero());

  const Eigen::VectorXd& solution() const { return U_; }
  /// The local QP about solution() at the last solve's (x0, refs, d) when the SQP gave the
  /// point (its last subproblem: the element builder's), else nullptr. Valid until the next
  /// solve.
  const LocalQp* localQpAtSolution() const { return info_.sqp_converged ? &sqp_qp_ : nullptr; }
  const NlpInfo& info() const { return info_; }
  const MpcProblem& problem() const { return problem_; }

  /// Fault drills (tests only): make the objective return NaN, or make NLopt stop with
  /// forced_stop at the first evaluation (both skip the SQP); and change the wall-time limit
  /// [s] (> 0) of a solve, the SQP's iterations and SLSQP's together.
  enum class Fault { kNone, kNaNObjective, kForcedStop };
  void setFault(Fault fault) { fault_ = fault; }
  void setTimeLimit(double seconds);

  /// Warm start for the next tick: U shifted one step earlier, last input repeated.
  static Eigen::VectorXd shifted(const Eigen::VectorXd& U);

  // Callbacks for NLopt on the scaled variables s (public for the C trampolines only).
  double objective(const double* s, double* grad);
  void constraints(double* result, const double* s, double* grad);

 private:
  void evaluate(const double* s);           // rollout, condense, cost, constraints at U(s), cached
  bool sqp(const Eigen::VectorXd& U_init);  // Gauss-Newton SQP into U_; true: converged
  bool elasticSqp(const Eigen::VectorXd& U_init);  // the same on the elastic NLP
  double elasticMerit(const Eigen::VectorXd& U);   // J + the penalty of every state row
  bool slsqp(const Eigen::VectorXd& U_init);       // NLopt into U_; false: it threw
  double merit(const Eigen::VectorXd& U, double nu, double* violation);  // cost + nu sum g+

  const MpcProblem& problem_;
  std::unique_ptr<nlopt::opt> opt_;
  Vector12 x0_;
  Vector6 d_ = Vector6::Zero();
  Eigen::VectorXd U_target_;  // inputTarget(refs_, k, d_) of every step (4N)
  Eigen::VectorXd X_target_;  // reference(refs_, k, d_) of every step (12N)
  Matrix12 terminal_weight_;  // problem_.terminalWeight() at refs_' last yaw
  Eigen::VectorXd refs_, U_, u_cached_, s_cached_, scale_;
  bool cache_valid_ = false;
  Trajectory traj_;
  Eigen::MatrixXd AA_, BB_;
  Eigen::VectorXd qe_, g_;
  double cost_ = 0.0;
  int evaluations_ = 0;
  NlpInfo info_;
  LocalQp sqp_qp_;
  QpSolver sqp_solver_;
  Eigen::VectorXd sqp_trial_;
  bool start_infeasible_ = false;                // the SQP's first subproblem had no solution
  ElasticQp elastic_qp_;                         // the elastic SQP's subproblems
  double time_limit_s_ = 0.0;                    // of one solve, SQP and SLSQP together
  std::chrono::steady_clock::time_point start_;  // of the current solve
  Fault fault_ = Fault::kNone;
};

}  // namespace npe
