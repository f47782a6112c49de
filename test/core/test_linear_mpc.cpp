// LinearMpc (intermediate controller, paper eqs. 12-13, and the linear MPC baseline)
// against ground truth: exact hover, input bounds and QP status from states that violate
// the state bounds, the KKT conditions of its QP computed here, an independent dense
// formulation linearised at the actual yaw (no rotation trick), exactness of the slack
// penalty, warm starts, no heap allocation in compute(), fail-safe on bad input, and
// closed-loop takeoffs on the nonlinear model at 200 Hz.
#include "npe_control/core/linear_mpc.h"
#include "npe_control/core/model.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/qp_solver.h"
#include "npe_control/core/riccati.h"
#include "npe_control/core/settings.h"

#include <gtest/gtest.h>

#include "../common/test_util.h"

#include <Eigen/Dense>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <limits>
#include <new>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "../common/alloc_counter.h"  // after all system and Eigen headers

namespace npe {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

using test::hoverState;
using test::kConfig;
using test::shipped;

// References r1..rH at position p, yaw, zero velocity (12 * steps).
VectorXd stepReference(int steps, const Eigen::Vector3d& p, double yaw) {
  VectorXd r = VectorXd::Zero(kNx * steps);
  for (int k = 0; k < steps; ++k) {
    r.segment<3>(kNx * k + kPx) = p;
    r[kNx * k + kYaw] = yaw;
  }
  return r;
}

// A state anywhere in a wide box, often far outside the state bounds.
Vector12 violatingState(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Vector12 x;
  x.segment<3>(kPx) << 5 * u(rng), 5 * u(rng), 2 + 2 * u(rng);
  x.segment<3>(kVx) << 5 * u(rng), 5 * u(rng), 3 * u(rng);
  x[kRoll] = 1.2 * u(rng);
  x[kPitch] = 1.2 * u(rng);
  x[kYaw] = 3.2 * u(rng);
  x.segment<3>(kWx) << 5 * u(rng), 5 * u(rng), 3 * u(rng);
  return x;
}

bool withinBounds(const Vector4& u, const MpcProblem& p) {
  return u.allFinite() && (u.array() >= p.uMin().array()).all() &&
         (u.array() <= p.uMax().array()).all();
}

TEST(LinearMpc, HoverWithReferenceAtCurrentPositionReturnsHoverInput) {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int horizon : {5, shipped().model.horizon}) {
    LinearMpc mpc(shipped(), horizon);
    for (int trial = 0; trial < 20; ++trial) {
      const Eigen::Vector3d p(5 * u(rng), 5 * u(rng), 2 + u(rng));
      const double yaw = 3.5 * u(rng);
      Vector4 cmd;
      // The reference yaw may differ from the state's by 2 pi: the error is wrapped.
      const bool ok =
          mpc.compute(hoverState(p, yaw), stepReference(horizon, p, yaw + 2 * M_PI), cmd);
      ASSERT_TRUE(ok);
      EXPECT_EQ(mpc.info().status, QpStatus::kOptimal);
      EXPECT_NEAR(cmd[0], mpc.problem().uHover()[0], 1e-9);
      EXPECT_NEAR(cmd.tail<3>().norm(), 0.0, 1e-9);
      EXPECT_FALSE(mpc.info().fallback);
      EXPECT_EQ(mpc.info().slack_max, 0.0);
    }
  }
}

TEST(LinearMpc, RejectsYawDependentWeightsAndBadHorizon) {
  NpeSettings s = shipped();
  s.weights.q[kPx] = 20.0;
  EXPECT_THROW(LinearMpc(s, 5), std::invalid_argument);
  EXPECT_THROW(LinearMpc(shipped(), 0), std::invalid_argument);
}

