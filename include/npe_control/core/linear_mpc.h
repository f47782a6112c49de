/// @file linear_mpc.h
/// Soft-constrained linear MPC about hover (paper eqs. 12-13, doc/formulation.md
/// "Intermediate controller"). With horizon Nt = settings.intermediate.horizon it is NPE's
/// intermediate controller (Alg. 1 line 20); with horizon N = settings.model.horizon it is
/// the linear MPC baseline of the paper's Sect. IV.
#pragma once

#include "npe_control/core/model.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/qp_solver.h"
#include "npe_control/core/settings.h"

#include <Eigen/Core>

#include <vector>

namespace npe {

/// What happened in the last LinearMpc::compute().
struct LinearMpcInfo {
  QpStatus status = QpStatus::kInvalidInput;  ///< status of the QP (eq. 13)
  int iterations = 0;          ///< active-set changes of the QP (warm-start rows not counted)
  int active_rows = 0;         ///< active rows of the full QP at its solution
  int rounds = 0;              ///< QP solves of the row screening (1 unless a new bound binds)
  int soft_rows = 0;           ///< state rows given their slack pair in the last solve
  double slack_max = 0.0;      ///< max_i c_i: largest predicted bound violation [state units]
  bool fallback = false;       ///< true if the command is not the QP's (see compute())
  bool warm_started = false;   ///< a previous active set was given to the solver
  double solve_time_ms = 0.0;  ///< wall time of compute() [ms], steady clock
};

/// Linear MPC about hover at the current yaw and position, with soft state bounds
/// (paper eq. 12, condensed to eq. 13 with the terminal cost Pf and the linear slack
/// penalty of doc/formulation.md "Intermediate controller"):
///
///     min  sum_k 1/2 e[k+1]' W[k+1] e[k+1] + 1/2 ubar[k]' R ubar[k]  + 1/2 c'Pc + rho 1'c
///     s.t. xbar[k+1] = A_h xbar[k] + B_h ubar[k],  Gs xbar[k+1] - c[k] <= gs,  c >= 0,
///          u_min <= u_h + ubar[k] <= u_max,        k = 0 .. horizon-1,
///
/// W = Q, and Q + Pf at the last step; P = slack_quadratic * I, rho = slack_linear.
///
/// Rotation trick: hover is an equilibrium at every position and yaw, and the dynamics are
/// invariant under a translation and a rotation about world z (the inputs are body-frame),
/// so the linearisation at hover at yaw psi0 is the yaw-0 linearisation in a frame
/// translated to p0 and yawed by psi0. x0 and the references are expressed in that frame,
/// and the QP's Hessian (which requires Q and Pf to be invariant under that rotation, i.e.
/// equal x and y weights; checked in the constructor) is built and factorised once.
/// Per tick only the gradient, the right-hand side and the rows of the world-axis
/// horizontal velocity bounds (which do rotate with psi0) change.
///
/// Decision variables z = [Ubar (4H) ; c (10H)], H = horizon. Rows of the QP, in order:
///   [0, 10H)   state rows  Gs X(Ubar) - c <= gs   (k-major, MpcProblem::stateRows() order)
///   [10H, 20H) -c <= 0
///   [20H, 24H) Ubar <= U_max - U_h
///   [24H, 28H) -Ubar <= U_h - U_min
///
/// Row screening (exact, an implementation detail): most state rows are satisfied with
/// zero slack, yet each would cost the dual active-set method one row addition (its
/// -c_i <= 0) per tick. So the solver is given only the rows of a soft set S (those
/// binding at the last tick, plus any found violated) and the input rows; if its solution
/// satisfies every state row outside S, setting c_i = 0 with multipliers (0, rho) there
/// completes it to the unique optimum of the full QP above (KKT conditions hold exactly).
/// Otherwise the violated rows join S and the QP is solved again, warm (info().rounds).
/// The slacks of S are packed into consecutive variables, so while |S| <= 2H a solver with
/// 4H + 2H variables is used instead of 14H (the dual method's cost per row is quadratic in
/// the variables); both solvers are factorised once in the constructor.
/// qpSolution() and qpMultipliers() are those of the full QP.
///
/// Thread rules: construct on any thread (allocates, may throw). compute() and the
/// accessors are real-time safe (no allocation, no exception, no lock) but not
/// thread-safe: one instance per thread (NPE's query thread owns its instance).
class LinearMpc {
 public:
  /// @param settings validated controller settings (weights, bounds, intermediate.*, qp.*)
  /// @param horizon prediction steps H >= 1 (settings.intermediate.horizon for the
  ///        intermediate controller, settings.model.horizon for the LMPC baseline).
  /// @throws std::invalid_argument if horizon < 1 or the x and y weights of Q differ (the
  ///         rotation trick would be wrong); std::runtime_error if the Hessian is not
  ///         positive definite. Setup time only.
  LinearMpc(const NpeSettings& settings, int horizon);

