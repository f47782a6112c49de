// Affine law (paper eqs. 8-10), validity checks (eqs. 4, 5, 11), the LRU table and its file.
// Ground truth: re-solving the local QP at theta with the QP solver, and the definitions.
#include "npe_control/core/controller_table.h"
#include "npe_control/core/file_util.h"
#include "npe_control/core/local_law.h"
#include "npe_control/core/nlp.h"
#include "npe_control/core/table_file.h"
#include "npe_control/core/validity.h"

#include <gtest/gtest.h>
#include <Eigen/LU>

#include "../common/elements.h"
#include "../common/reference_checks.h"
#include "../common/test_util.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <random>
#include <string>

namespace npe {
namespace {

using test::kConfig;

struct Nominal {
  const char* name;
  Vector12 x0;
  Eigen::Vector3d target;
};

Vector12 at(double x, double z, double vz = 0.0) {
  Vector12 s = Vector12::Zero();
  s[kPx] = x;
  s[kPz] = z;
  s[kVz] = vz;
  return s;
}

class LawTest : public ::testing::Test {
 protected:
  LawTest()
      : settings_(loadSettings(kConfig)),
        problem_(settings_, settings_.model.horizon),
        law_settings_(withoutNewtonStep(settings_)),
        law_problem_(law_settings_, law_settings_.model.horizon),
        nlp_(problem_),
        builder_(problem_),
        checker_(problem_),
        law_checker_(law_problem_) {}

  static NpeSettings withoutNewtonStep(NpeSettings s) {
    s.validity.newton_step = false;
    return s;
  }

  // The cost's weight of predicted state k from its definition (doc/formulation.md "NLP"):
  // Q, and at k = N Q + T' Pf T with T = blkdiag(Rz(yaw_N)', Rz(yaw_N)', I6), yaw_N the last
  // reference's yaw.
  Matrix12 stepWeight(int k, const Eigen::VectorXd& refs) const {
    if (k < problem_.horizon()) return problem_.Q();
    const double yaw = refs[refs.size() - 12 + kYaw];
    Eigen::Matrix2d rz;
    rz << std::cos(yaw), -std::sin(yaw), std::sin(yaw), std::cos(yaw);
    Matrix12 t = Matrix12::Identity();
    t.block<2, 2>(kPx, kPx) = rz.transpose();
    t.block<2, 2>(kVx, kVx) = rz.transpose();
    return problem_.Q() + t.transpose() * problem_.Pf() * t;
  }

  // NLP + element at a nominal point; fails the test if either fails.
  // With `dense`, also the law in double precision.
  std::unique_ptr<TableElement> makeElement(const Vector12& x0, const Eigen::Vector3d& target,
                                            double yaw = 0.0, DenseLaw* dense = nullptr) {
    return test::makeElement(nlp_, builder_, problem_, x0, problem_.constantReference(target, yaw),
                             dense);
  }

  // The local QP of `e` re-solved at theta (full reference offsets, disturbance change
  // dbar), with our QP solver.
  QpStatus resolveAt(const Vector12& x0, const Eigen::VectorXd& refs, QpSolver& qp,
                     const Vector6& dbar = Vector6::Zero()) {
    const LocalQp& q = builder_.localQp();
    const Vector12 xbar = MpcProblem::stateError(x0, q.nominal.x[0]);
    Eigen::VectorXd rbar = refs - nominal_refs_;
    const Eigen::VectorXd h = q.h0 + q.Hx * xbar + q.Hr * rbar + q.Hd * dbar;
    const Eigen::VectorXd g = q.gamma0 + q.Gx0 * xbar + q.Gd0 * dbar;
    return qp.solve(q.H, h, q.Gamma, g);
  }

  // 40 random points about the element's nominal one (x0 and positions 1e-3, the reference
  // yaws by yaw_sigma, its velocities by velocity_sigma, the disturbance by force_sigma /
  // torque_sigma about e.d; a zero sigma draws nothing): wherever the re-solved local QP keeps the
  // element's active set, the linear test passes, theta carries the disturbance change and the law
  // gives the QP's solution. Returns how many points were compared. Needs nominal_refs_ =
  // e.nominalRefs() and the builder's local QP of e.
  int lawAgreesWithResolvedQp(const TableElement& e, const Vector12& x0, unsigned seed,
                              double yaw_sigma, double force_sigma = 0.0, double torque_sigma = 0.0,
                              double velocity_sigma = 0.0) {
    QpSolver qp(problem_.numInputs(), builder_.localQp().numRows());
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> n01(0.0, 1.0);
    int compared = 0;
    for (int trial = 0; trial < 40; ++trial) {
      Vector12 x = x0;
      for (int i = 0; i < 12; ++i) x[i] += 1e-3 * n01(rng);
      Eigen::VectorXd refs = e.nominalRefs();
      for (int k = 0; k < problem_.horizon(); ++k) {
        refs.segment<3>(12 * k) += 1e-3 * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
        if (yaw_sigma > 0.0) refs[12 * k + kYaw] += yaw_sigma * n01(rng);
        if (velocity_sigma > 0.0)
          refs.segment<3>(12 * k + kVx) +=
              velocity_sigma * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
      }
      Vector6 dbar = Vector6::Zero();
      if (force_sigma > 0.0 || torque_sigma > 0.0)
        for (int i = 0; i < kNd; ++i) dbar[i] = (i < 3 ? force_sigma : torque_sigma) * n01(rng);
      const QpStatus status = resolveAt(x, refs, qp, dbar);
      if (status != QpStatus::kOptimal) {
        ADD_FAILURE() << "re-solved local QP: " << toString(status);
        return compared;
      }
      std::vector<int> qa = qp.activeSet(), ea = e.active;
      std::sort(qa.begin(), qa.end());
      std::sort(ea.begin(), ea.end());
      if (qa != ea) continue;  // the active set changed: outside this element's region
      KktReport report;
      checker_.theta(e, x, refs, e.d + dbar);
      EXPECT_TRUE(checker_.linearTest(e, report)) << toString(report.result);
      EXPECT_LT((checker_.lastTheta().tail<kNd>() - dbar).cwiseAbs().maxCoeff(), 1e-15);
      // The float law is within its deviation bound of the double law (TableElement::dev_u).
      const Eigen::VectorXd ubar = checker_.inputDeviation(e);
      const double rho = std::sqrt(checker_.lastTheta().squaredNorm() + 1.0);
      for (int j = 0; j < ubar.size(); ++j)
        EXPECT_LT(std::fabs(ubar[j] - qp.solution()[j]), 1e-8 + e.dev_u[j] * rho) << "input " << j;
      ++compared;
    }
    return compared;
  }