TEST(LinearMpc, FeasibleAndWithinInputBoundsFromStatesViolatingTheBounds) {
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int horizon : {5, shipped().model.horizon}) {
    LinearMpc mpc(shipped(), horizon);
    const std::vector<StateRow>& rows = mpc.problem().stateRows();
    int violating = 0, soft_active = 0, many_soft = 0;
    for (int trial = 0; trial < 300; ++trial) {
      Vector12 x = violatingState(rng);
      if (trial % 3 == 0) {  // the cases the brief names, exactly
        x[kVz] = -3.0;
        x[kRoll] = 1.0;
      }
      bool violates = false;
      for (const StateRow& r : rows) violates |= r.sign * x[r.index] > r.bound;
      violating += violates;
      const Eigen::Vector3d p_ref(5 * u(rng), 5 * u(rng), 2 + 2 * u(rng));
      Vector4 cmd;
      const bool ok = mpc.compute(x, stepReference(horizon, p_ref, 3 * u(rng)), cmd);
      EXPECT_TRUE(ok) << "trial " << trial << " status " << toString(mpc.info().status);
      EXPECT_EQ(mpc.info().status, QpStatus::kOptimal);
      EXPECT_FALSE(mpc.info().fallback);
      EXPECT_TRUE(withinBounds(cmd, mpc.problem())) << cmd.transpose();
      soft_active += mpc.info().slack_max > 1e-6;
      many_soft += mpc.info().soft_rows > 2 * horizon;  // the 14H-variable solver was used
    }
    EXPECT_GE(many_soft, 20);
    EXPECT_GE(violating, 200);    // the test does exercise infeasible hard constraints
    EXPECT_GE(soft_active, 150);  // and the slack does the work
  }
}

// KKT conditions of min 1/2 z'Hz + h'z s.t. Gz <= g, from the controller's own QP data and
// the solver's multipliers, computed here.
void expectKkt(const LinearMpc& mpc) {
  const MatrixXd& H = mpc.qpHessian();
  const VectorXd& h = mpc.qpGradient();
  const MatrixXd& G = mpc.qpRows();
  const VectorXd& g = mpc.qpRhs();
  const VectorXd z = mpc.qpSolution();
  const VectorXd lam = mpc.qpMultipliers();
  ASSERT_EQ(lam.size(), G.rows());
  const VectorXd grad = H * z + h;
  const VectorXd stat = grad + G.transpose() * lam;
  const double scale =
      1.0 + grad.cwiseAbs().maxCoeff() + (G.transpose() * lam).cwiseAbs().maxCoeff();
  EXPECT_LE(stat.cwiseAbs().maxCoeff(), 1e-8 * scale);
  EXPECT_GE(lam.minCoeff(), -1e-9);
  const VectorXd slack = g - G * z;
  EXPECT_GE(slack.minCoeff(), -1e-8);
  EXPECT_LE(lam.cwiseProduct(slack).cwiseAbs().maxCoeff(),
            1e-7 * (1.0 + lam.cwiseAbs().maxCoeff()));
  // Slack rows: c = max(0, violation) exactly, so each state row has one of its pair active.
  const int nc = mpc.problem().numStateRows(), nu = mpc.problem().numInputs();
  for (int i = 0; i < nc; ++i) EXPECT_GE(z[nu + i], -1e-9);
}

TEST(LinearMpc, SolutionSatisfiesKktConditions) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int horizon : {5, shipped().model.horizon}) {
    LinearMpc mpc(shipped(), horizon);
    for (int trial = 0; trial < 100; ++trial) {
      const Vector12 x = violatingState(rng);
      const Eigen::Vector3d p_ref(5 * u(rng), 5 * u(rng), 2 + 2 * u(rng));
      Vector4 cmd;
      ASSERT_TRUE(mpc.compute(x, stepReference(horizon, p_ref, 3 * u(rng)), cmd));
      expectKkt(mpc);
    }
  }
}