  /// One control tick (paper eq. 13, warm-started from the previous tick's active set).
  /// @param x0 measured state [p v xi w] (world frame, ZYX Euler angles).
  /// @param refs references r1..rH (at least 12 * horizon entries; more are ignored, so the
  ///        full NLP-horizon reference may be passed). Yaw entries may be any angle.
  /// @param u [out] command [F tau_x tau_y tau_z] [N, N m]: always finite and within
  ///        [u_min, u_max]. If the input is non-finite or too short, or the QP status is not
  ///        optimal, it is the fallback: the unconstrained MPC solution clamped to the input
  ///        bounds if that is finite, else hover thrust with zero moments (info().fallback).
  /// @param d disturbance estimate [world force; body torque] (model.h), held over the
  ///        horizon: the linear model is affine in it (x+ = A x + B u + Bd d), and the cost is
  ///        about the step targets (MpcProblem::stepTarget: the tilt and the vertical force
  ///        that follow the reference's acceleration against d).
  /// @return true if u is the QP's optimal solution, false if the fallback was used.
  /// Real-time safe: never allocates, never throws.
  bool compute(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs, Vector4& u,
               const Vector6& d = Vector6::Zero());

  /// Forget the warm start and the soft set S (the next tick starts cold). Real-time safe.
  void reset();
  /// Enable or disable warm starts (enabled by default; for tests and benchmarks).
  void setWarmStart(bool enabled) { warm_start_enabled_ = enabled; }

  /// The inputs of the last compute()'s plan over n >= 1 steps (U has 4n entries): u_h + Ubar
  /// for the first H steps (the QP's thrust, without the tilt compensation), the last one
  /// repeated beyond H; hover if the last compute() fell back. Real-time safe.
  void plannedInputs(Eigen::Ref<Eigen::VectorXd> U) const;
  /// Predicted states x1..xH of the last compute() in world frame (12H), from the QP
  /// solution on the linear model. No allocation; any thread that owns the instance.
  void predictedStates(Eigen::Ref<Eigen::VectorXd> X) const;

  const LinearMpcInfo& info() const { return info_; }
  int horizon() const { return horizon_; }
  const MpcProblem& problem() const { return problem_; }
  /// The full QP of the last compute() (min 1/2 z'Hz + h'z, G z <= g, all 28H rows), its
  /// solution z = [Ubar ; c] (14H) and multipliers (28H), for tests and diagnostics. Valid
  /// after a compute() that returned true.
  const Eigen::MatrixXd& qpHessian() const { return H_; }
  const Eigen::VectorXd& qpGradient() const { return h_; }
  const Eigen::MatrixXd& qpRows() const { return G_; }
  const Eigen::VectorXd& qpRhs() const { return g_; }
  const Eigen::VectorXd& qpSolution() const { return z_; }
  const Eigen::VectorXd& qpMultipliers() const { return lambda_; }

 private:
  void buildRotatingRows(double cos_yaw, double sin_yaw);
  void fallback(Vector4& u, bool input_finite);
  int buildSubproblem();  // fills Gsub_, gsub_ from S; returns its row count
  void reconstruct();     // full-QP z_, lambda_ from the subproblem's solution
  void clearWarmStart();

  MpcProblem problem_;
  int horizon_;
  int nu_, nc_, nz_, m_;  // 4H, 10H, 14H, 28H
  double rho_;
  Vector4 u_min_, u_max_, u_hover_;

  // Constant prediction and cost data (rotated frame, yaw 0).
  Eigen::MatrixXd AA_;     // 12H x 12
  Eigen::MatrixXd BB_;     // 12H x 4H
  Eigen::MatrixXd DD_;     // 12H x 6: dX/dd
  Eigen::MatrixXd M_;      // BB' QQ (4H x 12H): h_u = M (AA xbar0 - rbar)
  Eigen::MatrixXd Hinv0_;  // first 4 rows of (BB' QQ BB + RR)^-1, for the fallback

  // Full QP (H, constant rows and constant right-hand sides filled once).
  Eigen::MatrixXd H_, G_;
  Eigen::VectorXd h_, g_;
  Eigen::VectorXd z_, lambda_;  // its solution and multipliers
  // Screened subproblem: variables [Ubar ; one slot per row of S]; rows: input rows first
  // (constant), then S's state rows, then their slack bounds. Two solvers, both factorised
  // once: small_ with 2H slots (the usual case), full_ with 10H; solver_ is the last used.
  int slots_small_;
  QpSolver small_, full_;
  QpSolver* solver_ = nullptr;
  Eigen::MatrixXd Gsub_;
  Eigen::VectorXd gsub_, hsub_;
  std::vector<int> slot_of_;  // slack slot of each state row, -1 if not in S
  std::vector<int> sub_to_full_, full_to_sub_;
  std::vector<char> in_soft_;  // S, per state row

  // Per-tick workspaces.
  Eigen::VectorXd xbar0_, rbar_, xfree_, err_;
  Eigen::VectorXd u_target_;  // step input targets less hover (4H)
  Eigen::Vector3d p0_ = Eigen::Vector3d::Zero();
  double yaw0_ = 0.0, cos0_ = 1.0, sin0_ = 0.0;
  std::vector<int> warm_full_, warm_sub_;  // active set, full and subproblem numbering
  bool warm_start_enabled_ = true;
  bool have_solution_ = false;
  LinearMpcInfo info_;
};

}  // namespace npe