  NpeSettings settings_;
  MpcProblem problem_;
  NpeSettings law_settings_;  // validity.newton_step off: control() is the law's input
  MpcProblem law_problem_;
  NlpSolver nlp_;
  ElementBuilder builder_;
  ValidityChecker checker_;
  ValidityChecker law_checker_;
  Eigen::VectorXd nominal_refs_;
};

TEST_F(LawTest, AtItsNominalPointTheLawIsTheNlpInputAndValid) {
  const std::vector<Nominal> points = {{"takeoff", at(0, 0), {0, 0, 1.5}},
                                       {"landing", at(0, 1.5), {0, 0, 0}},
                                       {"lateral", at(0, 1.5), {2, 0, 1.5}},
                                       {"hover", at(0, 1.0), {0, 0, 1.0}}};
  for (const Nominal& pt : points) {
    SCOPED_TRACE(pt.name);
    auto e = makeElement(pt.x0, pt.target);
    const Eigen::VectorXd refs = problem_.constantReference(pt.target, 0.0);
    KktReport report;
    ASSERT_TRUE(law_checker_.check(*e, pt.x0, refs, Vector6::Zero(), report))
        << toString(report.result) << " row " << report.row << " value " << report.value;
    EXPECT_EQ(law_checker_.lastTheta().cwiseAbs().maxCoeff(), 0.0);
    const Vector4 u = law_checker_.control(*e);
    // Exactly the local QP's solution at theta = 0 (k), added to U*.
    EXPECT_LT((u - (e->U.head<4>() + builder_.qpSolver().solution().head<4>())).norm(), 1e-12);
    // The NLP's first input to within its convergence tolerance (accept_max_ubar).
    EXPECT_LT((u - nlp_.solution().head<4>()).cwiseAbs().maxCoeff(), settings_.nlp.accept_max_ubar);
    EXPECT_LT(report.stationarity, settings_.validity.eps);
    // With the Newton step: the same to the NLP's tolerance (its gradient is about 0 here).
    ASSERT_TRUE(checker_.check(*e, pt.x0, refs, Vector6::Zero(), report));
    EXPECT_LT((checker_.control(*e) - u).cwiseAbs().maxCoeff(), settings_.nlp.accept_max_ubar);
  }
}

// The law's factorisation refuses a local QP whose Hessian is not positive definite (given an
// active set, so that no QP solve comes first; a hover, so that no active row's factorisation
// comes after): kSingular, and the QP as it was gives the element back.
TEST_F(LawTest, AHessianThatIsNotPositiveDefiniteHasNoLaw) {
  const Vector12 x0 = at(0, 1.0);
  auto e = makeElement(x0, {0, 0, 1.0});
  ASSERT_TRUE(e->active.empty());
  const Eigen::VectorXd refs = e->nominalRefs();
  LocalQp qp = builder_.localQp();
  TableElement again;
  BuildInfo info;
  for (const int i : {0, static_cast<int>(qp.H.rows()) - 1}) {  // the last pivot, the first
    LocalQp bad = qp;
    bad.H(i, i) = -1.0;
    EXPECT_FALSE(
        builder_.build(x0, refs, Vector6::Zero(), e->U, again, info, nullptr, &bad, &e->active));
    EXPECT_EQ(info.status, BuildStatus::kSingular) << toString(info.status);
  }
  ASSERT_TRUE(
      builder_.build(x0, refs, Vector6::Zero(), e->U, again, info, nullptr, &qp, &e->active));
  EXPECT_EQ(again.K, e->K);
  EXPECT_EQ(again.k, e->k);
}

TEST_F(LawTest, InsideTheLinearRegionTheLawEqualsTheResolvedQp) {
  const Vector12 x0 = at(0, 0);
  const Eigen::Vector3d target(0, 0, 1.5);
  auto e = makeElement(x0, target);
  nominal_refs_ = e->nominalRefs();
  EXPECT_GE(lawAgreesWithResolvedQp(*e, x0, 11, /*yaw_sigma=*/1e-3), 30);
}

// With the disturbance in theta: an element built under a disturbance d* (force and torque),
// used at d* + dbar and perturbed x0, r, gives the re-solved local QP's solution; and the
// local QP's disturbance columns are those of the NLP (Hd against central differences of the
// NLP gradient h(d) of buildLocalQp, Gd0 against the rollout's constraint values).
TEST_F(LawTest, TheLawIsAffineInTheDisturbanceAndEqualsTheResolvedQp) {
  const Vector12 x0 = at(0, 1.5);
  const Eigen::Vector3d target(0.5, 0, 1.5);
  Vector6 d_nom;
  d_nom << 0.3, -0.2, -1.5, 0.01, -0.01, 0.005;
  const Eigen::VectorXd refs0 = problem_.constantReference(target, 0.0);
  ASSERT_EQ(nlp_.solve(x0, refs0, problem_.UHover(), d_nom), NlpStatus::kSolved);
  auto e = std::make_unique<TableElement>();
  BuildInfo info;
  ASSERT_TRUE(builder_.build(x0, refs0, d_nom, nlp_.solution(), *e, info)) << toString(info.status);
  EXPECT_EQ(e->d, d_nom);
  nominal_refs_ = e->nominalRefs();

  // The Gauss-Newton gradient's disturbance columns: Hd = BB' QQ dE/dd + RR d(U* - U_t)/dd,
  // with dE/dd (stacked errors x[k] - reference(k, d) of the nonlinear rollout under d) and
  // the input target by central differences; Gd0 = d gamma0 / dd the same way.
  const LocalQp q = builder_.localQp();
  const int N = problem_.horizon(), n = problem_.numInputs();
  auto errors = [&](const Vector6& dd) {
    Trajectory t(N);
    rolloutStates(problem_.model(), x0, e->U, t.x, dd);
    Eigen::VectorXd E(12 * N);
    for (int k = 0; k < N; ++k)
      E.segment<12>(12 * k) =
          stepWeight(k + 1, refs0) *
          MpcProblem::stateError(t.x[k + 1], problem_.reference(refs0, k + 1, dd));
    return E;
  };
  LocalQp qp_plus, qp_minus;
  const double step = 1e-6;
  double worst_h = 0.0, worst_g = 0.0;
  for (int j = 0; j < kNd; ++j) {
    Vector6 dp = d_nom, dm = d_nom;
    dp[j] += step;
    dm[j] -= step;
    Eigen::VectorXd fd_h = q.BB.transpose() * ((errors(dp) - errors(dm)) / (2 * step));
    for (int k = 0; k < N; ++k)
      fd_h.segment<4>(4 * k) -= problem_.rDiag().cwiseProduct(
          (problem_.inputTarget(refs0, k + 1, dp) - problem_.inputTarget(refs0, k + 1, dm)) /
          (2 * step));
    buildLocalQp(problem_, x0, refs0, dp, e->U, qp_plus);
    buildLocalQp(problem_, x0, refs0, dm, e->U, qp_minus);
    const Eigen::VectorXd fd_g = (qp_plus.gamma0 - qp_minus.gamma0) / (2 * step);
    worst_h = std::max(worst_h, (fd_h - q.Hd.col(j)).cwiseAbs().maxCoeff() / (1 + fd_h.norm()));
    worst_g = std::max(worst_g, (fd_g - q.Gd0.col(j)).cwiseAbs().maxCoeff() / (1 + fd_g.norm()));
  }
  ASSERT_EQ(q.Hd.rows(), n);
  EXPECT_LT(worst_h, 1e-6);
  EXPECT_LT(worst_g, 1e-6);

  EXPECT_GE(lawAgreesWithResolvedQp(*e, x0, 23, /*yaw_sigma=*/0.0, /*force_sigma=*/0.05,
                                    /*torque_sigma=*/0.002),
            30);
}

// On a moving reference the step targets (tilt and thrust from the reference's acceleration
// and d) move with the reference's velocities and yaw: Hr against central differences of the
// gradient's definition (BB' QQ dE/dr - RR dU_t/dr, with MpcProblem::reference and
// inputTarget), and the law against the re-solved QP at perturbed velocities and yaws.
TEST_F(LawTest, OnAnAcceleratingReferenceTheLawFollowsTheStepTargets) {
  ASSERT_TRUE(settings_.weights.reference_feedforward);
  const int N = problem_.horizon(), n = problem_.numInputs();
  const double dt = settings_.model.dt_s;
  // A curving, climbing and turning reference: a = (1.5, -2, 0.5) m/s^2 and a yaw rate, so
  // that no entry of the targets' Jacobians is zero.
  Eigen::VectorXd refs0 = Eigen::VectorXd::Zero(12 * N);
  const Eigen::Vector3d v0(1.0, 0.5, 0.2), a(1.5, -2.0, 0.5);
  for (int k = 0; k < N; ++k) {
    const double t = (k + 1) * dt;
    refs0.segment<3>(12 * k + kPx) = Eigen::Vector3d(0, 0, 1.5) + v0 * t + 0.5 * a * t * t;
    refs0.segment<3>(12 * k + kVx) = v0 + a * t;
    refs0[12 * k + kYaw] = 0.4 + 0.5 * t;
  }
  Vector12 x0 = at(0, 1.5);
  x0.segment<3>(kVx) = v0;
  x0[kYaw] = 0.4;
  Vector6 d_nom;
  d_nom << 0.3, -0.2, -1.0, 0.01, -0.01, 0.005;
  ASSERT_EQ(nlp_.solve(x0, refs0, problem_.UHover(), d_nom), NlpStatus::kSolved);
  auto e = std::make_unique<TableElement>();
  BuildInfo info;
  ASSERT_TRUE(builder_.build(x0, refs0, d_nom, nlp_.solution(), *e, info)) << toString(info.status);
  nominal_refs_ = e->nominalRefs();

  const LocalQp q = builder_.localQp();
  Trajectory traj(N);
  rolloutStates(problem_.model(), x0, e->U, traj.x, d_nom);
  auto gradient = [&](const Eigen::VectorXd& refs) {  // BB' QQ E(r) - RR U_t(r), up to constants
    Eigen::VectorXd qe(12 * N), ru(n);
    for (int k = 0; k < N; ++k) {
      qe.segment<12>(12 * k) =
          stepWeight(k + 1, refs) *
          MpcProblem::stateError(traj.x[k + 1], problem_.reference(refs, k + 1, d_nom));
      ru.segment<4>(4 * k) =
          problem_.rDiag().cwiseProduct(problem_.inputTarget(refs, k + 1, d_nom));
    }
    return Eigen::VectorXd(q.BB.transpose() * qe - ru);
  };
  const double step = 1e-6;
  double worst = 0.0, largest = 0.0;
  for (int j = 0; j < 12 * N; ++j) {
    Eigen::VectorXd rp = refs0, rm = refs0;
    rp[j] += step;
    rm[j] -= step;
    const Eigen::VectorXd fd = (gradient(rp) - gradient(rm)) / (2 * step);
    worst = std::max(worst, (fd - q.Hr.col(j)).cwiseAbs().maxCoeff() / (1 + fd.norm()));
    if (j % 12 == kVx || j % 12 == kYaw) largest = std::max(largest, fd.cwiseAbs().maxCoeff());
  }
  EXPECT_LT(worst, 1e-6);
  EXPECT_GT(largest, 1e-2);  // the velocity and yaw columns do carry the targets

  EXPECT_GE(lawAgreesWithResolvedQp(*e, x0, 31, /*yaw_sigma=*/1e-3, /*force_sigma=*/0.02,
                                    /*torque_sigma=*/0.0, /*velocity_sigma=*/1e-3),
            30);
}

// Screening skips rows by a bound from the last anchor; the decision, the reported row and
// value must be those of the full evaluation of the same (float) law at every theta of a
// random walk that moves in small steps (as from tick to tick) and jumps now and then (a new
// reference, another element's region), across the region's boundary many times. Against
// the law in double precision (test::referenceLinearTest on the DenseLaw): never an accept
// that the reference rejects, and few extra rejects (the deviation bounds' margin).
TEST_F(LawTest, ScreenedLinearTestDecidesAsTheFullEvaluation) {
  const std::vector<Nominal> points = {{"takeoff", at(0, 0), {0, 0, 1.5}},
                                       {"lateral", at(0, 1.5), {2, 0, 1.5}}};
  int steps = 0, accepts = 0, rejects = 0, skipped_runs = 0;  // skipped_runs: checks with an anchor
  long rows_total = 0, rows_evaluated = 0;
  test::Agreement agreement;
  ValidityChecker unscreened_checker(problem_);
  for (const Nominal& pt : points) {
    SCOPED_TRACE(pt.name);
    const Eigen::VectorXd refs0 = problem_.constantReference(pt.target, 0.0);
    ASSERT_EQ(nlp_.solve(pt.x0, refs0, problem_.UHover()), NlpStatus::kSolved);
    auto e = std::make_unique<TableElement>();
    DenseLaw law;
    BuildInfo info;
    ASSERT_TRUE(builder_.build(pt.x0, refs0, Vector6::Zero(), nlp_.solution(), *e, info, &law));
    ASSERT_TRUE(e->screeningPrepared());
    TableElement unscreened = *e;
    const int inactive_state_rows =
        static_cast<int>(std::count_if(law.inactive.begin(), law.inactive.end(),
                                       [&](int r) { return r < problem_.numStateRows(); }));
    std::mt19937_64 rng(17);
    std::normal_distribution<double> n01(0.0, 1.0);
    std::uniform_real_distribution<double> u01(0.0, 1.0);
    Vector12 x = pt.x0;
    Eigen::VectorXd refs = refs0;
    for (int step = 0; step < 4000; ++step) {
      const bool jump = u01(rng) < 0.02;
      const double sigma = jump ? 0.05 : 2e-3;
      for (int i = 0; i < 12; ++i) x[i] += sigma * n01(rng);
      for (int k = 0; k < problem_.horizon(); ++k)
        refs.segment<3>(12 * k) += sigma * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
      if (u01(rng) < 0.01) {  // back to the nominal point: the walk crosses the region again
        x = pt.x0;
        refs = refs0;
      }
      checker_.theta(*e, x, refs, Vector6::Zero());
      KktReport fast, plain, full;
      const int anchored_before = e->screen.anchored;
      const bool ok = checker_.linearTest(*e, fast);
      unscreened.screen.anchored = false;
      unscreened_checker.theta(unscreened, x, refs, Vector6::Zero());
      const bool ok_plain = unscreened_checker.linearTest(unscreened, plain);
      ASSERT_EQ(ok, ok_plain) << "step " << step;
      ASSERT_EQ(fast.result, plain.result) << "step " << step;
      ASSERT_EQ(fast.row, plain.row) << "step " << step;
      ASSERT_EQ(fast.value, plain.value) << "step " << step;
      const bool ref = test::referenceLinearTest(problem_, law, e->U, checker_.lastTheta(), full);
      agreement.add(ok, fast, ref, full);
      ++steps;
      ok ? ++accepts : ++rejects;
      skipped_runs += anchored_before;
      if (ok) {
        rows_total += static_cast<long>(e->L.rows()) + inactive_state_rows;
        rows_evaluated += checker_.rowsEvaluated();
      }
    }
  }
  std::printf(
      "%d steps, %d accepted (reference %ld), %ld accepts the reference rejects, %ld extra "
      "rejects, %ld rejects at another row; accepted checks evaluated %ld of %ld rows\n",
      steps, accepts, agreement.reference_accepts, agreement.accept_disagreements,
      agreement.extra_rejects, agreement.row_differences, rows_evaluated, rows_total);
  EXPECT_EQ(agreement.accept_disagreements, 0);
  EXPECT_LT(agreement.extra_rejects, agreement.reference_accepts / 100 + 1);
  // Of the accepted checks' rows, screening evaluated few (else it would test nothing; a
  // check evaluates every inactive state row once one of them is not cleared).
  EXPECT_LT(rows_evaluated, rows_total / 2);
  // The walk must exercise both outcomes and the screened path.
  EXPECT_GT(accepts, steps / 10);
  EXPECT_GT(rejects, steps / 10);
  EXPECT_GT(skipped_runs, steps / 2);
}

// The state rows' slacks of the stored element (its float linearisation, with the drag's
// dv+/dv, the force disturbance's gain and the float law) equal the double law's dense map
// S theta + s0 within the element's deviation bounds, which are of float rounding size, at
// random theta: the recursion is the condensed linearisation (doc/formulation.md "Affine
// law"). The shipped configuration has drag (model.drag_nspm).
TEST_F(LawTest, TheStoredSlackRecursionIsTheDenseSlackMap) {
  ASSERT_GT(problem_.model().drag().minCoeff(), 0.0);
  const std::vector<Nominal> points = {{"takeoff", at(0, 0), {0, 0, 1.5}},
                                       {"lateral", at(0, 1.5), {2, 0, 1.5}}};
  const StateRowLayout layout(problem_);
  const int N = problem_.horizon(), per = problem_.rowsPerStep(), ne = layout.entries();
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n01(0.0, 1.0);
  for (const Nominal& pt : points) {
    SCOPED_TRACE(pt.name);
    DenseLaw law;
    auto e = makeElement(pt.x0, pt.target, 0.0, &law);
    ASSERT_GT(law.S.rows(), 0);
    EXPECT_LT(e->dev_x.maxCoeff(), 1e-5f);  // float rounding, not a model mismatch
    TableElement::RowMatrix map, z, z_next, w;
    Eigen::VectorXd lin, x_nom;
    floatEntryMap(*e, layout, forceGain(problem_.model()), map, z, z_next, w, lin, x_nom);
    ASSERT_EQ(map.rows(), ne * N);
    // The bound along every direction of (theta, 1): the rows' difference itself.
    const int nt = e->thetaSize();
    for (int i = 0; i < law.S.rows(); ++i) {
      const int r = law.inactive[i], k = r / per;
      const StateRow& row = problem_.stateRows()[r % per];
      const int q = ne * k + layout.row_entry[r % per];
      Eigen::RowVectorXd diff = -row.sign * map.row(q);
      diff.head(nt) -= law.S.row(i);
      diff[nt] += row.bound - law.s0[i];
      ASSERT_LE(diff.norm(), e->dev_x[q] + 1e-9 * (1.0 + law.S.row(i).norm())) << "row " << r;
    }
    for (int trial = 0; trial < 20; ++trial) {
      Eigen::VectorXd theta1(e->thetaSize() + 1);
      for (int c = 0; c < e->thetaSize(); ++c) theta1[c] = 0.1 * n01(rng);
      theta1[e->thetaSize()] = 1.0;
      const double rho = theta1.norm();
      for (int i = 0; i < law.S.rows(); ++i) {
        const int r = law.inactive[i], k = r / per;
        const StateRow& row = problem_.stateRows()[r % per];
        const int q = ne * k + layout.row_entry[r % per];
        const double dense = law.S.row(i).dot(theta1.head(e->thetaSize())) + law.s0[i];
        const double stored = row.bound - row.sign * map.row(q).dot(theta1);
        ASSERT_LE(std::fabs(stored - dense), e->dev_x[q] * rho + 1e-9)
            << "row " << r << " trial " << trial;
      }
    }
  }
}

// A state row's slack gradient (ValidityChecker::slackGradient, the backward pass through the
// float recursion that ControllerTable's retest dots with the query point) is the double law's
// dense map's row S_i, mapped to theta (x0's position columns minus the sums of the reference
// positions'), within the deviation bound of the float law (|g_float - g_double| <= dev_x: the
// bound holds along every direction of theta). Elements with and without a disturbance and at
// yaw 1 rad, so that every block of the recursion (drag, tilt, yaw, rates, f_d, tau_d) matters.
TEST_F(LawTest, AStateRowsSlackGradientIsTheDenseSlackMapsRow) {
  const std::vector<Nominal> points = {{"takeoff", at(0, 0), {0, 0, 1.5}},
                                       {"lateral", at(0, 1.5), {2, 0, 1.5}},
                                       {"diagonal", at(0, 1.0), {1.5, -1.5, 2.0}}};
  const StateRowLayout layout(problem_);
  const int N = problem_.horizon(), per = problem_.rowsPerStep(), ne = layout.entries();
  const int nl = lawThetaSize(N);
  Eigen::VectorXd g(nl), expanded;
  int compared = 0;
  for (const Nominal& pt : points) {
    for (const double yaw : {0.0, 1.0}) {
      SCOPED_TRACE(std::string(pt.name) + " yaw " + std::to_string(yaw));
      DenseLaw law;
      auto e = makeElement(pt.x0, pt.target, yaw, &law);
      ASSERT_GT(law.S.rows(), 0);
      for (int i = 0; i < law.S.rows(); ++i) {
        const int r = law.inactive[i];
        if (r >= problem_.numStateRows()) break;
        checker_.slackGradient(*e, r, g.data());
        expanded.setZero(e->thetaSize());
        expanded.tail(nl) = g;
        for (int k = 0; k < N; ++k)
          for (int a = 0; a < 3; ++a)
            expanded[kPx + a] -= g[kNx - kLawThetaOffset + kRefPerStep * k + a];
        const int q = ne * (r / per) + layout.row_entry[r % per];
        const double diff = (expanded - law.S.row(i).transpose()).norm();
        ASSERT_LE(diff, e->dev_x[q] + 1e-9 * (1.0 + law.S.row(i).norm()))
            << "row " << r << ": |S_i| " << law.S.row(i).norm();
        ++compared;
      }
    }
  }
  EXPECT_GT(compared, 500);
}

// What the bound screening's translation-free distance rests on: moving x0's position and
// every reference position by one vector t changes no tested quantity (the multipliers, the
// inputs, the state rows' slacks: the linear test decides alike and evaluates the same
// values, the nonlinear test's ratios are equal), and translationFreeDistanceSquared is the
// distance to the nearest translate (below |d - T(t)|^2 for every t, equal at the per-axis
// mean, unchanged by a translation of theta).
TEST_F(LawTest, NoTestedQuantitySeesACommonTranslation) {
  const Vector12 x0 = at(0, 1.5);
  const Eigen::Vector3d target(2, 0, 1.5);
  auto e = makeElement(x0, target, 0.4);
  const Eigen::VectorXd refs0 = problem_.constantReference(target, 0.4);
  const int N = problem_.horizon(), nt = e->thetaSize();
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n01(0.0, 1.0);
  ValidityChecker other(problem_);
  int passed = 0;
  for (int trial = 0; trial < 30; ++trial) {
    Vector12 x = x0;
    for (int i = 0; i < kNx; ++i) x[i] += 0.01 * n01(rng);
    Eigen::VectorXd refs = refs0;
    for (int k = 0; k < N; ++k)
      refs.segment<3>(kNx * k) += 0.03 * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
    const Eigen::Vector3d t(3.0 * n01(rng), 3.0 * n01(rng), n01(rng));
    Vector12 xt = x;
    xt.head<3>() += t;
    Eigen::VectorXd refs_t = refs;
    for (int k = 0; k < N; ++k) refs_t.segment<3>(kNx * k) += t;
    e->screen.anchored = false;
    KktReport a, b;
    checker_.theta(*e, x, refs, Vector6::Zero());
    const bool pass_a = checker_.linearTest(*e, a);
    e->screen.anchored = false;
    other.theta(*e, xt, refs_t, Vector6::Zero());
    const bool pass_b = other.linearTest(*e, b);
    ASSERT_EQ(pass_a, pass_b) << trial;
    EXPECT_EQ(a.result, b.result);
    EXPECT_EQ(a.row, b.row);
    EXPECT_NEAR(a.value, b.value, 1e-12 * (1.0 + std::fabs(a.value)));
    const Eigen::VectorXd ua = checker_.inputDeviation(*e), ub = other.inputDeviation(*e);
    EXPECT_LT((ua - ub).cwiseAbs().maxCoeff(), 1e-12 * (1.0 + ua.cwiseAbs().maxCoeff()));
    if (pass_a) {
      ++passed;
      checker_.nonlinearTest(*e, x, refs, Vector6::Zero(), a);
      other.nonlinearTest(*e, xt, refs_t, Vector6::Zero(), b);
      EXPECT_EQ(a.result, b.result);
      EXPECT_NEAR(a.stationarity, b.stationarity, 1e-9 * (1.0 + a.stationarity));
    }
    // The distance from theta (of x) to an anchor (theta of another point, in float).
    const Eigen::VectorXd theta = checker_.lastTheta();
    Eigen::VectorXf anchor(nt);
    for (int i = 0; i < nt; ++i) anchor[i] = static_cast<float>(0.2 * n01(rng));
    const double d2 = translationFreeDistanceSquared(anchor.data(), theta.data(), N);
    auto shifted = [&](const Eigen::Vector3d& s) {  // |theta - (anchor + T(s))|^2
      Eigen::VectorXd diff = theta - anchor.cast<double>();
      diff.head<3>() -= s;
      for (int k = 0; k < N; ++k) diff.segment<3>(kNx + kRefPerStep * k) -= s;
      return diff.squaredNorm();
    };
    Eigen::Vector3d mean = (theta - anchor.cast<double>()).head<3>();
    for (int k = 0; k < N; ++k)
      mean += (theta - anchor.cast<double>()).segment<3>(kNx + kRefPerStep * k);
    mean /= N + 1;
    EXPECT_NEAR(d2, shifted(mean), 1e-12 * (1.0 + d2));
    for (int j = 0; j < 20; ++j) {
      const Eigen::Vector3d s = mean + 0.1 * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
      EXPECT_LE(d2, shifted(s) * (1.0 + 1e-12));
    }
    Eigen::VectorXd moved = theta;
    moved.head<3>() += t;
    for (int k = 0; k < N; ++k) moved.segment<3>(kNx + kRefPerStep * k) += t;
    EXPECT_NEAR(translationFreeDistanceSquared(anchor.data(), moved.data(), N), d2,
                1e-9 * (1.0 + d2));
  }
  EXPECT_GT(passed, 5);
  EXPECT_LT(passed, 30);  // and rejections, whose reported row and value agree
}

TEST_F(LawTest, AThetaThatActivatesANewRowFailsTheLinearTest) {
  // Hover element at 1.5 m: nothing active. Pushing the reference down pulls vz towards
  // its bound; the re-solved QP gains active rows exactly where the linear test fails.
  const Vector12 x0 = at(0, 1.5);
  auto e = makeElement(x0, {0, 0, 1.5});
  nominal_refs_ = e->nominalRefs();
  QpSolver qp(problem_.numInputs(), builder_.localQp().numRows());
  bool saw_change = false;
  for (double dz = 0.02; dz <= 3.0; dz += 0.02) {
    const Eigen::VectorXd refs = problem_.constantReference({0, 0, 1.5 - dz}, 0.0);
    ASSERT_EQ(resolveAt(x0, refs, qp), QpStatus::kOptimal);
    KktReport report;
    checker_.theta(*e, x0, refs, Vector6::Zero());
    const bool linear_ok = checker_.linearTest(*e, report);
    const bool same_set = qp.activeSet().size() == e->active.size();
    if (same_set) {
      EXPECT_TRUE(linear_ok) << "dz " << dz;
    } else {
      EXPECT_FALSE(linear_ok) << "dz " << dz;
      EXPECT_EQ(report.result, CheckResult::kNegativeSlack);
      saw_change = true;
      break;
    }
  }
  EXPECT_TRUE(saw_change);
}

// ElementBuilder::regionActiveSet + build with that active set: from the same nominal point,
// the law of the local QP's critical region that holds a theta the element's own law does not
// cover (a new row active). Ground truth: the local QP re-solved at that theta and about it.
TEST_F(LawTest, ANeighbouringRegionsLawIsTheResolvedQpInThatRegion) {
  const Vector12 x0 = at(0, 1.5);
  auto e = makeElement(x0, {0, 0, 1.5});
  nominal_refs_ = e->nominalRefs();
  QpSolver qp(problem_.numInputs(), builder_.localQp().numRows());
  // The first reference below the hover whose re-solved QP has another active set.
  Eigen::VectorXd refs;
  std::vector<int> region_set;
  for (double dz = 0.02; dz <= 3.0 && region_set.empty(); dz += 0.02) {
    refs = problem_.constantReference({0, 0, 1.5 - dz}, 0.0);
    ASSERT_EQ(resolveAt(x0, refs, qp), QpStatus::kOptimal);
    if (qp.activeSet().size() != e->active.size()) region_set = qp.activeSet();
  }
  ASSERT_FALSE(region_set.empty());
  KktReport report;
  checker_.theta(*e, x0, refs, Vector6::Zero());
  ASSERT_FALSE(checker_.linearTest(*e, report));  // outside the element's own region
  const Eigen::VectorXd theta = checker_.lastTheta();
  const Eigen::VectorXd region_qp_solution = qp.solution();

  TableElement region;
  BuildInfo info;
  std::vector<int> active;
  ASSERT_TRUE(
      builder_.regionActiveSet(x0, nominal_refs_, Vector6::Zero(), e->U, theta, active, info));
  ASSERT_TRUE(builder_.build(x0, nominal_refs_, Vector6::Zero(), e->U, region, info, nullptr,
                             &builder_.localQp(), &active))
      << toString(info.status);
  std::vector<int> got = region.active;
  std::sort(got.begin(), got.end());
  std::sort(region_set.begin(), region_set.end());
  EXPECT_EQ(got, region_set);
  // Its nominal point is the element's; its law is not zero there (another active set).
  EXPECT_EQ((region.U - e->U).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_GT(region.k.cwiseAbs().maxCoeff(), 1e-6);
  // At theta and about it, wherever the QP keeps the region's active set: the linear test
  // passes and the law is the QP's solution.
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n01(0.0, 1.0);
  int compared = 0;
  for (int trial = 0; trial < 40; ++trial) {
    Vector12 x = x0;
    Eigen::VectorXd r = refs;
    if (trial > 0) {
      for (int i = 0; i < 12; ++i) x[i] += 1e-3 * n01(rng);
      for (int k = 0; k < problem_.horizon(); ++k)
        r.segment<3>(12 * k) += 1e-3 * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
    }
    ASSERT_EQ(resolveAt(x, r, qp), QpStatus::kOptimal);
    std::vector<int> qa = qp.activeSet();
    std::sort(qa.begin(), qa.end());
    if (qa != region_set) continue;
    checker_.theta(region, x, r, Vector6::Zero());
    EXPECT_TRUE(checker_.linearTest(region, report)) << toString(report.result);
    const Eigen::VectorXd ubar = checker_.inputDeviation(region);
    const double rho = std::sqrt(checker_.lastTheta().squaredNorm() + 1.0);
    for (int j = 0; j < ubar.size(); ++j)
      EXPECT_LT(std::fabs(ubar[j] - qp.solution()[j]), 1e-8 + region.dev_u[j] * rho)
          << "trial " << trial << " input " << j;
    if (trial == 0) {
      EXPECT_LT((qp.solution() - region_qp_solution).cwiseAbs().maxCoeff(), 1e-12);
    }
    ++compared;
  }
  EXPECT_GE(compared, 20);
  // Built again from its nominal point and active set: the same law.
  TableElement again;
  ASSERT_TRUE(builder_.build(x0, nominal_refs_, Vector6::Zero(), e->U, again, info, nullptr,
                             nullptr, &region.active));
  EXPECT_EQ(again.k, region.k);
  EXPECT_EQ(again.K, region.K);
  // A theta that is not finite, or of the wrong size, has no region; a row that does not
  // exist, no law.
  Eigen::VectorXd bad = theta;
  bad[0] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(
      builder_.regionActiveSet(x0, nominal_refs_, Vector6::Zero(), e->U, bad, active, info));
  EXPECT_EQ(info.status, BuildStatus::kNonFinite);
  const Eigen::VectorXd short_theta = theta.head(10);
  EXPECT_FALSE(builder_.regionActiveSet(x0, nominal_refs_, Vector6::Zero(), e->U, short_theta,
                                        active, info));
  const std::vector<int> no_row = {builder_.localQp().numRows()};
  EXPECT_FALSE(builder_.build(x0, nominal_refs_, Vector6::Zero(), e->U, again, info, nullptr,
                              nullptr, &no_row));
}

// Past the roll bound and rolling out of it, the NLP's state rows cannot all hold: the elastic
// NLP's element has elastic rows, penalties in its law. Ground truth: the local QP with a slack
// variable on every state row (rho c + eps c^2 / 2, c >= 0), re-solved by our QP solver at
// points about the nominal one; wherever it keeps the element's elastic and active rows, the
// law gives its solution and both validity tests pass. Where an elastic row comes inside its
// bound, the nonlinear test rejects the law (its multiplier rho then breaks complementarity).
TEST_F(LawTest, AnElasticElementsLawIsTheResolvedSoftQp) {
  ASSERT_TRUE(settings_.nlp.elastic);
  Vector12 x0 = at(0.0, 1.5);
  x0[kRoll] = settings_.bounds.roll_max_rad + 0.05;
  x0[kWx] = 1.0;
  const Eigen::VectorXd refs = problem_.constantReference({0.0, -2.0, 1.5}, 0.0);
  ASSERT_EQ(nlp_.solve(x0, refs, problem_.UHover()), NlpStatus::kElastic)
      << nlp_.info().nlopt_message;
  TableElement e;
  BuildInfo info;
  ASSERT_TRUE(builder_.build(x0, refs, Vector6::Zero(), nlp_.solution(), e, info))
      << toString(info.status) << " |Ubar(0)| " << info.ubar0_inf;
  ASSERT_FALSE(e.elastic.empty());
  for (int r : e.elastic) EXPECT_EQ(std::count(e.active.begin(), e.active.end(), r), 0) << r;

  const LocalQp& q = builder_.localQp();
  const int n = problem_.numInputs(), ns = problem_.numStateRows(), m = q.numRows();
  const double rho = settings_.nlp.elastic_linear, eps = settings_.nlp.elastic_quadratic;
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(n + ns, n + ns),
                  G = Eigen::MatrixXd::Zero(m + ns, n + ns);
  H.topLeftCorner(n, n) = q.H;
  H.diagonal().tail(ns).setConstant(eps);
  G.topLeftCorner(m, n) = q.Gamma;
  G.block(0, n, ns, ns) = -Eigen::MatrixXd::Identity(ns, ns);
  G.block(m, n, ns, ns) = -Eigen::MatrixXd::Identity(ns, ns);
  QpSolver qp(n + ns, m + ns);
  const Eigen::VectorXd nominal_refs = e.nominalRefs();
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n01(0.0, 1.0);
  int compared = 0, rejected = 0, regions = 0;
  for (int trial = 0; trial < 40; ++trial) {
    Vector12 x = x0;
    const double size = trial < 30 ? 1e-4 : 3e-2;
    for (int i = kVx; i < 12; ++i) x[i] += size * n01(rng);
    const Vector12 xbar = MpcProblem::stateError(x, q.nominal.x[0]);
    Eigen::VectorXd h = Eigen::VectorXd::Constant(n + ns, rho), g = Eigen::VectorXd::Zero(m + ns);
    h.head(n) = q.h0 + q.Hx * xbar;
    g.head(m) = q.gamma0 + q.Gx0 * xbar;
    ASSERT_EQ(qp.solve(H, h, G, g), QpStatus::kOptimal);
    const Eigen::VectorXd z = qp.solution();
    std::vector<int> elastic, active;
    for (int i = 0; i < ns; ++i)
      if (z[n + i] > 1e-9) elastic.push_back(i);
    for (int r : qp.activeSet())
      if (r < m && !(r < ns && z[n + r] > 1e-9)) active.push_back(r);
    std::vector<int> ea = e.active;
    std::sort(active.begin(), active.end());
    std::sort(ea.begin(), ea.end());
    KktReport report;
    const bool valid = checker_.check(e, x, refs, Vector6::Zero(), report);
    if (elastic != e.elastic || active != ea) {
      // Outside the region: an elastic row satisfied here is one the law still prices.
      bool satisfied = false;
      for (int r : e.elastic) satisfied = satisfied || z[n + r] <= 1e-9;
      if (satisfied && !valid) ++rejected;
      // The region of the soft QP that holds this theta (regionActiveSet with elastic rows):
      // its sets are the ground truth's, and its law, from the same local QP, gives its
      // solution here.
      std::vector<int> region_active, region_elastic;
      BuildInfo region_info;
      Eigen::VectorXd theta(thetaSize(problem_.horizon()));
      computeTheta(x, refs, Vector6::Zero(), e.x0, e.refs, e.d, theta);
      ASSERT_TRUE(builder_.regionActiveSet(x0, refs, Vector6::Zero(), e.U, theta, region_active,
                                           region_info, &region_elastic));
      std::sort(region_active.begin(), region_active.end());
      EXPECT_EQ(region_elastic, elastic);
      EXPECT_EQ(region_active, active);
      TableElement r;
      ASSERT_TRUE(builder_.build(x0, refs, Vector6::Zero(), e.U, r, region_info, nullptr,
                                 &builder_.localQp(), &region_active, &region_elastic));
      EXPECT_EQ(r.elastic, elastic);
      checker_.theta(r, x, refs, Vector6::Zero());
      const Eigen::VectorXd rbar = checker_.inputDeviation(r);
      const double rscale = std::sqrt(checker_.lastTheta().squaredNorm() + 1.0);
      for (int j = 0; j < n; ++j)
        EXPECT_LT(std::fabs(rbar[j] - z[j]), 1e-7 + r.dev_u[j] * rscale) << "input " << j;
      ++regions;
      continue;
    }
    EXPECT_TRUE(valid) << toString(report.result) << " row " << report.row << " value "
                       << report.value;
    const Eigen::VectorXd ubar = checker_.inputDeviation(e);
    const double scale = std::sqrt(checker_.lastTheta().squaredNorm() + 1.0);
    for (int j = 0; j < n; ++j)
      EXPECT_LT(std::fabs(ubar[j] - z[j]), 1e-7 + e.dev_u[j] * scale) << "input " << j;
    ++compared;
  }
  EXPECT_GE(compared, 25);
  EXPECT_GE(rejected, 1);
  EXPECT_GE(regions, 1);
}

TEST_F(LawTest, NonlinearTestPassesNearAndFailsFar) {
  const Vector12 x0 = at(0, 1.5);
  const Eigen::Vector3d target(2, 0, 1.5);
  auto e = makeElement(x0, target);
  const Eigen::VectorXd refs = problem_.constantReference(target, 0.0);
  KktReport report;
  Vector12 near = x0;
  near[kRoll] += 1e-3;
  near[kVx] += 1e-3;
  checker_.theta(*e, near, refs, Vector6::Zero());
  EXPECT_TRUE(checker_.nonlinearTest(*e, near, refs, Vector6::Zero(), report))
      << toString(report.result);
  const double near_residual = report.stationarity;
  Vector12 far = x0;
  far[kRoll] += 0.5;
  far[kPitch] -= 0.4;
  checker_.theta(*e, far, refs, Vector6::Zero());
  EXPECT_FALSE(checker_.nonlinearTest(*e, far, refs, Vector6::Zero(), report));
  EXPECT_GT(report.stationarity, near_residual);

  // eps tightens or loosens the region: with a tiny eps even `near` fails; with a huge eps
  // the stationarity test passes far away (the others may still fail).
  NpeSettings tight = settings_;
  tight.validity.eps = 1e-7;
  const MpcProblem tight_problem(tight, tight.model.horizon);
  ValidityChecker tight_checker(tight_problem);
  tight_checker.theta(*e, near, refs, Vector6::Zero());
  EXPECT_FALSE(tight_checker.nonlinearTest(*e, near, refs, Vector6::Zero(), report));
  EXPECT_EQ(report.result, CheckResult::kStationarity);
  NpeSettings loose = settings_;
  loose.validity.eps = 1e6;
  loose.validity.delta = 1e6;
  loose.validity.tol_g = 1e6;
  const MpcProblem loose_problem(loose, loose.model.horizon);
  ValidityChecker loose_checker(loose_problem);
  loose_checker.theta(*e, far, refs, Vector6::Zero());
  EXPECT_TRUE(loose_checker.nonlinearTest(*e, far, refs, Vector6::Zero(), report));
  // delta: with a tiny delta the complementarity test rejects near the nominal point of an
  // element with active rows whose rollout moved off the bound.
  NpeSettings tight_delta = settings_;
  tight_delta.validity.delta = 1e-14;
  const MpcProblem td_problem(tight_delta, tight_delta.model.horizon);
  ValidityChecker td_checker(td_problem);
  ASSERT_FALSE(e->active.empty());
  Vector12 moved = x0;
  moved[kVx] += 0.01;
  td_checker.theta(*e, moved, refs, Vector6::Zero());
  EXPECT_FALSE(td_checker.nonlinearTest(*e, moved, refs, Vector6::Zero(), report));
  EXPECT_EQ(report.result, CheckResult::kComplementarity);
}

// The nonlinear test stops its backward pass once the stationarity ratio exceeds max(eps,
// near_eps): at points from the nominal one to far off, its result is that of the complete
// pass (a checker whose give-up ratio no point reaches, eps = near_eps = 1e9), its ratio the
// complete one's
// wherever that is at most the shipped give-up, and above it otherwise, at most the complete.
TEST_F(LawTest, TheNonlinearTestStopsOnlyWhereItsRatioDecidesNothing) {
  const Vector12 x0 = at(0, 1.5);
  const Eigen::Vector3d target(2, 0, 1.5);
  auto e = makeElement(x0, target);
  const Eigen::VectorXd refs = problem_.constantReference(target, 0.0);
  const ValiditySettings& v = settings_.validity;
  const double give_up = std::max(v.eps, v.near_eps);
  NpeSettings full = settings_;
  full.validity.eps = 1e9;
  full.validity.near_eps = 1e9;
  const MpcProblem full_problem(full, full.model.horizon);
  ValidityChecker full_checker(full_problem);
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n01(0.0, 1.0);
  int below = 0, above = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const double scale = 0.5 * std::pow(trial / 200.0, 2);  // inside to far outside the region
    Vector12 x = x0;
    for (int i = kVx; i < kNx; ++i) x[i] += scale * n01(rng);
    KktReport fast, complete;
    checker_.theta(*e, x, refs, Vector6::Zero());
    const bool ok = checker_.nonlinearTest(*e, x, refs, Vector6::Zero(), fast);
    full_checker.theta(*e, x, refs, Vector6::Zero());
    full_checker.nonlinearTest(*e, x, refs, Vector6::Zero(), complete);
    if (complete.result == CheckResult::kNonFinite) continue;
    ASSERT_LE(complete.stationarity, 1e9) << trial;  // the reference pass ran to the end
    if (complete.stationarity <= give_up) {
      ++below;
      EXPECT_DOUBLE_EQ(fast.stationarity, complete.stationarity) << trial;
      EXPECT_EQ(ok, complete.stationarity <= v.eps && complete.complementarity <= v.delta &&
                        complete.max_g <= v.tol_g)
          << trial;
    } else {
      ++above;
      EXPECT_FALSE(ok) << trial;
      EXPECT_EQ(fast.result, CheckResult::kStationarity) << trial;
      EXPECT_GT(fast.stationarity, give_up) << trial;
      EXPECT_LE(fast.stationarity, complete.stationarity) << trial;
    }
  }
  EXPECT_GT(below, 20);
  EXPECT_GT(above, 20);
}

// The Newton rows are the first input's rows of Z (Z' H Z)^-1 Z', Z a basis of the null space
// of the active rows (formed here densely from the local QP, without the builder's factors):
// the double law's to 1e-9, the element's (float) to its rounding.
TEST_F(LawTest, NewtonRowsAreTheReducedInverseHessianOfTheActiveSet) {
  const std::vector<Nominal> points = {{"takeoff", at(0, 0), {0, 0, 1.5}},
                                       {"lateral", at(0, 1.5), {2, 0, 1.5}},
                                       {"hover", at(0, 1.0), {0, 0, 1.0}}};
  int with_active = 0;
  for (const Nominal& pt : points) {
    SCOPED_TRACE(pt.name);
    DenseLaw law;
    auto e = makeElement(pt.x0, pt.target, 0.0, &law);
    const LocalQp& q = builder_.localQp();
    const int n = problem_.numInputs(), na = static_cast<int>(e->active.size());
    Eigen::MatrixXd ga(na, n);
    for (int i = 0; i < na; ++i) ga.row(i) = q.Gamma.row(e->active[i]);
    Eigen::MatrixXd z = Eigen::MatrixXd::Identity(n, n);
    if (na > 0) {
      Eigen::FullPivLU<Eigen::MatrixXd> lu(ga);
      z = lu.kernel();
      ASSERT_EQ(z.cols(), n - na);
      ++with_active;
    }
    const Eigen::MatrixXd reduced = z * (z.transpose() * q.H * z).inverse() * z.transpose();
    ASSERT_EQ(law.newton.rows(), 4);
    ASSERT_EQ(law.newton.cols(), n);
    EXPECT_LT((law.newton - reduced.topRows(4)).cwiseAbs().maxCoeff(),
              1e-9 * reduced.topRows(4).cwiseAbs().maxCoeff());
    // Rounded to the nearest float (or flushed to 0 below the smallest normal float).
    ASSERT_EQ(e->newton.rows(), 4);
    ASSERT_EQ(e->newton.cols(), n);
    const Eigen::ArrayXXd err = (e->newton.cast<double>() - law.newton).array().abs();
    EXPECT_TRUE((err <= 0x1p-24 * law.newton.array().abs() + 0x1p-126).all())
        << "largest rounding error " << err.maxCoeff();
  }
  EXPECT_GE(with_active, 1);
}

// The nonlinear test's Lagrangian gradient is the central difference of the NLP's Lagrangian
// L(U) = J(U) + sum_r lam_r g_r(U) over the state rows (the rollout's) and the input rows,
// and its complementarity is max_r |lam_r g_r|: ground truth from the problem's cost and
// constraints, for multipliers on a few state and input rows of several steps (the test's
// sparse walk over the rows with a multiplier) and a disturbance.
TEST_F(LawTest, TheNonlinearTestsGradientIsTheLagrangiansDifference) {
  const int N = problem_.horizon(), n = problem_.numInputs(), ns = problem_.numStateRows();
  const int m = ns + 2 * n;
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  Vector6 d;
  d << 0.3, -0.2, 0.5, 0.01, -0.02, 0.005;
  for (int trial = 0; trial < 5; ++trial) {
    Vector12 x0 = at(0.1 * trial, 1.5, 0.4);
    x0[kRoll] = 0.2;
    x0[kYaw] = 0.7 * trial;
    x0.segment<3>(kWx) = Eigen::Vector3d(0.5, -0.3, 0.2);
    const Eigen::VectorXd refs = problem_.constantReference(Eigen::Vector3d(1, -0.5, 2), 0.3);
    Eigen::VectorXd U = problem_.UHover();
    for (int j = 0; j < n; ++j)
      U[j] += 0.2 * (u01(rng) - 0.5) * (problem_.UMax()[j] - problem_.UMin()[j]);
    Eigen::VectorXd lam = Eigen::VectorXd::Zero(m);
    for (int r : {3, ns / 2 + 1, ns - 1, ns + 5, ns + n + 9}) lam[r] = 0.5 + u01(rng);
    const Eigen::VectorXd diag = Eigen::VectorXd::Ones(n);
    KktReport report;
    checker_.nonlinearTestAt(U, lam, diag, x0, refs, d, report);
    ASSERT_NE(report.result, CheckResult::kNonFinite);
    const Eigen::VectorXd grad = checker_.lastGradient();
    Trajectory t(N);
    Eigen::VectorXd g(ns);
    auto lagrangian = [&](const Eigen::VectorXd& u, double* comp) {
      rolloutStates(problem_.model(), x0, u, t.x, d);
      problem_.stateConstraints(t.x, g);
      double l = problem_.cost(t.x, refs, u, d), c = 0.0;
      for (int r = 0; r < m; ++r) {
        const double gr = r < ns       ? g[r]
                          : r < ns + n ? u[r - ns] - problem_.UMax()[r - ns]
                                       : problem_.UMin()[r - ns - n] - u[r - ns - n];
        l += lam[r] * gr;
        c = std::max(c, std::fabs(lam[r] * gr));
      }
      if (comp) *comp = c;
      return l;
    };
    double comp = 0.0;
    lagrangian(U, &comp);
    EXPECT_NEAR(report.complementarity, comp, 1e-12 * std::max(1.0, comp));
    double worst = 0.0, largest = 0.0;
    for (int j = 0; j < n; ++j) {
      const double h = 1e-6 * (problem_.UMax()[j] - problem_.UMin()[j]);
      Eigen::VectorXd up = U, um = U;
      up[j] += h;
      um[j] -= h;
      const double fd = (lagrangian(up, nullptr) - lagrangian(um, nullptr)) / (2 * h);
      worst = std::max(worst, std::fabs(fd - grad[j]));
      largest = std::max(largest, std::fabs(grad[j]));
    }
    EXPECT_LT(worst, 1e-5 * std::max(1.0, largest)) << "trial " << trial;
  }
}

// Away from an element's nominal point, the Newton step brings the command closer to the NLP
// re-solved at that point (ground truth) than the law's input: at states perturbed in tilt,
// rates and velocity (where the thrust that holds altitude curves like 1 / cos), every one
// the element still serves. The step of the float Newton rows is the double rows' to their
// rounding.
TEST_F(LawTest, TheNewtonStepMovesTheCommandTowardsTheResolvedNlp) {
  const Vector12 x0 = at(0, 1.5);
  const Eigen::Vector3d target(1, 0, 1.5);
  DenseLaw law;
  auto e = makeElement(x0, target, 0.0, &law);
  const Eigen::VectorXd refs = problem_.constantReference(target, 0.0);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n01(0.0, 1.0);
  const Vector4 range = problem_.UMax().head<4>() - problem_.UMin().head<4>();
  double law_error = 0.0, newton_error = 0.0;
  int served = 0, closer = 0;
  for (int trial = 0; trial < 40; ++trial) {
    Vector12 x = x0;
    x[kRoll] += 0.05 * n01(rng);
    x[kPitch] += 0.05 * n01(rng);
    x.segment<3>(kWx) += 0.1 * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
    x.segment<3>(kVx) += 0.1 * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
    KktReport report;
    if (!checker_.check(*e, x, refs, Vector6::Zero(), report)) continue;
    const Vector4 u_newton = checker_.control(*e);
    ASSERT_TRUE(law_checker_.check(*e, x, refs, Vector6::Zero(), report));
    const Vector4 u_law = law_checker_.control(*e);
    const Eigen::VectorXd& grad = checker_.lastGradient();
    const Vector4 u_double = (u_law - law.newton * grad)
                                 .cwiseMax(problem_.UMin().head<4>())
                                 .cwiseMin(problem_.UMax().head<4>());
    const Vector4 rounding = 1e-7 * (law.newton.cwiseAbs() * grad.cwiseAbs()).array() + 1e-12;
    EXPECT_TRUE(((u_newton - u_double).cwiseAbs().array() <= rounding.array()).all())
        << (u_newton - u_double).transpose();
    ASSERT_EQ(nlp_.solve(x, refs, e->U), NlpStatus::kSolved);
    const Vector4 u_star = nlp_.solution().head<4>();
    const double el = (u_law - u_star).cwiseQuotient(range).norm();
    const double en = (u_newton - u_star).cwiseQuotient(range).norm();
    law_error += el;
    newton_error += en;
    closer += en < el ? 1 : 0;
    ++served;
  }
  ASSERT_GE(served, 10);
  EXPECT_GE(closer, served * 9 / 10) << closer << " of " << served;
  // 0.05 measured.
  EXPECT_LT(newton_error, 0.2 * law_error) << "Newton " << newton_error << ", law " << law_error;
}

// A corrupt element whose Lagrangian gradient is not finite (a fuzz find: its NaN passed
// the stationarity comparisons unseen and then made the Newton step NaN) is not valid; and a
// step that is not finite is not taken.
TEST_F(LawTest, ANonFiniteGradientIsNotValidAndNoNanCommandIsMade) {
  const Vector12 x0 = at(0, 1.5);
  const Eigen::Vector3d target(1, 0, 1.5);
  auto e = makeElement(x0, target, 0.0);
  const Eigen::VectorXd refs = problem_.constantReference(target, 0.0);
  Vector12 x = x0;
  x[kVx] += 0.05;  // off the nominal point: a non-zero Lagrangian gradient
  KktReport report;
  ASSERT_TRUE(law_checker_.check(*e, x, refs, Vector6::Zero(), report));
  const Vector4 u_law = law_checker_.control(*e);
  ASSERT_TRUE(checker_.check(*e, x, refs, Vector6::Zero(), report));
  // The multipliers enter the gradient only: one that is NaN makes it NaN (the loader refuses
  // such a file; the check must not rely on that).
  ASSERT_GT(e->l.size(), 0);
  e->l[0] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(checker_.check(*e, x, refs, Vector6::Zero(), report));
  EXPECT_EQ(report.result, CheckResult::kNonFinite) << toString(report.result);
  // The Newton rows: a NaN row entry gives a NaN step, which is not taken.
  auto f = makeElement(x0, target, 0.0);
  ASSERT_TRUE(checker_.check(*f, x, refs, Vector6::Zero(), report));
  f->newton(0, 0) = std::numeric_limits<float>::quiet_NaN();
  const Vector4 u = checker_.control(*f);
  EXPECT_TRUE(u.allFinite()) << u.transpose();
  EXPECT_TRUE(u == u_law) << u.transpose() << " vs " << u_law.transpose();
}

TEST_F(LawTest, TableQueriesInLruOrderAndEvicts) {
  ControllerTable table(problem_, 2);
  auto a = makeElement(at(0, 1.0), {0, 0, 1.0});  // hover at 1 m
  auto b = makeElement(at(0, 0), {0, 0, 1.5});    // takeoff
  auto c = makeElement(at(0, 1.5), {0, 0, 0});    // landing
  EXPECT_EQ(table.insert(std::move(a), 1.0), nullptr);
  EXPECT_EQ(table.insert(std::move(b), 2.0), nullptr);
  ASSERT_EQ(table.size(), 2);
  EXPECT_EQ(table.elements()[0]->id, 2u);  // most recent first
  EXPECT_EQ(table.elements()[1]->id, 1u);

  // Query at element 1's nominal point: the first valid element in LRU order wins.
  const Eigen::VectorXd refs1 = problem_.constantReference({0, 0, 1.0}, 0.0);
  int expected = -1;
  for (int i = 0; i < table.size() && expected < 0; ++i) {
    KktReport r;
    if (checker_.check(*table.elements()[i], at(0, 1.0), refs1, Vector6::Zero(), r))
      expected = static_cast<int>(table.elements()[i]->id);
  }
  ASSERT_GE(expected, 1);
  QueryResult q = table.query(at(0, 1.0), refs1, Vector6::Zero(), 3.0);
  ASSERT_TRUE(q.found);
  EXPECT_EQ(static_cast<int>(q.id), expected);
  EXPECT_EQ(table.elements()[0]->id, q.id);  // moved to the front
  EXPECT_DOUBLE_EQ(table.elements()[0]->last_used_s, 3.0);

  // A third element evicts the least recently used one.
  const std::uint32_t lru = table.elements()[1]->id;
  auto evicted = table.insert(std::move(c), 4.0);
  ASSERT_NE(evicted, nullptr);
  EXPECT_EQ(evicted->id, lru);
  EXPECT_EQ(table.size(), 2);
  EXPECT_EQ(table.evictions(), 1);
  EXPECT_EQ(table.elements()[0]->id, 3u);

  // A state no element covers: no element found, all checked.
  Vector12 odd = at(5, 3, -0.9);
  odd[kRoll] = 0.5;
  q = table.query(odd, problem_.constantReference({-3, 2, 0.5}, 2.0), Vector6::Zero(), 5.0);
  EXPECT_FALSE(q.found);
  EXPECT_EQ(q.checked, 2);
}

class TableFileTest : public LawTest {
 protected:
  std::string path_ = ::testing::TempDir() + "npe_table_test.bin";
  void TearDown() override { std::remove(path_.c_str()); }
  std::string readAll() { return test::readFile(path_); }
  void writeAll(const std::string& s) { test::writeFile(path_, s); }
  std::string refusal() {
    ControllerTable t(problem_, 10);
    std::string error;
    EXPECT_FALSE(loadTableInto(path_, problem_, t, &error));
    EXPECT_EQ(t.size(), 0);
    EXPECT_EQ(error.find('\n'), std::string::npos);
    return error;
  }
};

TEST_F(TableFileTest, RoundTripGivesIdenticalCommands) {
  ControllerTable table(problem_, 10);
  table.insert(makeElement(at(0, 0), {0, 0, 1.5}), 1.0);
  table.insert(makeElement(at(0, 1.5), {2, 0, 1.5}), 2.0);
  table.insert(makeElement(at(0, 1.5), {0, 0, 0}), 3.0);
  std::string error;
  ASSERT_TRUE(saveTable(path_, table, problem_, &error)) << error;
  ControllerTable loaded(problem_, 10);
  ASSERT_TRUE(loadTableInto(path_, problem_, loaded, &error)) << error;
  ASSERT_EQ(loaded.size(), table.size());
  for (int i = 0; i < table.size(); ++i) {
    EXPECT_EQ(loaded.elements()[i]->id, table.elements()[i]->id);
    EXPECT_EQ(loaded.elements()[i]->last_used_s, table.elements()[i]->last_used_s);
  }
  EXPECT_EQ(loaded.nextId(), table.nextId());
  std::mt19937_64 rng(3);
  std::normal_distribution<double> n01(0.0, 1.0);
  for (int trial = 0; trial < 30; ++trial) {
    Vector12 x = trial % 2 ? at(0, 1.5) : at(0, 0);
    for (int i = 0; i < 12; ++i) x[i] += 0.01 * n01(rng);
    const Eigen::VectorXd refs = problem_.constantReference({0, 0, trial % 2 ? 0.0 : 1.5}, 0.0);
    const QueryResult a = table.query(x, refs, Vector6::Zero(), 10.0 + trial);
    const QueryResult b = loaded.query(x, refs, Vector6::Zero(), 10.0 + trial);
    ASSERT_EQ(a.found, b.found);
    EXPECT_EQ(a.id, b.id);
    EXPECT_EQ(a.u, b.u);  // bit for bit
  }
}

TEST_F(TableFileTest, BadFilesAreRefusedWithAReason) {
  ControllerTable table(problem_, 10);
  table.insert(makeElement(at(0, 0), {0, 0, 1.5}), 1.0);
  std::string error;
  ASSERT_TRUE(saveTable(path_, table, problem_, &error)) << error;
  const std::string good = readAll();

  writeAll(good.substr(0, good.size() / 2));
  EXPECT_NE(refusal().find("checksum"), std::string::npos);
  writeAll(good.substr(0, 20));
  EXPECT_NE(refusal().find("truncated"), std::string::npos);
  std::string flipped = good;
  flipped[good.size() / 3] ^= 0x10;
  writeAll(flipped);
  EXPECT_NE(refusal().find("checksum"), std::string::npos);
  std::string magic = good;
  magic[0] = 'X';
  writeAll(magic);
  EXPECT_NE(refusal().find("magic"), std::string::npos);
  std::remove(path_.c_str());
  EXPECT_NE(refusal().find("cannot open"), std::string::npos);

  // Another configuration (different Q): signature mismatch.
  writeAll(good);
  NpeSettings other = settings_;
  other.weights.q[0] = 20.0;
  const MpcProblem other_problem(other, other.model.horizon);
  ControllerTable t(other_problem, 10);
  EXPECT_FALSE(loadTableInto(path_, other_problem, t, &error));
  EXPECT_NE(error.find("signature"), std::string::npos) << error;
  // The good file still loads.
  ControllerTable ok(problem_, 10);
  EXPECT_TRUE(loadTableInto(path_, problem_, ok, &error)) << error;
  EXPECT_EQ(ok.size(), 1);
}

// An elastic element's rows survive the file (its commands bit for bit); elastic rows that are
// not ascending state rows, or that are also active, are refused; and a table of the elastic
// NLP is another formulation than one without it (signature).
TEST_F(TableFileTest, ElasticRowsRoundTripAndBadOnesAreRefused) {
  Vector12 x0 = at(0.0, 1.5);
  x0[kRoll] = settings_.bounds.roll_max_rad + 0.05;
  x0[kWx] = 1.0;
  const Eigen::VectorXd refs = problem_.constantReference({0.0, -2.0, 1.5}, 0.0);
  ASSERT_EQ(nlp_.solve(x0, refs, problem_.UHover()), NlpStatus::kElastic);
  auto e = std::make_unique<TableElement>();
  BuildInfo info;
  ASSERT_TRUE(builder_.build(x0, refs, Vector6::Zero(), nlp_.solution(), *e, info));
  ASSERT_GE(e->elastic.size(), 2u);
  ASSERT_FALSE(e->active.empty());
  const std::vector<int> elastic = e->elastic, active = e->active;
  ControllerTable table(problem_, 10);
  table.insert(std::move(e), 1.0);
  std::string error;
  ASSERT_TRUE(saveTable(path_, table, problem_, &error)) << error;
  ControllerTable loaded(problem_, 10);
  ASSERT_TRUE(loadTableInto(path_, problem_, loaded, &error)) << error;
  EXPECT_EQ(loaded.elements()[0]->elastic, elastic);
  const QueryResult a = table.query(x0, refs, Vector6::Zero(), 2.0);
  const QueryResult b = loaded.query(x0, refs, Vector6::Zero(), 2.0);
  ASSERT_TRUE(a.found);
  ASSERT_TRUE(b.found);
  EXPECT_EQ(a.u, b.u);

  // The first elastic index: after the header (40 bytes), the element's id, importance, x0,
  // references, d, U*, k, active count and rows, and the elastic count.
  const std::string good = readAll();
  const int N = problem_.horizon(), n = problem_.numInputs();
  const std::size_t at_elastic =
      40 + 4 + 8 + 8 * (kNx + kRefPerStep * N + kNd + 2 * n) + 4 + 4 * active.size() + 4;
  std::int32_t stored = -1;
  std::memcpy(&stored, good.data() + at_elastic, 4);
  ASSERT_EQ(stored, elastic[0]);
  auto withFirst = [&](std::int32_t v) {
    std::string bad = good;
    std::memcpy(&bad[at_elastic], &v, 4);
    const std::uint64_t sum = fnv1a(bad.data(), bad.size() - 8);
    std::memcpy(&bad[bad.size() - 8], &sum, 8);
    return bad;
  };
  // Out of range, negative, a repeat of the next one, and an active state row (if any).
  std::vector<std::int32_t> bad_values = {problem_.numStateRows(), -1, elastic[1]};
  for (int r : active)
    if (r < problem_.numStateRows() && r < elastic[1]) bad_values.push_back(r);
  for (const std::int32_t v : bad_values) {
    writeAll(withFirst(v));
    EXPECT_NE(refusal().find("bad elastic row indices"), std::string::npos) << v;
  }
  writeAll(good);
  NpeSettings hard = settings_;
  hard.nlp.elastic = false;
  const MpcProblem hard_problem(hard, hard.model.horizon);
  ControllerTable t(hard_problem, 10);
  EXPECT_FALSE(loadTableInto(path_, hard_problem, t, &error));
  EXPECT_NE(error.find("signature"), std::string::npos) << error;
}

// Issue 11's size target: an element <= 24 kB in memory (TableElement::bytes) and in the
// table file, for elements with nothing active, with active state rows (the climb at the
// velocity bound) and with active input rows.
TEST_F(TableFileTest, ElementsAreCompact) {
  ControllerTable table(problem_, 10);
  const std::vector<Nominal> points = {{"takeoff", at(0, 0), {0, 0, 1.5}},
                                       {"landing", at(0, 1.5), {0, 0, 0}},
                                       {"lateral", at(0, 1.5), {2, 0, 1.5}},
                                       {"hover", at(0, 1.0), {0, 0, 1.0}}};
  std::size_t most = 0;
  int most_active = 0;
  for (const Nominal& pt : points) {
    auto e = makeElement(pt.x0, pt.target);
    std::printf("%s: %zu active rows, %zu bytes\n", pt.name, e->active.size(), e->bytes());
    EXPECT_LE(e->bytes(), 24000u) << pt.name;
    // At least the float law itself: K, L and the linearisation.
    EXPECT_GE(e->bytes(), sizeof(float) * (e->K.size() + e->L.size() + e->lin.size()));
    most = std::max(most, e->bytes());
    most_active = std::max(most_active, static_cast<int>(e->active.size()));
    table.insert(std::move(e), 1.0);
  }
  EXPECT_GT(most_active, 0);
  std::string error;
  ASSERT_TRUE(saveTable(path_, table, problem_, &error)) << error;
  const std::size_t header = 40, trailer = 8;
  const double per_element =
      static_cast<double>(readAll().size() - header - trailer) / table.size();
  std::printf("file: %zu bytes, %.0f bytes per element\n", readAll().size(), per_element);
  EXPECT_LE(per_element, 24000.0);
}

// A file of an older format is refused with a one-line reason naming both versions: 3 (dense
// elements), 4 (which two lines of development both wrote: dense elements with the Newton
// rows, and compact elements without them), 5 (the linearisation with its constant
// entries) and 6 (K and L with the columns of x0's position).
TEST_F(TableFileTest, AnOlderFormatIsRefused) {
  ControllerTable table(problem_, 10);
  table.insert(makeElement(at(0, 0), {0, 0, 1.5}), 1.0);
  std::string error;
  ASSERT_TRUE(saveTable(path_, table, problem_, &error)) << error;
  const std::string saved = readAll();
  for (const std::uint32_t old_version : {3u, 4u, 5u, 6u}) {
    std::string bytes = saved;
    std::memcpy(&bytes[8], &old_version, 4);
    // Re-seal the checksum, so that the version is what the loader refuses.
    std::uint64_t h = 1469598103934665603ull;
    for (std::size_t i = 0; i + 8 < bytes.size(); ++i) {
      h ^= static_cast<unsigned char>(bytes[i]);
      h *= 1099511628211ull;
    }
    std::memcpy(&bytes[bytes.size() - 8], &h, 8);
    writeAll(bytes);
    const std::string reason = refusal();
    const std::string expected = "format version " + std::to_string(old_version) +
                                 ", this build reads " + std::to_string(kTableFileVersion);
    EXPECT_NE(reason.find(expected), std::string::npos) << reason;
  }
}

}  // namespace
}  // namespace npe