// The same QP built by brute force in the world frame: linearised with stepJacobians at
// hover at the actual position and yaw, explicit stacking, Pf from the DARE at that yaw,
// world-axis velocity rows, the cost about the step targets (MpcProblem::stepTarget: tilt,
// and the lift as the thrust target). Returns the first input, its thrust divided by
// cos(roll) cos(pitch) of x0 if the settings say so (thrust_tilt_compensation), clamped.
Vector4 denseFirstInput(const NpeSettings& s, int N, const Vector12& x0, const VectorXd& refs,
                        int* active_state_rows) {
  const MpcProblem prob(s, N);
  const QuadrotorModel& model = prob.model();
  const Vector4 uh = model.hoverInput();
  const Vector12 xh = hoverState(x0.segment<3>(kPx), x0[kYaw]);
  Vector12 xn;
  Matrix12 A;
  Matrix12x4 B;
  model.stepJacobians(xh, uh, xn, A, B);
  EXPECT_LE((xn - xh).cwiseAbs().maxCoeff(), 1e-12);  // hover is an equilibrium at any yaw
  const MatrixXd Q = s.weights.q.asDiagonal();
  const MatrixXd R = s.weights.r.asDiagonal();
  const MatrixXd Pf = solveDare(A, B, Q, R);

  const int nx = kNx, nu = kNu * N, nc = 10 * N, nz = nu + nc;
  MatrixXd Phi(nx * N, nx), Gam = MatrixXd::Zero(nx * N, nu);
  MatrixXd Ak = MatrixXd::Identity(nx, nx);
  for (int k = 0; k < N; ++k) {
    Ak = A * Ak;
    Phi.middleRows(nx * k, nx) = Ak;
    for (int j = 0; j <= k; ++j) {
      MatrixXd blk = B;
      for (int i = j + 1; i <= k; ++i) blk = A * blk;
      Gam.block(nx * k, kNu * j, nx, kNu) = blk;
    }
  }
  MatrixXd QQ = MatrixXd::Zero(nx * N, nx * N);
  for (int k = 0; k < N; ++k) QQ.block(nx * k, nx * k, nx, nx) = Q + (k == N - 1 ? Pf : 0 * Pf);
  MatrixXd RR = MatrixXd::Zero(nu, nu);
  for (int k = 0; k < N; ++k) RR.block(kNu * k, kNu * k, kNu, kNu) = R;

  Vector12 xbar0 = x0 - xh;
  xbar0[kYaw] = wrapAngle(xbar0[kYaw]);
  VectorXd rbar(nx * N);
  for (int k = 0; k < N; ++k) {
    Vector12 r = refs.segment<kNx>(nx * k) - xh;
    r[kYaw] = wrapAngle(r[kYaw]);
    const StepTarget t = prob.stepTarget(refs, k + 1, Vector6::Zero());
    r[kRoll] += t.roll;
    r[kPitch] += t.pitch;
    rbar.segment<kNx>(nx * k) = r;
  }
  VectorXd ubar_target = VectorXd::Zero(nu);
  for (int k = 0; k < N; ++k)
    ubar_target[kNu * k] = prob.stepTarget(refs, k + 1, Vector6::Zero()).lift - uh[0];
  const VectorXd xfree = Phi * xbar0;

  MatrixXd H = MatrixXd::Zero(nz, nz);
  H.topLeftCorner(nu, nu) = Gam.transpose() * QQ * Gam + RR;
  H.bottomRightCorner(nc, nc) = s.intermediate.slack_quadratic * MatrixXd::Identity(nc, nc);
  VectorXd h(nz);
  h << Gam.transpose() * QQ * (xfree - rbar) - RR * ubar_target,
      VectorXd::Constant(nc, s.intermediate.slack_linear);

  // Rows: v and roll/pitch boxes on world quantities, c >= 0, input box.
  struct Row {
    int index;
    double bound;
  };
  const BoundSettings& b = s.bounds;
  const Row rows[5] = {{kVx, b.velocity_max_mps[0]},
                       {kVy, b.velocity_max_mps[1]},
                       {kVz, b.velocity_max_mps[2]},
                       {kRoll, b.roll_max_rad},
                       {kPitch, b.pitch_max_rad}};
  std::vector<Eigen::RowVectorXd> Grows;
  std::vector<double> grhs;
  int c_index = 0;
  for (int k = 0; k < N; ++k)
    for (const Row& row : rows)
      for (double sign : {1.0, -1.0}) {
        Eigen::RowVectorXd gr = Eigen::RowVectorXd::Zero(nz);
        gr.head(nu) = sign * Gam.row(nx * k + row.index);
        gr[nu + c_index++] = -1.0;
        Grows.push_back(gr);
        grhs.push_back(row.bound - sign * xfree[nx * k + row.index]);
      }
  for (int i = 0; i < nc; ++i) {
    Eigen::RowVectorXd gr = Eigen::RowVectorXd::Zero(nz);
    gr[nu + i] = -1.0;
    Grows.push_back(gr);
    grhs.push_back(0.0);
  }
  for (int i = 0; i < nu; ++i)
    for (double sign : {1.0, -1.0}) {
      Eigen::RowVectorXd gr = Eigen::RowVectorXd::Zero(nz);
      gr[i] = sign;
      Grows.push_back(gr);
      const double ubar_max = prob.uMax()[i % kNu] - uh[i % kNu];
      const double ubar_min = prob.uMin()[i % kNu] - uh[i % kNu];
      grhs.push_back(sign > 0 ? ubar_max : -ubar_min);
    }
  MatrixXd G(Grows.size(), nz);
  VectorXd g(Grows.size());
  for (std::size_t i = 0; i < Grows.size(); ++i) {
    G.row(i) = Grows[i];
    g[i] = grhs[i];
  }
  QpSolver solver(nz, G.rows(), QpSettings{2000, 1e-10});
  EXPECT_EQ(solver.solve(H, h, G, g), QpStatus::kOptimal);
  const VectorXd z = solver.solution();
  if (active_state_rows) {
    const VectorXd lam = solver.multipliers();
    for (int i = 0; i < nc; ++i) *active_state_rows += lam[i] > 1e-9;
  }
  Vector4 u = uh + z.head<kNu>();
  if (s.intermediate.thrust_tilt_compensation)
    u[0] /= std::max(0.5, std::cos(x0[kRoll]) * std::cos(x0[kPitch]));
  return u.cwiseMax(prob.uMin()).cwiseMin(prob.uMax());
}

