/// @file local_law.h
/// A table element: the affine law of the local QP about an NLP solution (paper eqs. 8-10)
/// and what its validity checks need, and the builder that makes one (Alg. 2, line 3).
#pragma once

#include "npe_control/core/local_qp.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/qp_solver.h"

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include <cstddef>
#include <cstdint>
#include <cstring>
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

/// The law's theta, what K and L act on: theta without x0's position (its first
/// kLawThetaOffset entries), each reference position less x0's. No tested quantity and no
/// input changes when x0's position and every reference position move by the same vector
/// (no position in the model's dynamics nor in the state rows, and the cost reads p - r), so
/// the columns of x0's position are minus the sums of the reference positions' columns, and
/// K theta is K~ lawTheta(theta) with K~ the other columns of K (in exact arithmetic).
constexpr int kLawThetaOffset = 3;
inline int lawThetaSize(int horizon) { return thetaSize(horizon) - kLawThetaOffset; }
/// out = lawTheta(theta): lawThetaSize(N) entries from theta's thetaSize(N). No allocation.
void lawTheta(const double* theta, int horizon, double* out);
/// The gradient in theta of a row of K or L (lawThetaSize(N) floats): thetaSize(N) doubles,
/// x0's position entries minus the sums of the reference positions'. No allocation.
void expandLawRow(const float* row, int horizon, double* out);
/// |expandLawRow(row)|_2, in double. No allocation.
double lawRowNorm(const float* row, int horizon);

/// theta = [x0 - x0* ; reduced (r - r*) ; d - d*] with yaw differences wrapped: refs are the
/// full references (12 N), refs_nominal the reduced ones r* (7 N, TableElement::refs). No
/// allocation.
void computeTheta(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                  const Vector6& d, const Vector12& x0_nominal,
                  const Eigen::Ref<const Eigen::VectorXd>& refs_nominal, const Vector6& d_nominal,
                  Eigen::Ref<Eigen::VectorXd> theta);

/// Full references (12 N, zeros but for the kRefIndex entries) from reduced ones (7 N, as
/// TableElement::refs). Allocates.
Eigen::VectorXd expandRefs(const Eigen::VectorXd& reduced);

/// The state rows (MpcProblem::stateRows) bound velocities, roll and pitch. With no position
/// in the model's dynamics, those evolve with the 9 entries kVx..kWz alone (v, roll, pitch,
/// yaw, w), and an element's slack map is a recursion over these (TableElement::lin).
constexpr int kLinFirst = kVx;
constexpr int kLinStates = kNx - kVx;
/// Floats per step of TableElement::lin: the blocks of the step's A and B on the 9 entries
/// that vary with the state, row-major, every other block zero or constant:
///   [0, 30)   v rows (3):     d/d[roll pitch yaw] (3), d/dw (3), d/du (4)
///   [30, 54)  euler rows (3): d/d[roll pitch] (2), d/dw (3), d/dtau (3)
///   [54, 72)  w rows (3):     d/dw (3), d/dtau (3)
/// (thrust moves neither attitude nor rates; p moves nothing; v moves p and, through the
/// linear drag, its own axis alone, by the same factor at every state:
/// StateRowLayout::velocity_decay, 1 without drag; the attitude's rate does not depend on
/// the yaw: d[roll pitch yaw]+/d yaw = (0, 0, 1)).
constexpr int kLinFloatsPerStep = 72;

/// d v[k+1] / d f_d per axis of a step (the velocity rows of QuadrotorModel::
/// disturbanceJacobian: dt / m without drag), the force disturbance's gain in the state
/// rows' recursion (TableElement::lin).
Eigen::Vector3d forceGain(const QuadrotorModel& model);

