/// @file qp_solver.h
/// Dense active-set solver for strictly convex QPs with inequality rows:
///
///     min 1/2 z'Hz + h'z   s.t.  G z <= g
///
/// Used for the local QP (paper eq. 7), the intermediate controller (paper eq. 13) and
/// the linear MPC baseline. No QP library: our own implementation of the dual method of
/// Goldfarb and Idnani (1983), the algorithm of quadprog / eiquadprog (doc/formulation.md
/// "Local QP").
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include <vector>

namespace npe {

/// Outcome of QpSolver::solve(). Never an exception.
enum class QpStatus {
  kOptimal,         ///< KKT conditions hold to the tolerance
  kInfeasible,      ///< no z satisfies G z <= g (detected by the dual method)
  kMaxIterations,   ///< iteration limit reached; solution() is the last iterate
  kNotConvex,       ///< H is not positive definite (Cholesky failed)
  kNumericalError,  ///< non-finite data or a breakdown in the factorisation updates
  kInvalidInput,    ///< dimensions do not match the sizes the solver was built for
};

/// Short lowercase name ("optimal", "infeasible", ...).
const char* toString(QpStatus status);

/// Tunables of the solver, also NpeSettings::qp (config `qp:`, whose defaults differ: 500
/// iterations). Units: those of the problem data.
struct QpSettings {
  int max_iterations = 1000;  ///< upper bound on active-set changes, >= 1
  /// Relative feasibility / dual sign tolerance, > 0. Row i counts as violated when
  /// g_i - G_i z < -tolerance * max(1, |G_i|_2 * (1 + |z|_inf)).
  double tolerance = 1e-9;
};

/// What happened in the last solve (osqp's OSQPInfo style).
struct QpInfo {
  QpStatus status = QpStatus::kInvalidInput;
  /// Number of active-set changes (adds + drops). Rows of a warm start that are added
  /// before the iteration starts are not counted; drops they cause are.
  int iterations = 0;
  double objective = 0.0;     ///< 1/2 z'Hz + h'z at the returned z
  double stationarity = 0.0;  ///< |H z + h + G' lambda|_inf
  double primal = 0.0;        ///< max(0, max_i (G z - g)_i)
  /// max(0, -min_k u_k) over the active rows' multipliers u as the iteration computed them.
  /// multipliers() clips them at 0, so this is the dual infeasibility the clip hid:
  /// round-off (~1e-12 relative) at a solution, larger after kMaxIterations or a breakdown.
  double dual = 0.0;
  double complementarity = 0.0;  ///< max_i |lambda_i (G z - g)_i|
  double solve_time_us = 0.0;    ///< wall time of solve(), steady clock
};

/// Dense dual active-set QP solver (Goldfarb-Idnani family).
///
/// H = L L' (Cholesky), J = L^-T Q with Q' L^-1 N = [R; 0] for the active normals N.
/// Adding a row is one Householder reflection on the trailing columns of J. While no row
/// has been dropped and at most n/3 rows are active, J is kept in product form, L^-T times
/// the stored reflections, and applied to vectors; this is the usual case of a warm start
/// from the previous active set, which then never forms J. A drop (Givens rotations on R
/// and J), or more active rows, forms J explicitly and updates it in place (solve() with
/// fewer than 24 variables forms it at the first add: its triangular solves are serial
/// and J is cheap there); warm rows with a negative multiplier are removed by re-adding
/// the rows after them. A problem whose unconstrained minimiser is feasible costs one
/// Cholesky.
///
/// Real-time rules: the constructor and resize() allocate; solve(), solveFactorized()
/// and the accessors do not allocate and do not throw once the solver is sized. Not
/// thread-safe: one instance per thread.
class QpSolver {
 public:
  /// @param n number of variables (> 0), @param m maximum number of inequality rows (>= 0)
  QpSolver(int n, int m, const QpSettings& settings = QpSettings());

  /// Re-size the workspaces (allocates). Not real-time safe. Forgets factorize().
  void resize(int n, int m);

  /// Replace the settings (no allocation).
  void setSettings(const QpSettings& settings) { settings_ = settings; }

  /// Solve with a fresh factorisation of H (only its lower triangle is factorised; the
  /// whole of H must be finite and is used for the reported objective and residuals).
  /// @param warm_start optional list of row indices believed active at the solution
  ///        (e.g. the previous activeSet()); rows are added first, out-of-range, repeated
  ///        or dependent ones are skipped, rows whose multiplier comes out negative are
  ///        dropped again, then the normal iteration continues. nullptr or empty = cold.
  ///        From the optimal active set the solve takes 0 iterations.
  QpStatus solve(const Eigen::Ref<const Eigen::MatrixXd>& H,
                 const Eigen::Ref<const Eigen::VectorXd>& h,
                 const Eigen::Ref<const Eigen::MatrixXd>& G,
                 const Eigen::Ref<const Eigen::VectorXd>& g,
                 const std::vector<int>* warm_start = nullptr);

