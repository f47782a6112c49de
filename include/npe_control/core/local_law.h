/// @file local_law.h
/// A table element: the affine law of the local QP about an NLP solution (paper eqs. 8-10)
/// and what its validity checks need, and the builder that makes one (Alg. 2, line 3).
#pragma once

#include "npe_control/core/local_qp.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/qp_solver.h"

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include <cstdint>
#include <string>
#include <vector>

namespace npe {

/// Reference entries per step that enter theta: position (3), velocity (3), yaw. Roll,
/// pitch and rates of a reference are always 0 (doc/formulation.md "Local QP"), so they are
/// dropped from theta.
constexpr int kRefPerStep = 7;
/// Which state entries of a 12-vector reference enter theta, in order.
constexpr int kRefIndex[kRefPerStep] = {kPx, kPy, kPz, kVx, kVy, kVz, kYaw};

/// Where the disturbance entries start in theta for horizon N: after x0 (12) and the
/// references (7 N).
inline int thetaDisturbanceOffset(int horizon) { return kNx + kRefPerStep * horizon; }
/// Number of theta entries for horizon N: 12 + 7 N + 6.
inline int thetaSize(int horizon) { return thetaDisturbanceOffset(horizon) + kNd; }

/// theta = [x0 - x0* ; reduced (r - r*) ; d - d*] with yaw differences wrapped. No allocation.
void computeTheta(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                  const Vector6& d, const Vector12& x0_nominal,
                  const Eigen::Ref<const Eigen::VectorXd>& refs_nominal, const Vector6& d_nominal,
                  Eigen::Ref<Eigen::VectorXd> theta);

/// One learned local controller. Row indices refer to the local QP's rows (LocalQp).
/// Matrices are stored row-major where the query reads them row by row.
struct TableElement {
  using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  std::uint32_t id = 0;         ///< 1, 2, ... (0 is the intermediate controller)
  double last_used_s = 0.0;     ///< importance: time of last use [s] (LRU)
  Vector12 x0;                  ///< nominal initial state x0*
  Eigen::VectorXd refs;         ///< nominal references r* (12 N)
  Vector6 d = Vector6::Zero();  ///< nominal disturbance d* the NLP was solved for
  Eigen::VectorXd U;            ///< NLP solution U* (4 N)
  RowMatrix K;                  ///< Ubar = K theta + k (4N x ntheta)
  Eigen::VectorXd k;            ///< (4N), the local QP's solution at theta = 0 (about 0)
  std::vector<int> active;      ///< active rows a (independent), in the law's order
  RowMatrix L;                  ///< lam_a = L theta + l (na x ntheta)
  Eigen::VectorXd l;
  std::vector<int> inactive;  ///< all other rows, ascending (state rows come first)
  /// Slacks of the inactive STATE rows s = S theta + s0 (the first S.rows() entries of
  /// `inactive`). Input rows need no map: their slacks are the bounds minus U* + Ubar.
  RowMatrix S;
  Eigen::VectorXd s0;
  Eigen::VectorXd diag_h;  ///< diag of the local QP's Hessian (4N), scales the KKT test
  /// First input's rows (4 x 4N) of the local QP's inverse Hessian on the null space of the
  /// active rows, Z (Z' H Z)^-1 Z': ValidityChecker::control() subtracts newton * dL/dU of
  /// the nonlinear test, one Newton step on the NLP from the law's input (doc/formulation.md
  /// "Newton step").
  RowMatrix newton;