/// Which state entries the state rows bound: `entries()` distinct entries (state indices in
/// order of first appearance in MpcProblem::stateRows) and each row's entry. An element
/// keeps one value per entry and step; the two rows of an entry (upper, lower bound) share it.
/// Also the model's constant blocks of the state rows' recursion (TableElement::lin).
/// Throws std::invalid_argument if a row bounds an entry below kLinFirst.
struct StateRowLayout {
  explicit StateRowLayout(const MpcProblem& problem);
  int entries() const { return static_cast<int>(entry_state.size()); }
  int num_state_rows = 0;        ///< MpcProblem::numStateRows
  std::vector<int> entry_state;  ///< state index of each entry (each in [kLinFirst, kNx))
  std::vector<int> row_entry;    ///< entry of each row of a step (size rowsPerStep)
  /// dv+/dv per axis of a step (the drag's decay over the step's RK4 stages): the same at
  /// every state, as the drag is linear in v and nothing else in v's rate reads v.
  Eigen::Vector3d velocity_decay = Eigen::Vector3d::Ones();
  /// velocity_decay as the float law applies it (rounded to float).
  Eigen::Vector3d velocity_decay_float = Eigen::Vector3d::Ones();
};

/// bfloat16: a float's upper 16 bits (8 significant bits), the screening cache's format
/// (TableElement::Screening). bf16Up(x) >= x, bf16Down(x) <= x; fromBf16 is exact.
/// Inline, both: the validity test's anchoring rounds every margin of a passing element (~90
/// per tick on a fast flight) with bf16Down.
inline std::uint16_t bf16Up(float x) {
  std::uint32_t bits;
  std::memcpy(&bits, &x, sizeof(bits));
  const std::uint16_t h = static_cast<std::uint16_t>(bits >> 16);
  // Truncation moves towards 0: one step away from it for a positive x that was cut.
  return (bits & 0xFFFFu) != 0 && !(x < 0.0f) ? static_cast<std::uint16_t>(h + 1) : h;
}
inline std::uint16_t bf16Down(float x) {
  std::uint32_t bits;
  std::memcpy(&bits, &x, sizeof(bits));
  const std::uint16_t h = static_cast<std::uint16_t>(bits >> 16);
  // Truncation moves towards 0: one step away from it for a negative x that was cut.
  return (bits & 0xFFFFu) != 0 && x < 0.0f ? static_cast<std::uint16_t>(h + 1) : h;
}
inline double fromBf16(std::uint16_t h) {
  const std::uint32_t bits = static_cast<std::uint32_t>(h) << 16;
  float f;
  std::memcpy(&f, &bits, sizeof(f));
  return f;
}
using VectorBf16 = Eigen::Matrix<std::uint16_t, Eigen::Dynamic, 1>;

using Matrix9 = Eigen::Matrix<double, kLinStates, kLinStates>;
using Matrix9x4 = Eigen::Matrix<double, kLinStates, kNu>;