TEST(LinearMpc, MatchesDenseFormulationLinearisedAtTheActualYaw) {
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const NpeSettings& s = shipped();
  for (int horizon : {5, s.model.horizon}) {
    LinearMpc mpc(s, horizon);
    int active = 0;
    for (int trial = 0; trial < 90; ++trial) {
      Vector12 x = Vector12::Zero();
      x.segment<3>(kPx) << 3 * u(rng), 3 * u(rng), 1 + u(rng);
      // Near the velocity and tilt bounds so that soft rows, including the rotating
      // horizontal ones, are active in many trials.
      x.segment<3>(kVx) << 3.6 * u(rng), 3.6 * u(rng), 1.1 * u(rng);
      x[kRoll] = 0.6 * u(rng);
      x[kPitch] = 0.6 * u(rng);
      x[kYaw] = 4.0 * u(rng);
      x.segment<3>(kWx) << u(rng), u(rng), u(rng);
      if (trial >= 60) x = violatingState(rng);  // many soft rows: the large solver
      VectorXd refs(kNx * horizon);
      for (int k = 0; k < horizon; ++k) {
        Vector12 r = Vector12::Zero();
        r.segment<3>(kPx) = x.segment<3>(kPx) + Eigen::Vector3d(2 * u(rng), 2 * u(rng), u(rng));
        r.segment<3>(kVx) << u(rng), u(rng), 0.5 * u(rng);
        r[kYaw] = x[kYaw] + 0.5 * u(rng) + (trial % 2 ? 2 * M_PI : 0.0);
        refs.segment<kNx>(kNx * k) = r;
      }
      Vector4 cmd;
      ASSERT_TRUE(mpc.compute(x, refs, cmd));
      const Vector4 dense = denseFirstInput(s, horizon, x, refs, &active);
      EXPECT_LE((cmd - dense).cwiseAbs().maxCoeff(), 1e-7)
          << "trial " << trial << " yaw " << x[kYaw] << "\n"
          << cmd.transpose() << "\n"
          << dense.transpose();
    }
    EXPECT_GE(active, 30) << "too few active soft rows to test the rotated rows";
  }
}

