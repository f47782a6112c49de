/// @file validity.h
/// Whether a table element may be used at (x0, r) (Alg. 1 line 9; doc/formulation.md
/// "Validity"): the linear region test (paper eqs. 4, 5 on eq. 7), then the nonlinear KKT
/// test (eq. 11) on a rollout of the nonlinear model.
#pragma once

#include "npe_control/core/condensing.h"
#include "npe_control/core/local_law.h"
#include "npe_control/core/mpc_problem.h"

#include <Eigen/Core>

namespace npe {

/// Which test decided, in the order they run.
enum class CheckResult {
  kValid,
  kNegativeMultiplier,  ///< linear test: lam_a(theta) < -tol_dual
  kNegativeSlack,       ///< linear test: an inactive row's slack < -tol_primal
  kStationarity,        ///< nonlinear: |dL/du_i| > eps H_ii (u_max_i - u_min_i)
  kComplementarity,     ///< nonlinear: |lam_j g_j| > delta
  kInfeasibleRollout,   ///< nonlinear: rollout max g > tol_g
  kNonFinite,           ///< NaN in theta or the rollout
  kMismatch,            ///< element built for another horizon / theta size, or unprepared
};
const char* toString(CheckResult result);

/// Diagnostics of one check: which test decided and by how much.
struct KktReport {
  CheckResult result = CheckResult::kValid;
  int row = -1;        ///< offending row (local QP row index) or input entry
  double value = 0.0;  ///< the offending quantity (multiplier, slack, ratio, ...)
  /// max_i |dL/du_i| / (H_ii range_i), when test 2 ran. Above max(eps, near_eps), where it
  /// decides nothing more, nonlinearTest's is the max over the steps its backward pass
  /// reached (it stops there); nonlinearTestAt's is always complete.
  double stationarity = 0.0;
  double complementarity = 0.0;  ///< max_j |lam_j g_j|, when test 2 ran
  double max_g = 0.0;            ///< max g of the rollout, when test 2 ran
  /// Linear-test rejections: the distance |theta' - theta|_2 within which the rejecting
  /// quantity (affine in theta) still fails its test, (its deficit below the tolerance) /
  /// (its gradient's norm), shrunk for rounding; 0 if not known (ControllerTable's bounds).
  double reject_reach = 0.0;
};

/// |P (theta - a)|^2 for an anchor a (float, theta's layout for horizon N <= 30), P the
/// projection that removes the common translation of x0's position and every reference
/// position (the per-axis mean of those N + 1 entries of the difference), i.e. the squared
/// distance from theta to the nearest translate of a; rounded up: never below it, above by
/// at most 1.2e-13 |theta - a|^2. No tested quantity changes under that translation
/// (lawTheta), so each one's gradient g has g' d = g' P d and |g' d| <= |g| |P d| (the
/// linear test's bound screening). No allocation.
double translationFreeDistanceSquared(const float* a, const double* theta, int horizon);

/// Runs the checks with preallocated workspaces. Real-time safe: no allocation, no throw.
/// One instance per thread (query thread).
class ValidityChecker {
 public:
  explicit ValidityChecker(const MpcProblem& problem);

  /// Computes theta for `e` at (x0, refs, d) (refs: 12 N; d: the disturbance estimate).
  void theta(const TableElement& e, const Vector12& x0,
             const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d);
  /// Test 1 on the theta of the last theta() call. True if it passes. A quantity passes when
  /// it passes by more than its float law's deviation bound (TableElement::dev_*) plus a
  /// rounding margin: an accept is an accept of the double law's test.
  bool linearTest(const TableElement& e, KktReport& report);
  /// Test 2 on the theta of the last theta() call, from the actual x0 under the actual d.
  /// True if it passes.
  bool nonlinearTest(const TableElement& e, const Vector12& x0,
                     const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
                     KktReport& report);
  /// Test 2 of any law: the input sequence U (4N), the multipliers of every row (18N) and
  /// diag(H) (4N) given (tests: the double-precision law, DenseLaw); the multipliers of the
  /// elastic rows (ascending state rows, TableElement::elastic) are the rollout's. No
  /// allocation.
  bool nonlinearTestAt(const Eigen::VectorXd& U, const Eigen::VectorXd& lam_rows,
                       const Eigen::VectorXd& diag_h, const Vector12& x0,
                       const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
                       KktReport& report, const std::vector<int>* elastic = nullptr);
  /// theta, test 1, then test 2 if 1 passed. On success the command is control().
  bool check(const TableElement& e, const Vector12& x0,
             const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d, KktReport& report);