/// One learned local controller, stored compactly (doc/formulation.md "Table": 20.3-23.9 kB
/// at N = 10 instead of 106 kB). The law's matrices K, L and the state rows' linearisation
/// are stored in float; the checks evaluate them in double. Each tested quantity (a
/// multiplier, an input, a state entry) comes with a bound on how far its float law can be
/// from the law in double precision that the builder computed (dev_*): the linear test
/// takes a row as passed only when it passes by more than that bound, so it never accepts
/// where the double law's test rejects (doc/formulation.md "Validity").
struct TableElement {
  using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using RowMatrixF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  std::uint32_t id = 0;         ///< 1, 2, ... (0 is the intermediate controller)
  double last_used_s = 0.0;     ///< importance: time of last use [s] (LRU)
  Vector12 x0;                  ///< nominal initial state x0*
  Vector6 d = Vector6::Zero();  ///< nominal disturbance d* the NLP was solved for
  /// Nominal references r*, the entries theta reads (kRefIndex, 7 per step: 7 N); the others
  /// (roll, pitch, rates) are 0 in every reference (nominalRefs()).
  Eigen::VectorXd refs;
  Eigen::VectorXd U;  ///< NLP solution U* (4 N)
  /// Active rows a (independent), in the law's order. An input with an active bound row is
  /// pinned: Ubar_j = k_j for every theta (its row of K is zero), so K has no row for it.
  std::vector<int> active;
  /// Elastic rows (NlpStatus::kElastic), ascending: the state rows the elastic NLP's solution
  /// violates. They are no rows of the law but the penalty rho c + eps c^2 / 2 of their
  /// violation c in its cost (NlpSettings::elastic_*), so the law holds while they stay
  /// violated: the linear test does not test them, the nonlinear test gives each the
  /// multiplier rho + eps c of the rollout's c and takes a satisfied one (c < 0) as a
  /// complementarity error rho |c| (doc/formulation.md "Elastic rows"). Empty for a solution
  /// of the NLP itself.
  std::vector<int> elastic;
  /// Ubar = K lawTheta(theta) + k on the free inputs, in input order (free x lawThetaSize).
  RowMatrixF K;
  Eigen::VectorXd k;  ///< (4N), the local QP's solution at theta = 0 (about 0)
  RowMatrixF L;       ///< lam_a = L lawTheta(theta) + l (na x lawThetaSize)
  Eigen::VectorXd l;
  /// The state rows' slacks: with the linearisation A[k], B[k] along the NLP's trajectory
  /// (kLinFloatsPerStep per step), z[0] = theta's x0 entries kLinFirst.., and
  /// z[k+1] = A[k] z[k] + B[k] (Ubar[k] + (0, tau_d)) + Bf (f_d, 0, 0) (the disturbance
  /// entries of theta; Bf = diag of dv+/df_d, forceGain()), entry e of step k + 1 is
  /// x_nom + z[k+1][e] and the slack of a row
  /// with bound b and sign s is b - s (x_nom + z). Only the inactive rows are tested.
  Eigen::VectorXf lin;     ///< kLinFloatsPerStep N
  Eigen::VectorXf x_nom;   ///< the NLP trajectory's entries x*[k+1] (entries N, step-major)
  Eigen::VectorXf diag_h;  ///< diag of the local QP's Hessian (4N), rounded down; KKT scale
  /// |float law - double law| <= dev |(theta, 1)|_2 for: lam_i (dev_l, na), Ubar_j (dev_u,
  /// 4N) and entry values x_nom + z (dev_x, entries N). Rounded up.
  Eigen::VectorXf dev_l, dev_u, dev_x;
  /// First input's rows (4 x 4N) of the local QP's inverse Hessian on the null space of the
  /// active rows, Z (Z' H Z)^-1 Z', in float: ValidityChecker::control() subtracts newton *
  /// dL/dU of the nonlinear test (in double), one Newton step on the NLP from the law's input
  /// (doc/formulation.md "Newton step"). It decides no accept or reject, so it needs no
  /// deviation bound: its rounding only moves the command (by about 1e-7 of the step).
  RowMatrixF newton;

  /// Bound screening of the linear test (ValidityChecker::linearTest): a tested quantity
  /// (multiplier, input, state entry) whose margin at an anchor theta_a, less its gradient's
  /// norm times |theta - theta_a| (and its deviation bound), still clears its tolerance
  /// passes without being evaluated (Cauchy-Schwarz). A cache, not part of the law: sized by
  /// prepareScreening() (worker, or when a table file is loaded), updated by the query thread.
  /// The norms and margins are bfloat16 (bf16Up, bf16Down): a bound 0.4 % looser decides
  /// nothing, it only clears a quantity a little later, at half the bytes.
  struct Screening {
    VectorBf16 lnorm, unorm, xnorm;  ///< gradient norms of lam, Ubar, entries (rounded up)
    Eigen::VectorXf theta;           ///< the anchor theta_a
    double theta_offset = 0.0;       ///< >= |theta the margins below belong to - theta_a|
    double theta_norm = 0.0;         ///< |theta_a|_2
    /// Margins there, each less a rounding allowance and rounded down: lam (na); the smaller
    /// slack of each input's bounds (4N); of each entry's inactive rows (entries N; the
    /// largest float if both rows are active).
    VectorBf16 lam, ubar, x;
    bool anchored = false;  ///< the margins belong to a theta near theta_a
  };
  mutable Screening screen;
  /// Computes the gradient norms (in theta: lawRowNorm) and sizes the anchor (allocates; not
  /// on the query thread).
  void prepareScreening(const MpcProblem& problem);
  bool screeningPrepared() const {
    return screen.lnorm.size() == L.rows() && screen.unorm.size() == k.size() &&
           screen.xnorm.size() == x_nom.size() && screen.theta.size() == thetaSize() &&
           screen.lam.size() == L.rows() && screen.ubar.size() == k.size() &&
           screen.x.size() == x_nom.size();
  }