TEST(LinearMpc, LinearPenaltyMakesTheSoftBoundExact) {
  const NpeSettings& s = shipped();
  const int N = s.intermediate.horizon;
  const double vz_max = s.bounds.velocity_max_mps[2];
  // Climbing at 0.95 m/s towards a reference that asks for a little more than the bound.
  Vector12 x = hoverState(Eigen::Vector3d(0, 0, 1), 0.3);
  x[kVz] = 0.95;
  VectorXd refs = stepReference(N, Eigen::Vector3d(0, 0, 1), 0.3);
  for (int k = 0; k < N; ++k) {
    refs[kNx * k + kPz] = 1.0 + 1.05 * s.model.dt_s * (k + 1);
    refs[kNx * k + kVz] = 1.05;
  }
  VectorXd X(kNx * N);
  LinearMpc mpc(s, N);
  Vector4 cmd;
  ASSERT_TRUE(mpc.compute(x, refs, cmd));
  mpc.predictedStates(X);
  double vz_pred = -1e9;
  for (int k = 0; k < N; ++k) vz_pred = std::max(vz_pred, X[kNx * k + kVz]);
  EXPECT_LE(vz_pred, vz_max + 1e-8);
  EXPECT_GT(vz_pred, vz_max - 1e-3);  // the bound is active, not merely inactive
  EXPECT_LE(mpc.info().slack_max, 1e-9);

  // Ground truth that the test can fail: the quadratic penalty alone does exceed the bound.
  NpeSettings quad = s;
  quad.intermediate.slack_linear = 0.0;
  LinearMpc mpc_quad(quad, N);
  ASSERT_TRUE(mpc_quad.compute(x, refs, cmd));
  mpc_quad.predictedStates(X);
  double vz_quad = -1e9;
  for (int k = 0; k < N; ++k) vz_quad = std::max(vz_quad, X[kNx * k + kVz]);
  EXPECT_GT(vz_quad, vz_max + 1e-7);
}

// Nonlinear plant at the 200 Hz control rate; returns the states at every tick.
using Controller = std::function<void(const Vector12&, Vector4&)>;
std::vector<Vector12, Eigen::aligned_allocator<Vector12>> closedLoop(const Controller& ctrl,
                                                                     const Vector12& x0,
                                                                     double duration_s) {
  const NpeSettings& s = shipped();
  constexpr double kDt = 0.005;
  const QuadrotorModel plant(s.vehicle, s.model.gravity_mps2, kDt, 1, s.model.drag_nspm);
  std::vector<Vector12, Eigen::aligned_allocator<Vector12>> xs;
  Vector12 x = x0;
  xs.push_back(x);
  const int ticks = static_cast<int>(std::lround(duration_s / kDt));
  for (int t = 0; t < ticks; ++t) {
    Vector4 u;
    ctrl(x, u);
    x = plant.step(x, u);
    xs.push_back(x);
  }
  return xs;
}