  /// Factorise H once (e.g. the intermediate controller's constant Hessian) so that
  /// solveFactorized() can skip the Cholesky and the inversion. Returns false if H is not
  /// positive definite, not finite or not n x n. Not real-time critical, but does not allocate.
  bool factorize(const Eigen::Ref<const Eigen::MatrixXd>& H);

  /// Solve with the H given to the last successful factorize() (kInvalidInput if none).
  QpStatus solveFactorized(const Eigen::Ref<const Eigen::VectorXd>& h,
                           const Eigen::Ref<const Eigen::MatrixXd>& G,
                           const Eigen::Ref<const Eigen::VectorXd>& g,
                           const std::vector<int>* warm_start = nullptr);

  /// Solution z of the last solve (size n).
  const Eigen::VectorXd& solution() const { return z_; }
  /// Multipliers of all rows of the last solve (size = rows of the last G, 0 for inactive
  /// rows). A view into a workspace of size maxRows(), so that a varying row count never
  /// reallocates; copy it if it must outlive the next solve.
  Eigen::Ref<const Eigen::VectorXd> multipliers() const { return lambda_.head(m_used_); }
  /// Indices of the active rows at the solution, in the order they were added.
  const std::vector<int>& activeSet() const { return active_; }
  const QpInfo& info() const { return info_; }
  const QpSettings& settings() const { return settings_; }
  int numVariables() const { return n_; }
  int maxRows() const { return m_max_; }

 private:
  enum class JSource { kFromL, kFromFactorized };

  QpStatus run(const Eigen::Ref<const Eigen::MatrixXd>& H, const Eigen::MatrixXd& L, JSource jsrc,
               const Eigen::Ref<const Eigen::VectorXd>& h,
               const Eigen::Ref<const Eigen::MatrixXd>& G,
               const Eigen::Ref<const Eigen::VectorXd>& g, const std::vector<int>* warm_start);
  bool checkSizes(const Eigen::Ref<const Eigen::VectorXd>& h,
                  const Eigen::Ref<const Eigen::MatrixXd>& G,
                  const Eigen::Ref<const Eigen::VectorXd>& g) const;
  double rowNorm(const Eigen::Ref<const Eigen::MatrixXd>& G, int i);
  bool productFormPays(int q) const;
  void applyJt(const Eigen::VectorXd& x, Eigen::VectorXd& out, int q) const;
  void applyJ(Eigen::VectorXd& y, Eigen::VectorXd& out, int q);
  void materializeJ(int q);
  void addConstraint(int q, double d2_norm);
  void primalStep(int q);
  void dropConstraint(int& q, int k);
  int dropWarmRow(int& q, int k, const Eigen::Ref<const Eigen::MatrixXd>& G);
  void computeKktPoint(int q, const Eigen::Ref<const Eigen::VectorXd>& h,
                       const Eigen::Ref<const Eigen::VectorXd>& g);
  void reportEarlyExit(QpStatus status, Eigen::Index rows);
  void finish(QpStatus status, int q, int iterations, const Eigen::Ref<const Eigen::MatrixXd>& H,
              const Eigen::Ref<const Eigen::VectorXd>& h,
              const Eigen::Ref<const Eigen::MatrixXd>& G,
              const Eigen::Ref<const Eigen::VectorXd>& g, bool slack_current);

  QpSettings settings_;
  int n_ = 0;
  int m_max_ = 0;
  int m_used_ = 0;
  Eigen::VectorXd z_;
  Eigen::VectorXd lambda_;   // size m_max_, head(m_used_) is reported
  std::vector<int> active_;  // capacity n_
  QpInfo info_;
  // Workspaces (all sized in resize()).
  Eigen::MatrixXd L_;      // Cholesky factor of the H of solve(), lower triangle
  Eigen::MatrixXd Lt_;     // L_' (upper), for column sweeps of L^-T; copied when first needed
  Eigen::VectorXd dinv_;   // 1 / diag(L_)
  Eigen::MatrixXd Lf_;     // Cholesky factor of the H of factorize()
  Eigen::MatrixXd Hf_;     // H of factorize(), for the objective and residuals
  Eigen::MatrixXd J0f_;    // L^-T of factorize()
  Eigen::MatrixXd Linvf_;  // L^-1 of factorize() (J0f_'), for J' x by columns
  Eigen::MatrixXd J_;      // L^-T Q of the current active set, when j_explicit_
  Eigen::MatrixXd V_;      // Householder vectors of the product form (column j: rows j..)
  Eigen::VectorXd beta_;   // their scales (0: identity)
  Eigen::MatrixXd R_;      // upper-triangular factor of the active normals, q x q used
  Eigen::VectorXd d_, zstep_, rstep_, u_, np_, w_, v_, s_, rownorm_;
  std::vector<int> act_idx_;                // active rows, then the candidate (size n_ + 1)
  std::vector<char> is_active_;             // size m_max_
  const Eigen::MatrixXd* L_cur_ = nullptr;  // L of the running solve
  JSource jsrc_ = JSource::kFromL;
  bool lt_ready_ = false;
  bool j_explicit_ = false;  // J_ formed; otherwise J = L^-T P_0 .. P_{q-1} (product form)
  bool ran_ = false;
  bool factorized_ = false;
};

}  // namespace npe