  /// Whether the screening's gradient norms are finite.
  bool screeningFinite() const;

  /// r* as full references (12 N, zeros but for the kRefIndex entries). Allocates.
  Eigen::VectorXd nominalRefs() const;
  int horizon() const { return static_cast<int>(U.size()) / kNu; }
  int thetaSize() const { return static_cast<int>(K.cols()) + kLawThetaOffset; }
  /// Bytes this element occupies: the object and its heap arrays (without the allocator's
  /// own overhead). 20.3 kB at N = 10, plus 360 per active state row and 20 per active input
  /// row.
  std::size_t bytes() const;
};

/// The law in double precision as ElementBuilder::build computes it, in the dense form
/// elements had up to table file version 3: the tests' reference for the checks
/// (test/common/reference_checks.h). Slacks of the
/// inactive state rows s = S theta + s0 (the first S.rows() entries of `inactive`); the
/// Newton rows in double.
struct DenseLaw {
  TableElement::RowMatrix K;  ///< 4N x ntheta
  Eigen::VectorXd k;
  TableElement::RowMatrix L;
  Eigen::VectorXd l;
  std::vector<int> active, inactive;  ///< inactive: all other rows but the elastic, ascending
  std::vector<int> elastic;           ///< TableElement::elastic
  TableElement::RowMatrix S;
  Eigen::VectorXd s0;
  Eigen::VectorXd diag_h;
  TableElement::RowMatrix newton;  ///< 4 x 4N (TableElement::newton)
};

/// Outcome of building an element from an NLP solution.
enum class BuildStatus {
  kOk,
  kQpFailed,        ///< the local QP at theta = 0 (regionActiveSet: at theta) was not solved
  kNotStationary,   ///< |Ubar(0)|_inf > accept_max_ubar: the NLP point is not a KKT point
  kSingular,        ///< the KKT system of the active rows could not be factorised
  kNonFinite,       ///< NaN/Inf in the law (regionActiveSet: theta not finite or misfit)
  kModelStructure,  ///< the model's v, attitude or rates depend on the position (unsupported)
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
  double law_ms = 0.0;       ///< computing the law and its float form [ms]
};

/// Makes table elements (worker thread; allocates). Not thread-safe.
class ElementBuilder {
 public:
  explicit ElementBuilder(const MpcProblem& problem);

  /// From an NLP solution U at (x0, refs, d): the local QP, its solution at theta = 0 with our
  /// QP solver, and the affine maps of its active set. Returns false (with info.status) if
  /// no element can be made. With `dense`, also the law in double precision (tests). With
  /// `prebuilt`, the local QP already built about exactly these (x0, refs, d, U) on the same
  /// problem (NlpSolver::localQpAtSolution) instead of building it again. With
  /// `active_set`, the law of that active set (another critical region of the local QP, from
  /// regionActiveSet(), or an element's own TableElement::active) instead of the one of the
  /// QP's solution at theta = 0; |Ubar(0)| is then not tested (it is that law's offset k).
  /// With `elastic_set` (ascending state rows, from regionActiveSet()), those elastic rows
  /// instead of the rows the point violates. Never throws.
  bool build(const Vector12& x0, const Eigen::VectorXd& refs, const Vector6& d,
             const Eigen::VectorXd& U, TableElement& element, BuildInfo& info,
             DenseLaw* dense = nullptr, const LocalQp* prebuilt = nullptr,
             const std::vector<int>* active_set = nullptr,
             const std::vector<int>* elastic_set = nullptr);