TEST(LinearMpc, WarmStartReducesIterationsTickToTick) {
  const NpeSettings& s = shipped();
  const int N = s.intermediate.horizon;
  LinearMpc mpc(s, N);
  const VectorXd refs = stepReference(N, Eigen::Vector3d(1.0, -0.5, 1.5), 0.4);
  const auto xs = closedLoop([&](const Vector12& x, Vector4& u) { mpc.compute(x, refs, u); },
                             hoverState(Eigen::Vector3d::Zero(), 0.4), 3.0);
  LinearMpc warm(s, N), cold(s, N);
  cold.setWarmStart(false);
  long it_warm = 0, it_cold = 0;
  int warm_zero = 0;
  for (std::size_t t = 0; t + 1 < xs.size(); ++t) {
    Vector4 uw, uc;
    ASSERT_TRUE(warm.compute(xs[t], refs, uw));
    ASSERT_TRUE(cold.compute(xs[t], refs, uc));
    EXPECT_LE((uw - uc).cwiseAbs().maxCoeff(), 1e-7);
    it_warm += warm.info().iterations;
    it_cold += cold.info().iterations;
    warm_zero += warm.info().iterations == 0;
  }
  EXPECT_LT(it_warm * 5, it_cold) << "warm " << it_warm << " cold " << it_cold;
  EXPECT_GT(warm_zero, static_cast<int>(0.9 * xs.size()));
}

TEST(LinearMpc, NoAllocationInCompute) {
  const NpeSettings& s = shipped();
  for (int horizon : {5, s.model.horizon}) {
    LinearMpc mpc(s, horizon);
    std::mt19937_64 rng(5);
    std::vector<Vector12, Eigen::aligned_allocator<Vector12>> states;
    for (int i = 0; i < 50; ++i) states.push_back(violatingState(rng));
    const VectorXd refs = stepReference(s.model.horizon, Eigen::Vector3d(1, 2, 1.5), 0.2);
    VectorXd bad = refs;
    bad[3] = std::numeric_limits<double>::quiet_NaN();
    VectorXd X(kNx * horizon);
    Vector4 u;
    g_allocations = 0;
    g_count_allocations = true;
    for (const Vector12& x : states) mpc.compute(x, refs, u);
    mpc.compute(states[0], bad, u);
    mpc.compute(states[0], refs.head(3), u);
    mpc.predictedStates(X);
    g_count_allocations = false;
    EXPECT_EQ(g_allocations.load(), 0);
  }
  // The counter works: an Eigen temporary (malloc, counted unless under a sanitizer) and a
  // std::vector (operator new) are seen.
  g_allocations = 0;
  g_count_allocations = true;
  {
    VectorXd probe = VectorXd::Ones(10) * 2.0;
    std::vector<int> probe2(3, 1);
    EXPECT_GT(probe.sum() + probe2.size(), 0.0);
  }
  g_count_allocations = false;
  EXPECT_GE(g_allocations.load(), NPE_COUNT_MALLOC ? 2 : 1);
}

TEST(LinearMpc, BadInputGivesASafeCommand) {
  const NpeSettings& s = shipped();
  LinearMpc mpc(s, s.intermediate.horizon);
  const VectorXd refs = stepReference(s.intermediate.horizon, Eigen::Vector3d(0, 0, 1), 0.0);
  Vector12 x = hoverState(Eigen::Vector3d(0, 0, 1), 0.0);
  x[kVz] = std::numeric_limits<double>::quiet_NaN();
  Vector4 u;
  EXPECT_FALSE(mpc.compute(x, refs, u));
  EXPECT_TRUE(mpc.info().fallback);
  EXPECT_NEAR(u[0], mpc.problem().uHover()[0], 1e-12);
  EXPECT_EQ(u.tail<3>().norm(), 0.0);
  x[kVz] = 0.0;
  VectorXd bad = refs;
  bad[kNx + kYaw] = std::numeric_limits<double>::infinity();
  EXPECT_FALSE(mpc.compute(x, bad, u));
  EXPECT_TRUE(withinBounds(u, mpc.problem()));
  EXPECT_FALSE(mpc.compute(x, refs.head(kNx), u));  // too short
  EXPECT_TRUE(withinBounds(u, mpc.problem()));
  // Back to normal on the next good tick.
  EXPECT_TRUE(mpc.compute(x, refs, u));
  EXPECT_FALSE(mpc.info().fallback);
}

