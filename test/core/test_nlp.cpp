// NLP (paper eq. 1) solved with NLopt: feasibility and first-order KKT conditions checked
// against finite differences of the cost and constraints (ground truth), with the
// multipliers taken from the local QP at theta = 0 (doc/formulation.md "NLP").
#include "npe_control/core/local_law.h"
#include "npe_control/core/local_qp.h"
#include "npe_control/core/nlp.h"
#include "npe_control/core/qp_solver.h"
#include "npe_control/core/validity.h"

#include <gtest/gtest.h>

#include "../common/numdiff.h"
#include "../common/test_util.h"

#include <cstring>
#include <random>

namespace npe {
namespace {

using test::centralDifference;
using test::kConfig;
using test::numericalJacobian;

struct Case {
  const char* name;
  Vector12 x0;
  Eigen::Vector3d target;
  double yaw;
  /// Non-zero: the reference accelerates from x0's position and velocity at this rate [m/s^2]
  /// (target unused), so that the step targets take the acceleration.
  Eigen::Vector3d accel = Eigen::Vector3d::Zero();
};

Eigen::VectorXd referenceOf(const MpcProblem& p, const Case& c) {
  if (c.accel.isZero()) return p.constantReference(c.target, c.yaw);
  Eigen::VectorXd refs = Eigen::VectorXd::Zero(12 * p.horizon());
  const double dt = p.settings().model.dt_s;
  for (int k = 0; k < p.horizon(); ++k) {
    const double t = (k + 1) * dt;
    refs.segment<3>(12 * k + kPx) =
        c.x0.segment<3>(kPx) + c.x0.segment<3>(kVx) * t + 0.5 * c.accel * t * t;
    refs.segment<3>(12 * k + kVx) = c.x0.segment<3>(kVx) + c.accel * t;
    refs[12 * k + kYaw] = c.yaw;
  }
  return refs;
}

std::vector<Case> cases() {
  std::vector<Case> c;
  Vector12 ground = Vector12::Zero();
  c.push_back({"takeoff", ground, {0, 0, 1.5}, 0.0});
  Vector12 high = Vector12::Zero();
  high[kPz] = 1.5;
  c.push_back({"landing", high, {0, 0, 0.0}, 0.0});
  c.push_back({"lateral_step", high, {2.0, 0.0, 1.5}, 0.0});
  Vector12 moving = high;
  moving[kVx] = 2.0;
  moving[kVy] = -0.5;
  moving[kPitch] = 0.2;
  moving[kYaw] = 0.4;
  c.push_back({"moving_yawed", moving, {0.0, 1.0, 1.0}, 1.0});
  c.push_back({"accelerating", moving, {0, 0, 0}, 0.4, {-3.0, 2.0, 0.5}});
  return c;
}

// Independent evaluation of the NLP's functions, with the model's step only.
struct Functions {
  const MpcProblem& p;
  Vector12 x0;
  Eigen::VectorXd refs;
  std::vector<Vector12, Eigen::aligned_allocator<Vector12>> states(const Eigen::VectorXd& U) const {
    std::vector<Vector12, Eigen::aligned_allocator<Vector12>> x(p.horizon() + 1);
    x[0] = x0;
    for (int k = 0; k < p.horizon(); ++k) x[k + 1] = p.model().step(x[k], U.segment<4>(4 * k));
    return x;
  }
  double cost(const Eigen::VectorXd& U) const { return p.cost(states(U), refs, U); }
  Eigen::VectorXd g(const Eigen::VectorXd& U) const {
    Eigen::VectorXd out(p.numStateRows());
    p.stateConstraints(states(U), out);
    return out;
  }
};

class NlpTest : public ::testing::Test {
 protected:
  NlpTest() : settings_(loadSettings(kConfig)), problem_(settings_, settings_.model.horizon) {}
  NpeSettings settings_;
  MpcProblem problem_;
};

TEST_F(NlpTest, SolutionIsFeasibleAndSatisfiesKkt) {
  NlpSolver nlp(problem_);
  const int n = problem_.numInputs(), ns = problem_.numStateRows();
  LocalQp lqp;
  QpSolver qp(n, ns + 2 * n);
  for (const Case& c : cases()) {
    SCOPED_TRACE(c.name);
    const Eigen::VectorXd refs = referenceOf(problem_, c);
    ASSERT_EQ(nlp.solve(c.x0, refs, problem_.UHover()), NlpStatus::kSolved)
        << nlp.info().nlopt_message;
    const Eigen::VectorXd U = nlp.solution();
    const Functions fn{problem_, c.x0, refs};

    // Primal feasibility, from an independent rollout.
    EXPECT_LE(fn.g(U).maxCoeff(), 1e-6);
    EXPECT_LE((U - problem_.UMax()).maxCoeff(), 1e-12);
    EXPECT_LE((problem_.UMin() - U).maxCoeff(), 1e-12);
    EXPECT_NEAR(nlp.info().cost, fn.cost(U), 1e-9 * (1 + fn.cost(U)));

    // Multipliers: the local QP at theta = 0 (acceptance test: |Ubar(0)| <= 1e-3).
    buildLocalQp(problem_, c.x0, refs, Vector6::Zero(), U, lqp);
    ASSERT_EQ(qp.solve(lqp.H, lqp.h0, lqp.Gamma, lqp.gamma0), QpStatus::kOptimal);
    EXPECT_LE(qp.solution().cwiseAbs().maxCoeff(), settings_.nlp.accept_max_ubar);
    const Eigen::VectorXd lam = qp.multipliers();
    EXPECT_GE(lam.minCoeff(), -1e-9);

    // Gradients by central differences (ground truth, not the solver's own).
    const double h = 1e-6;
    Eigen::VectorXd grad_j(n);
    Eigen::MatrixXd grad_g(ns, n);
    const auto cost = [&](const Eigen::VectorXd& u) { return fn.cost(u); };
    for (int j = 0; j < n; ++j) grad_j[j] = centralDifference(cost, U, j, h);
    grad_g = numericalJacobian([&](const Eigen::VectorXd& u) { return fn.g(u); }, U, h);
    // Lagrangian gradient: dJ/dU + sum lam_i dg_i/dU + lam_u+ - lam_u-.
    const Eigen::VectorXd dl =
        grad_j + grad_g.transpose() * lam.head(ns) + lam.segment(ns, n) - lam.segment(ns + n, n);
    // Scaled as the validity test scales it: per input, by H_ii (u_max - u_min).
    double worst = 0.0;
    for (int i = 0; i < n; ++i)
      worst = std::max(
          worst, std::fabs(dl[i]) / (lqp.H(i, i) * (problem_.UMax()[i] - problem_.UMin()[i])));
    EXPECT_LT(worst, 1e-4) << "|dL/dU| = " << dl.cwiseAbs().maxCoeff()
                           << ", |dJ/dU| = " << grad_j.cwiseAbs().maxCoeff();
    // Complementarity on every row (state rows and input bounds).
    const Eigen::VectorXd gs = fn.g(U);
    for (int i = 0; i < ns; ++i) EXPECT_LT(std::fabs(lam[i] * gs[i]), 1e-6) << "row " << i;
    for (int i = 0; i < n; ++i) {
      EXPECT_LT(std::fabs(lam[ns + i] * (U[i] - problem_.UMax()[i])), 1e-6);
      EXPECT_LT(std::fabs(lam[ns + n + i] * (problem_.UMin()[i] - U[i])), 1e-6);
    }
    std::printf("%-13s evals %3d  time %6.2f ms  active %2zu  scaled |dL/dU| %.2e\n", c.name,
                nlp.info().evaluations, nlp.info().solve_time_ms, qp.activeSet().size(), worst);
  }
}

// The Gauss-Newton SQP (nlp.sqp_max_iterations) against SLSQP alone, at states from
// mid-manoeuvre (speeds to 2.5 m/s, tilts to 0.5 rad, rates to 2 rad/s) towards steps of up
// to 2 m, half of them with an external force and torque. The SQP's point passes the
// acceptance test (re-solved local QP: |Ubar| <= 1e-3); it is SLSQP's (inputs within 2e-3 of
// each range, cost no higher) but on at most 2 % of the starts, where the two found
// different local minima of this non-convex NLP (cost within 1 % of SLSQP's); and the SQP
// converges on 90 % of the starts (else SLSQP runs).
TEST_F(NlpTest, TheSqpReachesSlsqpsPoint) {
  NpeSettings slsqp_only = settings_;
  slsqp_only.nlp.sqp_max_iterations = 0;
  const MpcProblem slsqp_problem(slsqp_only, slsqp_only.model.horizon);
  NlpSolver sqp(problem_), slsqp(slsqp_problem);
  ASSERT_GT(settings_.nlp.sqp_max_iterations, 0);
  LocalQp lqp;
  QpSolver qp(problem_.numInputs(), problem_.numStateRows() + 2 * problem_.numInputs());
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int both = 0, converged = 0, sqp_evaluations = 0, slsqp_evaluations = 0, elsewhere = 0;
  double worst_cost_ratio = 1.0;
  double sqp_ms = 0.0, slsqp_ms = 0.0;
  const int trials = 200;
  for (int trial = 0; trial < trials; ++trial) {
    Vector12 x0 = Vector12::Zero();
    x0[kPz] = 1.5;
    for (int i = 0; i < 3; ++i) {
      x0[kVx + i] = (i == 2 ? 0.8 : 2.5) * u(rng);
      x0[kWx + i] = 2.0 * u(rng);
    }
    x0[kRoll] = 0.5 * u(rng);
    x0[kPitch] = 0.5 * u(rng);
    x0[kYaw] = 3.0 * u(rng);
    const Eigen::Vector3d target(2.0 * u(rng), 2.0 * u(rng), 1.5 + 0.5 * u(rng));
    const Eigen::VectorXd refs = problem_.constantReference(target, 3.0 * u(rng));
    Vector6 d;  // an external force [N] and torque [N m], every other trial
    d << 2.0 * u(rng), 2.0 * u(rng), 2.0 * u(rng), 0.05 * u(rng), 0.05 * u(rng), 0.02 * u(rng);
    if (trial % 2 == 0) d.setZero();
    const NlpStatus a = sqp.solve(x0, refs, problem_.UHover(), d);
    const NlpStatus b = slsqp.solve(x0, refs, problem_.UHover(), d);
    if (sqp.info().sqp_converged) {
      ++converged;
      EXPECT_EQ(a, NlpStatus::kSolved);
    }
    if (a != NlpStatus::kSolved || b != NlpStatus::kSolved) continue;
    ++both;
    sqp_evaluations += sqp.info().evaluations;
    slsqp_evaluations += slsqp.info().evaluations;
    sqp_ms += sqp.info().solve_time_ms;
    slsqp_ms += slsqp.info().solve_time_ms;
    const Eigen::VectorXd range = problem_.UMax() - problem_.UMin();
    const double apart =
        (sqp.solution() - slsqp.solution()).cwiseQuotient(range).cwiseAbs().maxCoeff();
    const double cost_ratio = sqp.info().cost / slsqp.info().cost;
    if (apart > 2e-3) {  // another local minimum of the (non-convex) NLP
      ++elsewhere;
      worst_cost_ratio = std::max(worst_cost_ratio, cost_ratio);
      std::printf("trial %d: %.3g of a range apart, cost ratio %.5f\n", trial, apart, cost_ratio);
    } else {
      EXPECT_LE(cost_ratio, 1.0 + 1e-6) << "trial " << trial;
    }
    // The element builder's acceptance test, by a re-solved local QP at the SQP's point.
    buildLocalQp(problem_, x0, refs, d, sqp.solution(), lqp);
    ASSERT_EQ(qp.solve(lqp.H, lqp.h0, lqp.Gamma, lqp.gamma0), QpStatus::kOptimal);
    EXPECT_LE(qp.solution().cwiseAbs().maxCoeff(), settings_.nlp.accept_max_ubar)
        << "trial " << trial;
  }
  std::printf("both solved %d of %d, SQP converged %d; evaluations %d / %d, %.1f / %.1f ms\n", both,
              trials, converged, sqp_evaluations, slsqp_evaluations, sqp_ms, slsqp_ms);
  EXPECT_GE(converged, 9 * trials / 10);
  EXPECT_LE(elsewhere, trials / 50);
  EXPECT_LE(worst_cost_ratio, 1.01);
}

// The SQP's last subproblem is the local QP about its point: an element built from it is
// the element built from scratch, bit for bit.
TEST_F(NlpTest, AnElementFromTheSqpsLocalQpIsTheOneBuiltFromScratch) {
  NlpSolver nlp(problem_);
  ElementBuilder builder(problem_);
  int compared = 0;
  for (const Case& c : cases()) {
    SCOPED_TRACE(c.name);
    const Eigen::VectorXd refs = referenceOf(problem_, c);
    ASSERT_EQ(nlp.solve(c.x0, refs, problem_.UHover()), NlpStatus::kSolved);
    if (!nlp.localQpAtSolution()) continue;  // SLSQP gave this point
    TableElement fresh, reused;
    BuildInfo info_fresh, info_reused;
    ASSERT_TRUE(builder.build(c.x0, refs, Vector6::Zero(), nlp.solution(), fresh, info_fresh));
    ASSERT_TRUE(builder.build(c.x0, refs, Vector6::Zero(), nlp.solution(), reused, info_reused,
                              nullptr, nlp.localQpAtSolution()));
    EXPECT_EQ(fresh.active, reused.active);
    EXPECT_TRUE(fresh.k == reused.k);
    EXPECT_TRUE(fresh.K == reused.K);
    EXPECT_TRUE(fresh.L == reused.L);
    EXPECT_TRUE(fresh.lin == reused.lin);
    EXPECT_TRUE(fresh.dev_u == reused.dev_u);
    EXPECT_TRUE(fresh.newton == reused.newton);
    ++compared;
  }
  EXPECT_GE(compared, 3);
}

TEST_F(NlpTest, TakeoffActivatesTheVerticalVelocityBound) {
  NlpSolver nlp(problem_);
  const Eigen::VectorXd refs = problem_.constantReference({0, 0, 1.5}, 0.0);
  ASSERT_EQ(nlp.solve(Vector12::Zero(), refs, problem_.UHover()), NlpStatus::kSolved);
  const Functions fn{problem_, Vector12::Zero(), refs};
  const auto x = fn.states(nlp.solution());
  double vz_max = 0.0;
  for (const auto& xi : x) vz_max = std::max(vz_max, xi[kVz]);
  EXPECT_NEAR(vz_max, settings_.bounds.velocity_max_mps[2], 1e-6);
  // Full thrust at the start: the upper input bound is active too.
  EXPECT_NEAR(nlp.solution()[0], problem_.UMax()[0], 1e-6);
}

TEST_F(NlpTest, PerturbedStartConvergesToTheSamePoint) {
  NlpSolver nlp(problem_);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0.0, 1.0);
  for (const Case& c : cases()) {
    SCOPED_TRACE(c.name);
    const Eigen::VectorXd refs = referenceOf(problem_, c);
    ASSERT_EQ(nlp.solve(c.x0, refs, problem_.UHover()), NlpStatus::kSolved);
    const Eigen::VectorXd U_ref = nlp.solution();
    for (int trial = 0; trial < 3; ++trial) {
      Eigen::VectorXd start = U_ref;
      for (int i = 0; i < start.size(); ++i)
        start[i] += 0.1 * (problem_.UMax()[i] - problem_.UMin()[i]) * noise(rng);
      ASSERT_EQ(nlp.solve(c.x0, refs, start), NlpStatus::kSolved);
      for (int i = 0; i < start.size(); ++i)
        EXPECT_NEAR(nlp.solution()[i], U_ref[i], 1e-3 * (problem_.UMax()[i] - problem_.UMin()[i]))
            << "input " << i;
    }
  }
}

TEST_F(NlpTest, InfeasibleStartIsReportedNotAccepted) {
  // Falling at 5 m/s with |vz| <= 1: no input brings vz inside the bound within the
  // first 20 ms step (max deceleration 9.81 m/s^2 gives 0.2 m/s per step). Without the
  // elastic NLP (nlp.elastic: false) the start is reported infeasible.
  settings_.nlp.elastic = false;
  const MpcProblem hard(settings_, settings_.model.horizon);
  NlpSolver nlp(hard);
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 3.0;
  x0[kVz] = -5.0;
  const NlpStatus st = nlp.solve(x0, problem_.constantReference({0, 0, 1.5}, 0), problem_.UHover());
  EXPECT_TRUE(st == NlpStatus::kInfeasible || st == NlpStatus::kTimeLimit) << toString(st);
  EXPECT_GT(nlp.info().max_violation, 1e-3);
  // The SQP's first subproblem has no solution: reported at once (no SLSQP), or with
  // nlp.slsqp_on_infeasible_start SLSQP runs and fails as well.
  ASSERT_FALSE(settings_.nlp.slsqp_on_infeasible_start);
  EXPECT_EQ(nlp.info().sqp_iterations, 1);
  EXPECT_EQ(std::string(nlp.info().nlopt_message).rfind("sqp:", 0), 0u) << nlp.info().nlopt_message;
  NpeSettings with_slsqp = settings_;
  with_slsqp.nlp.slsqp_on_infeasible_start = true;
  ASSERT_FALSE(with_slsqp.nlp.elastic);
  const MpcProblem problem(with_slsqp, with_slsqp.model.horizon);
  NlpSolver nlp_slsqp(problem);
  const NlpStatus st2 =
      nlp_slsqp.solve(x0, problem.constantReference({0, 0, 1.5}, 0), problem.UHover());
  EXPECT_TRUE(st2 == NlpStatus::kInfeasible || st2 == NlpStatus::kTimeLimit) << toString(st2);
  EXPECT_GT(nlp_slsqp.info().evaluations, nlp.info().evaluations);
  EXPECT_GT(nlp_slsqp.info().max_violation, 1e-3);
}

// The same start with the elastic NLP (the default): min J + sum_i rho c_i + eps c_i^2 / 2,
// c_i = max(0, g_i). Ground truth: that objective evaluated independently (the model's step,
// MpcProblem::cost and stateConstraints) is not lowered by any small move of the inputs inside
// their bounds, and the bounds stay violated (no input can satisfy them).
TEST_F(NlpTest, InfeasibleStartSolvesTheElasticNlp) {
  ASSERT_TRUE(settings_.nlp.elastic);
  NlpSolver nlp(problem_);
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 3.0;
  x0[kVz] = -5.0;
  const Eigen::VectorXd refs = problem_.constantReference({0, 0, 1.5}, 0);
  ASSERT_EQ(nlp.solve(x0, refs, problem_.UHover()), NlpStatus::kElastic)
      << nlp.info().nlopt_message;
  EXPECT_TRUE(nlp.info().elastic);
  EXPECT_TRUE(nlp.info().sqp_converged);
  EXPECT_GT(nlp.info().max_violation, 0.1);
  ASSERT_NE(nlp.localQpAtSolution(), nullptr);
  const Functions f{problem_, x0, refs};
  const double rho = settings_.nlp.elastic_linear, eps = settings_.nlp.elastic_quadratic;
  auto phi = [&](const Eigen::VectorXd& U) {
    const Eigen::VectorXd g = f.g(U);
    double p = f.cost(U);
    for (int i = 0; i < g.size(); ++i)
      if (g[i] > 0.0) p += g[i] * (rho + 0.5 * eps * g[i]);
    return p;
  };
  const Eigen::VectorXd U = nlp.solution();
  const double at = phi(U);
  // Full thrust is the best there is against the fall: its upper bound binds.
  EXPECT_NEAR(U[0], problem_.UMax()[0], 1e-6);
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n01(0.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    Eigen::VectorXd moved = U;
    const double size = trial < 100 ? 1e-3 : 1e-2;
    for (int i = 0; i < U.size(); ++i)
      moved[i] += size * (problem_.UMax()[i] - problem_.UMin()[i]) * n01(rng);
    moved = moved.cwiseMax(problem_.UMin()).cwiseMin(problem_.UMax());
    EXPECT_GE(phi(moved), at - 1e-7 * (1.0 + at)) << "trial " << trial;
  }
  // Its element's elastic rows are the rows the point violates, and the element passes both
  // validity tests at its own point.
  ElementBuilder builder(problem_);
  TableElement e;
  BuildInfo info;
  ASSERT_TRUE(
      builder.build(x0, refs, Vector6::Zero(), U, e, info, nullptr, nlp.localQpAtSolution()))
      << toString(info.status) << " |Ubar(0)| " << info.ubar0_inf;
  const Eigen::VectorXd g = f.g(U);
  std::vector<int> violated;
  for (int i = 0; i < g.size(); ++i)
    if (g[i] > settings_.nlp.accept_max_violation) violated.push_back(i);
  EXPECT_EQ(e.elastic, violated);
  ASSERT_FALSE(e.elastic.empty());
  ValidityChecker checker(problem_);
  KktReport report;
  EXPECT_TRUE(checker.check(e, x0, refs, Vector6::Zero(), report))
      << toString(report.result) << " row " << report.row << " value " << report.value;
}

TEST_F(NlpTest, NonFiniteInputIsRefused) {
  NlpSolver nlp(problem_);
  Vector12 x0 = Vector12::Zero();
  x0[kVx] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(nlp.solve(x0, problem_.constantReference({0, 0, 1}, 0), problem_.UHover()),
            NlpStatus::kInvalidInput);
  EXPECT_EQ(nlp.solve(Vector12::Zero(), Eigen::VectorXd::Zero(3), problem_.UHover()),
            NlpStatus::kInvalidInput);
}

// The step target is what the vehicle must do to follow the reference: at the target's attitude
// (reference yaw and velocity, zero rates) with the target input, the model accelerates at the
// reference's acceleration (backward difference of its velocities, a_1 = a_2), clamped, under
// the disturbance d and the drag. Ground truth: QuadrotorModel::derivative.
TEST_F(NlpTest, StepTargetAcceleratesTheModelAsTheReference) {
  ASSERT_TRUE(settings_.weights.reference_feedforward);
  ASSERT_GT(problem_.model().drag().minCoeff(), 0.0);
  const int N = problem_.horizon();
  const double dt = settings_.model.dt_s;
  const Eigen::Vector2d amax = settings_.weights.feedforward_accel_max_mps2;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> n01(0.0, 1.0);
  int clamped = 0;
  for (int trial = 0; trial < 20; ++trial) {
    // Even trials: independent velocities per step (accelerations far past the clamp); odd
    // trials: velocities changing by ~0.02 m/s a step (about 1 m/s^2, inside it).
    Eigen::VectorXd refs = Eigen::VectorXd::Zero(12 * N);
    Eigen::Vector3d v(n01(rng), n01(rng), 0.3 * n01(rng));
    for (int k = 0; k < N; ++k) {
      const Eigen::Vector3d dv(n01(rng), n01(rng), 0.3 * n01(rng));
      v = trial % 2 ? Eigen::Vector3d(v + 0.02 * dv) : dv;
      refs.segment<3>(12 * k + kVx) = v;
      refs[12 * k + kYaw] = 3.0 * n01(rng);
    }
    Vector6 d;
    for (int i = 0; i < kNd; ++i) d[i] = (i < 3 ? 1.0 : 0.02) * n01(rng);
    for (int k = 1; k <= N; ++k) {
      const StepTarget t = problem_.stepTarget(refs, k, d);
      const int hi = std::max(k, 2), lo = hi - 1;
      Eigen::Vector3d a =
          (refs.segment<3>(12 * (hi - 1) + kVx) - refs.segment<3>(12 * (lo - 1) + kVx)) / dt;
      if (a.head<2>().norm() > amax[0]) {
        a.head<2>() *= amax[0] / a.head<2>().norm();
        ++clamped;
      }
      a[2] = std::max(-amax[1], std::min(amax[1], a[2]));
      EXPECT_LT((t.accel - a).norm(), 1e-12);
      Vector12 x = Vector12::Zero();
      x.segment<3>(kVx) = refs.segment<3>(12 * (k - 1) + kVx);  // the drag at this velocity
      x[kRoll] = t.roll;
      x[kPitch] = t.pitch;
      x[kYaw] = refs[12 * (k - 1) + kYaw];
      const Vector4 u = problem_.inputTarget(refs, k, d);
      EXPECT_EQ(u[0], t.thrust);
      const Vector12 f = problem_.model().derivative(x, u, d);
      EXPECT_LT((f.segment<3>(kVx) - a).norm(), 1e-9) << "step " << k;
      EXPECT_LT(f.segment<3>(kWx).norm(), 1e-12);  // -tau_d cancels the disturbance torque
      const Vector12 r = problem_.reference(refs, k, d);
      EXPECT_EQ(r[kRoll], t.roll);
      EXPECT_EQ(r[kPitch], t.pitch);
      EXPECT_NEAR(t.lift, t.thrust * std::cos(t.roll) * std::cos(t.pitch), 1e-9);
    }
  }
  EXPECT_GT(clamped, 0);
}

TEST_F(NlpTest, StepTargetJacobianMatchesCentralDifferences) {
  const int N = problem_.horizon();
  std::mt19937_64 rng(9);
  std::normal_distribution<double> n01(0.0, 1.0);
  Eigen::VectorXd refs = Eigen::VectorXd::Zero(12 * N);
  for (int k = 0; k < N; ++k) {  // accelerations of ~1-3 m/s^2: inside the clamp
    refs.segment<3>(12 * k + kVx) = 0.04 * k * Eigen::Vector3d(1.5, -1.0, 0.5);
    refs.segment<3>(12 * k + kVx) += 0.01 * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
    refs[12 * k + kYaw] = 0.7 + 0.1 * k;
  }
  Vector6 d;
  d << 0.4, -0.3, -1.2, 0.01, 0.02, -0.01;
  auto out = [&](const Eigen::VectorXd& r, const Vector6& dd, int k) {
    const StepTarget t = problem_.stepTarget(r, k, dd);
    return Eigen::Vector3d(t.roll, t.pitch, t.thrust);
  };
  const double h = 1e-6;
  double worst = 0.0;
  for (int k = 1; k <= N; ++k) {
    StepTargetJacobian jac;
    problem_.stepTarget(refs, k, d, &jac);
    ASSERT_EQ(jac.hi, std::max(k, 2));
    ASSERT_EQ(jac.lo, jac.hi - 1);
    const auto of_refs = [&](const Eigen::VectorXd& r) { return out(r, d, k); };
    const auto of_d = [&](const Vector6& dd) { return out(refs, dd, k); };
    // Every velocity entry of the horizon: through a_k (steps lo, hi) and the drag (step k).
    for (int j = 1; j <= N; ++j) {
      for (int i = 0; i < 3; ++i) {
        const int col = 12 * (j - 1) + kVx + i;
        const Eigen::Vector3d fd = centralDifference(of_refs, refs, col, h);
        Eigen::Vector3d an = Eigen::Vector3d::Zero();
        if (j == jac.hi) an += jac.dv.col(i);
        if (j == jac.lo) an -= jac.dv.col(i);
        if (j == k) an += jac.dv_own.col(i);
        worst = std::max(worst, (fd - an).cwiseAbs().maxCoeff() / (1 + fd.norm()));
      }
    }
    EXPECT_GT(jac.dv_own.cwiseAbs().maxCoeff(), 1e-3);  // the drag column is exercised
    const Eigen::Vector3d fy = centralDifference(of_refs, refs, 12 * (k - 1) + kYaw, h);
    worst = std::max(worst, (fy - jac.dyaw).cwiseAbs().maxCoeff() / (1 + fy.norm()));
    for (int j = 0; j < kNd; ++j) {
      const Eigen::Vector3d fd = centralDifference(of_d, d, j, h);
      worst = std::max(worst, (fd - jac.dd.col(j)).cwiseAbs().maxCoeff() / (1 + fd.norm()));
    }
  }
  EXPECT_LT(worst, 1e-6);
}

// horizonTargets reuses a step's target where the velocities and yaw it reads repeat (a hold,
// a constant velocity) and takes the others' angles from the step before's (a series in
// place of atan2): ground truth, MpcProblem::reference and inputTarget step by step (the
// library's atan2), within 1e-15 rad, on references that hold, cruise, accelerate, curve
// and turn within one horizon.
TEST_F(NlpTest, HorizonTargetsAreEveryStepsOwn) {
  const int N = problem_.horizon();
  Vector6 d;
  d << 0.4, -0.3, -1.2, 0.01, 0.02, -0.01;
  double worst = 0.0;
  for (int variant = 0; variant < 5; ++variant) {
    Eigen::VectorXd refs = problem_.constantReference(Eigen::Vector3d(1, 2, 1.5), 0.4);
    for (int k = 0; k < N; ++k) {
      const double t = 0.02 * k;
      if (variant >= 1) refs.segment<3>(12 * k + kVx) = Eigen::Vector3d(1.0, -0.5, 0.2);
      if (variant >= 2 && k >= N / 2) refs.segment<3>(12 * k + kVx) *= 1.0 + 5 * (t - 0.1);
      if (variant >= 3 && k >= 3) refs[12 * k + kYaw] = 0.4 + 0.5 * (k - 2);
      if (variant == 4)  // a curve at 2 m/s, 2 rad/s: the series on every step
        refs.segment<3>(12 * k + kVx) =
            Eigen::Vector3d(2 * std::cos(2 * t), 2 * std::sin(2 * t), 0);
      refs.segment<3>(12 * k + kPx) += refs.segment<3>(12 * k + kVx) * t;
    }
    Eigen::VectorXd X(12 * N), U(4 * N);
    problem_.horizonTargets(refs, d, X, U);
    for (int k = 1; k <= N; ++k) {
      const Vector12 r = problem_.reference(refs, k, d);
      const Vector4 u = problem_.inputTarget(refs, k, d);
      // Only roll and pitch are taken otherwise; the rest is the same arithmetic.
      for (int i = 0; i < 12; ++i) {
        if (i == kRoll || i == kPitch)
          worst = std::max(worst, std::fabs(r[i] - X[12 * (k - 1) + i]));
        else
          EXPECT_EQ(r[i], X[12 * (k - 1) + i]) << "variant " << variant << " step " << k;
      }
      EXPECT_EQ(std::memcmp(u.data(), U.data() + 4 * (k - 1), sizeof(double) * 4), 0)
          << "variant " << variant << " step " << k;
    }
  }
  EXPECT_LT(worst, 1e-15);
  EXPECT_GT(worst, 0.0);  // the series ran: not the library's result on every step
}

TEST_F(NlpTest, WithoutFeedforwardTheStepTargetHoldsAgainstTheDisturbanceOnly) {
  NpeSettings s = settings_;
  s.weights.reference_feedforward = false;
  const MpcProblem p(s, s.model.horizon);
  Eigen::VectorXd refs = Eigen::VectorXd::Zero(12 * p.horizon());
  for (int k = 0; k < p.horizon(); ++k) refs[12 * k + kVx] = 0.3 * k;  // accelerating
  Vector6 d;
  d << 0.5, 0.2, -1.0, 0, 0, 0;
  for (int k = 1; k <= p.horizon(); ++k) {
    const StepTarget t = p.stepTarget(refs, k, d);
    EXPECT_EQ(t.accel, Eigen::Vector3d::Zero());
    Vector12 x = Vector12::Zero();
    x.segment<3>(kVx) = refs.segment<3>(12 * (k - 1) + kVx);
    x[kRoll] = t.roll;
    x[kPitch] = t.pitch;
    const Vector12 f = p.model().derivative(x, p.inputTarget(refs, k, d), d);
    EXPECT_LT(f.segment<3>(kVx).norm(), 1e-9);  // holds its velocity against d and the drag
  }
}

TEST_F(NlpTest, ShiftedWarmStartRepeatsTheLastInput) {
  Eigen::VectorXd U(8);
  U << 1, 2, 3, 4, 5, 6, 7, 8;
  const Eigen::VectorXd s = NlpSolver::shifted(U);
  Eigen::VectorXd expected(8);
  expected << 5, 6, 7, 8, 5, 6, 7, 8;
  EXPECT_EQ(s, expected);
}

}  // namespace
}  // namespace npe