  /// The active set of the local QP about (x0, refs, d, U) at `theta` (thetaSize(N)): of the
  /// critical region that holds theta (doc/formulation.md "Neighbouring regions"). The
  /// local QP stays in localQp() for build(..., &localQp(), &active). False (info.status,
  /// info.qp_status) if theta is not finite or of the wrong size, or the QP is not solved.
  /// With nlp.elastic, where the point violates state rows or the QP's rows cannot hold at
  /// theta, the region of the QP with soft state rows (ElasticQp): its elastic rows into
  /// `elastic` (if given; else such a region is refused), for build(..., &active, elastic).
  bool regionActiveSet(const Vector12& x0, const Eigen::VectorXd& refs, const Vector6& d,
                       const Eigen::VectorXd& U, const Eigen::VectorXd& theta,
                       std::vector<int>& active, BuildInfo& info,
                       std::vector<int>* elastic = nullptr);

  /// Fault drills (tests only): an infeasible local QP (two contradicting input rows), or
  /// the QP's iteration limit (restored by setQpMaxIterations(settings value)).
  void setInjectInfeasible(bool on) { inject_infeasible_ = on; }
  void setQpMaxIterations(int iterations);

  const LocalQp& localQp() const { return qp_data_; }
  const QpSolver& qpSolver() const { return qp_; }

 private:
  const MpcProblem& problem_;
  StateRowLayout layout_;
  LocalQp qp_data_;
  QpSolver qp_;
  bool inject_infeasible_ = false;
  // Workspaces of the law (build()), kept to avoid re-allocating them per element.
  // Lr Lr' = P H P (P: the reversal of the variable order), row-major; Lr and the reversed
  // Lr' as solveLowerRows (local_law.cpp) takes them, and their diagonals' inverses.
  Eigen::VectorXd factor_, lower_, upper_, lower_inv_, upper_inv_;
  TableElement::RowMatrix y_;        // Lr^-1 P h_theta, then P U (n x (ntheta + 1))
  TableElement::RowMatrix z_;        // Lr^-1 P Ga' (n x na)
  Eigen::MatrixXd m_;                // Ga H^-1 Ga' = z_' z_
  Eigen::LDLT<Eigen::MatrixXd> mf_;  // of m_
  Eigen::MatrixXd lam_;              // [L l]
  TableElement::RowMatrix newton_;   // TableElement::newton transposed, reversed
  Eigen::MatrixXd nz_;               // Z' newton_
  TableElement::RowMatrix u_all_;    // [K k]
  Eigen::MatrixXd bbu_;              // BB [K k] on the constrained state entries (denseLaw)
  std::vector<char> pinned_;         // inputs with an active bound row
  Eigen::VectorXd h_at_, gamma_at_;  // the local QP's h(theta), gamma(theta) (regionActiveSet)
  // The point qp_data_ was last built about (valid: it holds that point's QP unchanged), so
  // that the regions of one element's QP, met one after another, share one build.
  struct QpPoint {
    bool valid = false;
    Vector12 x0;
    Vector6 d;
    Eigen::VectorXd refs, U;
  } qp_point_;
  void buildQp(const Vector12& x0, const Eigen::VectorXd& refs, const Vector6& d,
               const Eigen::VectorXd& U);  // into qp_data_, unless it holds that point already
  std::vector<Matrix9, Eigen::aligned_allocator<Matrix9>> a9_;      // A[k] on the 9 entries
  std::vector<Matrix9x4, Eigen::aligned_allocator<Matrix9x4>> b9_;  // B[k] on the 9 entries
  Eigen::VectorXd x_nom_, lin_exact_;        // x*[k+1] of the entries, A[k], B[k] as in lin
  Eigen::VectorXd x_nom_float_, lin_float_;  // the same as the element stores them
  Eigen::VectorXd du_, zn_;  // |[K k] row| deviation of the float law; float recursion's row norms
  TableElement::RowMatrix t_, t_float_;     // entry values' maps [T c] of the double and float laws
  TableElement::RowMatrix z_rec_, z_next_;  // recursion workspaces
  TableElement::RowMatrix w_rec_;           // [K k] of the double or float law