TEST(LinearMpc, QpFailureFallsBackToClampedUnconstrainedSolution) {
  NpeSettings s = shipped();
  s.qp.max_iterations = 1;  // forces kMaxIterations from a cold start with bounds active
  LinearMpc mpc(s, s.intermediate.horizon);
  mpc.setWarmStart(false);
  Vector12 x = hoverState(Eigen::Vector3d(0, 0, 0), 0.0);
  x[kVz] = -3.0;
  x[kRoll] = 1.0;
  Vector4 u;
  const bool ok = mpc.compute(x, stepReference(s.intermediate.horizon, {0, 0, 1.5}, 0.0), u);
  EXPECT_FALSE(ok);
  EXPECT_TRUE(mpc.info().fallback);
  EXPECT_NE(mpc.info().status, QpStatus::kOptimal);
  EXPECT_TRUE(withinBounds(u, mpc.problem()));
  EXPECT_GT(u[0], mpc.problem().uHover()[0]);  // still pushes against the fall
}

void expectTakeoff(int horizon, const char* name) {
  const NpeSettings& s = shipped();
  LinearMpc mpc(s, horizon);
  const double yaw = 0.7;
  const VectorXd refs = stepReference(s.model.horizon, Eigen::Vector3d(0, 0, 1.5), yaw);
  int fallbacks = 0;
  const auto xs = closedLoop(
      [&](const Vector12& x, Vector4& u) {
        mpc.compute(x, refs, u);
        fallbacks += mpc.info().fallback;
        EXPECT_TRUE(withinBounds(u, mpc.problem()));
      },
      hoverState(Eigen::Vector3d::Zero(), yaw), 8.0);
  EXPECT_EQ(fallbacks, 0) << name;
  double vz_max = 0.0, err_late = 0.0;
  for (std::size_t t = 0; t < xs.size(); ++t) {
    vz_max = std::max(vz_max, std::abs(xs[t][kVz]));
    if (t * 0.005 >= 5.0)
      err_late = std::max(err_late, (xs[t].segment<3>(kPx) - Eigen::Vector3d(0, 0, 1.5)).norm());
  }
  EXPECT_LE(err_late, 0.05) << name;
  EXPECT_LE(vz_max, s.bounds.velocity_max_mps[2] + 0.01) << name;
  EXPECT_GT(vz_max, 0.9 * s.bounds.velocity_max_mps[2]) << name << ": bound never approached";
  ::testing::Test::RecordProperty(std::string(name) + "_vz_max", std::to_string(vz_max));
}

TEST(LinearMpc, IntermediateControllerTakesOffAndHolds) {
  expectTakeoff(shipped().intermediate.horizon, "intermediate");
}

TEST(LinearMpc, LinearMpcBaselineTakesOffAndHolds) {
  expectTakeoff(shipped().model.horizon, "lmpc");
}

TEST(LinearMpc, LateralStepAtYawStaysWithinSoftBoundsAndConverges) {
  const NpeSettings& s = shipped();
  LinearMpc mpc(s, s.intermediate.horizon);
  const VectorXd refs = stepReference(s.model.horizon, Eigen::Vector3d(2.0, -1.0, 1.0), -2.5);
  const auto xs =
      closedLoop([&](const Vector12& x, Vector4& u) { EXPECT_TRUE(mpc.compute(x, refs, u)); },
                 hoverState(Eigen::Vector3d(0, 0, 1), 2.8), 8.0);
  double tilt = 0.0;
  for (const Vector12& x : xs) tilt = std::max({tilt, std::abs(x[kRoll]), std::abs(x[kPitch])});
  EXPECT_LE(tilt, std::max(s.bounds.roll_max_rad, s.bounds.pitch_max_rad) + 0.05);
  const Vector12& xf = xs.back();
  EXPECT_LE((xf.segment<3>(kPx) - Eigen::Vector3d(2.0, -1.0, 1.0)).norm(), 0.05);
  EXPECT_LE(std::abs(wrapAngle(xf[kYaw] + 2.5)), 0.05);
}

}  // namespace
}  // namespace npe