  /// Bound screening of the linear test (ValidityChecker::linearTest): a row of L or S whose
  /// value at an anchor theta_a, less its norm times |theta - theta_a|, clears its tolerance
  /// passes without being evaluated (Cauchy-Schwarz). A cache, not part of the law: sized by
  /// prepareScreening() (worker, or when a table file is loaded), updated by the query thread.
  struct Screening {
    Eigen::VectorXd lnorm, snorm;  ///< |L_i|_2, |S_i|_2
    Eigen::VectorXd theta;         ///< the anchor theta_a
    Eigen::VectorXd lam, slack;    ///< L theta_a + l, S theta_a + s0
    double theta_norm = 0.0;       ///< |theta_a|_2
    bool anchored = false;         ///< lam, slack hold the values at theta
  };
  mutable Screening screen;
  /// Computes the row norms and sizes the anchor (allocates; not on the query thread).
  void prepareScreening();
  bool screeningPrepared() const {
    return screen.lnorm.size() == L.rows() && screen.snorm.size() == S.rows() &&
           screen.theta.size() == K.cols();
  }

  int horizon() const { return static_cast<int>(U.size()) / kNu; }
  int thetaSize() const { return static_cast<int>(K.cols()); }
};

/// Outcome of building an element from an NLP solution.
enum class BuildStatus {
  kOk,
  kQpFailed,       ///< the local QP at theta = 0 was not solved
  kNotStationary,  ///< |Ubar(0)|_inf > accept_max_ubar: the NLP point is not a KKT point
  kSingular,       ///< the KKT system of the active rows could not be factorised
  kNonFinite,      ///< NaN/Inf in the law
};
const char* toString(BuildStatus status);

struct BuildInfo {
  BuildStatus status = BuildStatus::kOk;
  QpStatus qp_status = QpStatus::kOptimal;
  int qp_iterations = 0;
  int active_rows = 0;       ///< rows in the law
  int dropped_rows = 0;      ///< linearly dependent active rows dropped
  double ubar0_inf = 0.0;    ///< |Ubar(0)|_inf of the local QP
  double local_qp_ms = 0.0;  ///< building + solving the local QP [ms]
  double law_ms = 0.0;       ///< computing K, k, L, l, S, s0 [ms]
};

/// Makes table elements (worker thread; allocates). Not thread-safe.
class ElementBuilder {
 public:
  explicit ElementBuilder(const MpcProblem& problem);

  /// From an NLP solution U at (x0, refs, d): the local QP, its solution at theta = 0 with our
  /// QP solver, and the affine maps of its active set. Returns false (with info.status) if
  /// no element can be made. Never throws.
  bool build(const Vector12& x0, const Eigen::VectorXd& refs, const Vector6& d,
             const Eigen::VectorXd& U, TableElement& element, BuildInfo& info);

  /// Fault drills (tests only): an infeasible local QP (two contradicting input rows), or
  /// the QP's iteration limit (restored by setQpMaxIterations(settings value)).
  void setInjectInfeasible(bool on) { inject_infeasible_ = on; }
  void setQpMaxIterations(int iterations);

  const LocalQp& localQp() const { return qp_data_; }
  const QpSolver& qpSolver() const { return qp_; }

 private:
  const MpcProblem& problem_;
  LocalQp qp_data_;
  QpSolver qp_;
  bool inject_infeasible_ = false;
  // Workspaces of the law (build()), kept to avoid re-allocating them per element.
  Eigen::MatrixXd hrev_;             // P H P, P = reversal of the variable order
  Eigen::LLT<Eigen::MatrixXd> llt_;  // of hrev_
  TableElement::RowMatrix y_;        // Lr^-1 P h_theta, then P U (n x (ntheta + 1))
  Eigen::MatrixXd z_;                // Lr^-1 P Ga' (n x na)
  Eigen::MatrixXd m_;                // Ga H^-1 Ga' = z_' z_
  Eigen::LDLT<Eigen::MatrixXd> mf_;  // of m_
  Eigen::MatrixXd lam_;              // [L l]
  Eigen::MatrixXd newton_, nz_;      // TableElement::newton transposed, reversed; Z' of it
  Eigen::MatrixXd u_all_;            // [K k]
  Eigen::MatrixXd bbu_;              // BB [K k] on the constrained state entries
};

}  // namespace npe