  void denseLaw(const LocalQp& q, const std::vector<int>& active, DenseLaw& out);
  /// q itself if the point it was built about violates no state row by more than
  /// nlp.accept_max_violation (or nlp.elastic is off), else elastic_qp_: q with each violated
  /// row (into `elastic`, ascending) moved into the cost as its penalty (doc/formulation.md
  /// "Elastic rows") and left out of the rows (zero, with a positive right-hand side).
  /// With `given`, those rows instead.
  const LocalQp& withElasticRows(const LocalQp& q, std::vector<int>& elastic,
                                 const std::vector<int>* given = nullptr);
  LocalQp elastic_qp_;
  std::vector<int> elastic_;
  ElasticQp soft_qp_;  // regionActiveSet()'s soft local QP
};

/// The entry values' affine map [T c] (entries N x ntheta + 1, step-major) of the recursion
/// of TableElement::lin, in double: steps `lin` (kLinFloatsPerStep N, the layout of
/// TableElement::lin) with dv+/dv = velocity_decay, input maps w = [K k] (4N x ntheta + 1),
/// entry offsets x_nom. z, z_next: workspaces. row_norms (optional, kLinStates (N + 1)):
/// the norms |z_k row i| (all ntheta + 1 columns) of the recursion's 9 rows at steps 0..N,
/// at row_norms[kLinStates k + i].
void linEntryMap(const double* lin, int horizon, const TableElement::RowMatrix& w,
                 const Eigen::VectorXd& x_nom, const Eigen::Vector3d& force_gain,
                 const Eigen::Vector3d& velocity_decay, const StateRowLayout& layout,
                 TableElement::RowMatrix& map, TableElement::RowMatrix& z,
                 TableElement::RowMatrix& z_next, double* row_norms = nullptr);
/// The same map with dense steps a[k], b[k] on the 9 entries (any A, B).
void entryMap(const std::vector<Matrix9, Eigen::aligned_allocator<Matrix9>>& a,
              const std::vector<Matrix9x4, Eigen::aligned_allocator<Matrix9x4>>& b,
              const TableElement::RowMatrix& w, const Eigen::VectorXd& x_nom,
              const Eigen::Vector3d& force_gain, const StateRowLayout& layout,
              TableElement::RowMatrix& map, TableElement::RowMatrix& z,
              TableElement::RowMatrix& z_next);
/// linEntryMap() of an element's stored (float) law: what its checks compute, in exact
/// arithmetic on the stored numbers. w, lin, x_nom: workspaces. Allocates on the first
/// call (worker, file loading). row_norms: as linEntryMap's.
void floatEntryMap(const TableElement& e, const StateRowLayout& layout,
                   const Eigen::Vector3d& force_gain, TableElement::RowMatrix& map,
                   TableElement::RowMatrix& z, TableElement::RowMatrix& z_next,
                   TableElement::RowMatrix& w, Eigen::VectorXd& lin, Eigen::VectorXd& x_nom,
                   double* row_norms = nullptr);

/// Whether input j of `e` is pinned (an active bound row), for every j: `pinned` (4N; no
/// allocation once it has the capacity).
void pinnedInputs(const TableElement& e, int num_state_rows, std::vector<char>& pinned);

}  // namespace npe