  /// u0 = u0* + K[0:4] theta + k[0:4] for the last theta() (paper eq. 10). If the last
  /// nonlinearTest() passed for `e` on this theta and validity.newton_step is on, less
  /// e.newton times that test's Lagrangian gradient dL/dU, clamped to the input bounds: one
  /// Newton step on the NLP from the law's input (doc/formulation.md "Newton step").
  Vector4 control(const TableElement& e) const;
  const Eigen::VectorXd& lastTheta() const { return theta_; }
  /// The law's inputs U* + Ubar(theta) over the horizon (4N) of the last nonlinearTest().
  const Eigen::VectorXd& lastInputs() const { return U_; }
  /// dL/dU (4N) of the last nonlinear test, the Newton step's gradient (tests); complete after
  /// nonlinearTestAt, or a nonlinearTest whose stationarity ratio is at most max(eps, near_eps).
  const Eigen::VectorXd& lastGradient() const { return grad_; }
  /// Ubar = K theta + k of `e` for the last theta() (4N; pinned inputs k_j). No allocation.
  const Eigen::VectorXd& inputDeviation(const TableElement& e);
  /// Multiplier and inactive state rows the last linearTest() evaluated (the others its
  /// screening cleared).
  int rowsEvaluated() const { return rows_evaluated_; }
  /// The gradient of state row `row`'s slack, as linearTest evaluates it (the float law:
  /// b - s (x_nom + z) with z by TableElement::lin from K's inputs), with respect to
  /// lawTheta(theta): lawThetaSize(N) entries into g. The slack is affine in lawTheta(theta),
  /// so one dot product evaluates it anywhere (ControllerTable's retest). A backward pass
  /// through the recursion up to the row's step, then its inputs' rows of K. No allocation.
  void slackGradient(const TableElement& e, int row, double* g);

 private:
  void updateTargets(const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d);
  // Ubar into ubar_ (ubar_valid_).
  void computeUbar(const TableElement& e);
  // The test on U_, lam_rows_ and diag_ (nonlinearTest, nonlinearTestAt). The backward pass
  // stops once the stationarity ratio exceeds give_up (>= eps: a rejection then, whatever
  // follows).
  bool kktTest(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
               KktReport& report, double give_up);

  const MpcProblem& problem_;
  const StateRowLayout layout_;
  const Eigen::Vector3d force_gain_;  // d v / d f_d per step and axis (forceGain())
  const Eigen::Vector3d decay_;       // dv+/dv per axis as the float law has it (layout_)
  // Step targets (MpcProblem::reference, inputTarget) of the (refs, d) they were made for.
  Eigen::VectorXd refs_cached_, x_target_, u_target_;
  Vector6 d_cached_ = Vector6::Zero();
  bool targets_valid_ = false;
  Eigen::VectorXd theta_, lam_, ubar_, U_, lam_rows_, diag_, kv_, z_;
  // The rows with a multiplier (lam_rows_ != 0 only there), ascending: the first lam_count_.
  std::vector<int> lam_nonzero_;
  int lam_count_ = 0;
  // The elastic rows of the law under test (ascending; in lam_nonzero_ too), or null.
  const std::vector<int>* elastic_ = nullptr;
  std::vector<char> row_elastic_;  // their mask over the state rows, during kktTest()
  // Merges the elastic rows into lam_nonzero_ (sorted, no allocation).
  void addElasticRows(const std::vector<int>* elastic);
  Eigen::VectorXd theta_law_;  // lawTheta(theta_), what K and L act on
  Eigen::VectorXd grad_;       // dL/dU of the last kktTest()
  // The element whose complete gradient (and Ubar) the last nonlinearTest() left for
  // theta_, or null.
  const TableElement* grad_of_ = nullptr;
  // The smallest slack of each input's and state entry's rows (the anchor's margins, made
  // if the element passes).
  Eigen::VectorXd slack_u_, slack_x_;
  bool ubar_valid_ = false;  // ubar_ = K theta + k for the current theta_ and element
  int rows_evaluated_ = 0;
  std::vector<char> pinned_, row_active_, input_screened_;          // of the element being checked
  std::vector<char> state_screened_;                                // its state entries' screening
  std::vector<Vector12, Eigen::aligned_allocator<Vector12>> xs_;    // rollout x[0..N]
  std::vector<RkStage, Eigen::aligned_allocator<RkStage>> stages_;  // RK4 stages of the rollout
  Eigen::VectorXd g_;
  Eigen::VectorXd slack_cu_;        // slackGradient: d slack / d Ubar (4N)
  std::vector<char> slack_pinned_;  // slackGradient: the element's pinned inputs
};

}  // namespace npe
