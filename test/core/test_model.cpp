#include "npe_control/core/condensing.h"
#include "npe_control/core/model.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/riccati.h"
#include "npe_control/core/settings.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include "../common/numdiff.h"
#include "../common/test_util.h"

#include <random>

namespace npe {
namespace {

using test::centralDifference;
using test::kConfig;
using test::numericalJacobian;

Vector12 randomState(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Vector12 x;
  for (int i = 0; i < 12; ++i) x[i] = u(rng);
  x.segment<3>(kPx) *= 5.0;
  x.segment<3>(kVx) *= 3.0;
  x[kRoll] *= 0.8;
  x[kPitch] *= 0.8;
  x[kYaw] *= 3.0;
  x.segment<3>(kWx) *= 4.0;
  return x;
}

Vector4 randomInput(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  return Vector4(6.67 + 4.0 * u(rng), 0.3 * u(rng), 0.3 * u(rng), 0.1 * u(rng));
}

// The shipped vehicle with its drag (every derivative test then covers the drag terms too).
QuadrotorModel shippedModel(int substeps = 1) {
  const NpeSettings s = loadSettings(kConfig);
  EXPECT_GT(s.model.drag_nspm.minCoeff(), 0.0);
  return QuadrotorModel(s.vehicle, s.model.gravity_mps2, s.model.dt_s, substeps, s.model.drag_nspm);
}

QuadrotorModel dragFreeModel() {
  const NpeSettings s = loadSettings(kConfig);
  return QuadrotorModel(s.vehicle, s.model.gravity_mps2, s.model.dt_s, 1);
}

TEST(Model, WrapAngle) {
  EXPECT_NEAR(wrapAngle(0.0), 0.0, 1e-15);
  EXPECT_NEAR(wrapAngle(M_PI), M_PI, 1e-12);
  EXPECT_NEAR(wrapAngle(-M_PI), M_PI, 1e-12);
  EXPECT_NEAR(wrapAngle(3.0 * M_PI / 2.0), -M_PI / 2.0, 1e-12);
  EXPECT_NEAR(wrapAngle(-7.0), -7.0 + 2.0 * M_PI, 1e-12);
}

TEST(Model, RotationIsZyxEuler) {
  // A pure roll rotates body y towards world z; R is orthonormal with det 1.
  const Eigen::Matrix3d r = rotationFromEuler(0.3, -0.4, 1.2);
  EXPECT_NEAR((r * r.transpose() - Eigen::Matrix3d::Identity()).norm(), 0.0, 1e-14);
  EXPECT_NEAR(r.determinant(), 1.0, 1e-14);
  const Eigen::Matrix3d expected = (Eigen::AngleAxisd(1.2, Eigen::Vector3d::UnitZ()) *
                                    Eigen::AngleAxisd(-0.4, Eigen::Vector3d::UnitY()) *
                                    Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()))
                                       .toRotationMatrix();
  EXPECT_NEAR((r - expected).norm(), 0.0, 1e-14);
}

TEST(Model, ContinuousJacobiansMatchCentralDifferences) {
  const QuadrotorModel model = shippedModel();
  std::mt19937_64 rng(1);
  for (int trial = 0; trial < 200; ++trial) {
    const Vector12 x = randomState(rng);
    const Vector4 u = randomInput(rng);
    Vector12 f;
    Matrix12 fx;
    Matrix12x4 fu;
    model.derivativeJacobians(x, u, f, fx, fu);
    EXPECT_NEAR((f - model.derivative(x, u)).cwiseAbs().maxCoeff(), 0.0, 1e-12);
    const double h = 1e-6;
    const auto of_x = [&](const Vector12& xx) { return model.derivative(xx, u); };
    const auto of_u = [&](const Vector4& uu) { return model.derivative(x, uu); };
    for (int j = 0; j < 12; ++j) {
      const Vector12 fd = centralDifference(of_x, x, j, h);
      EXPECT_LT((fd - fx.col(j)).cwiseAbs().maxCoeff(), 1e-6 * (1 + fd.cwiseAbs().maxCoeff()))
          << "trial " << trial << " column " << j;
    }
    for (int j = 0; j < 4; ++j) {
      const Vector12 fd = centralDifference(of_u, u, j, h);
      EXPECT_LT((fd - fu.col(j)).cwiseAbs().maxCoeff(), 1e-6 * (1 + fd.cwiseAbs().maxCoeff()));
    }
  }
}

// A, B of the RK4 step against central differences of step() (tight: truncation error of
// the central difference is O(h^2) ~ 1e-10 here, roundoff ~ eps/h ~ 1e-10).
void checkStepJacobians(int substeps) {
  const QuadrotorModel model = shippedModel(substeps);
  std::mt19937_64 rng(2 + substeps);
  double worst = 0.0;
  for (int trial = 0; trial < 300; ++trial) {
    const Vector12 x = randomState(rng);
    const Vector4 u = randomInput(rng);
    Vector12 xn;
    Matrix12 A;
    Matrix12x4 B;
    model.stepJacobians(x, u, xn, A, B);
    EXPECT_NEAR((xn - model.step(x, u)).cwiseAbs().maxCoeff(), 0.0, 1e-13);
    const double h = 1e-5;
    const auto of_x = [&](const Vector12& xx) { return model.step(xx, u); };
    const auto of_u = [&](const Vector4& uu) { return model.step(x, uu); };
    worst = std::max(worst, (numericalJacobian(of_x, x, h) - A).cwiseAbs().maxCoeff());
    worst = std::max(worst, (numericalJacobian(of_u, u, h) - B).cwiseAbs().maxCoeff());
  }
  EXPECT_LT(worst, 1e-8) << "substeps " << substeps;
}

TEST(Model, Rk4StepJacobiansMatchCentralDifferences) { checkStepJacobians(1); }
TEST(Model, Rk4StepJacobiansWithSubstepsMatchCentralDifferences) { checkStepJacobians(3); }

TEST(Model, StepAdjointEqualsTransposedJacobians) {
  // The shipped vehicle (a diagonal inertia: the entry-wise products) and one whose inertia
  // is not diagonal in the body axes (the general products); the Jacobians always use the
  // general ones.
  const NpeSettings s = loadSettings(kConfig);
  const Eigen::Matrix3d turn = rotationFromEuler(0.2, -0.3, 0.5);
  const Eigen::Matrix3d full = turn * s.vehicle.inertia_kgm2 * turn.transpose();
  ASSERT_GT(std::fabs(full(0, 1)), 1e-5);
  for (int variant = 0; variant < 4; ++variant) {
    const int substeps = variant % 2 == 0 ? 1 : 3;
    const QuadrotorModel model = variant < 2
                                     ? shippedModel(substeps)
                                     : QuadrotorModel(s.vehicle.mass_kg, full, s.model.gravity_mps2,
                                                      s.model.dt_s, substeps, s.model.drag_nspm);
    std::mt19937_64 rng(9 + variant);
    std::vector<RkStage, Eigen::aligned_allocator<RkStage>> stages(4 * substeps);
    for (int trial = 0; trial < 100; ++trial) {
      const Vector12 x = randomState(rng);
      const Vector4 u = randomInput(rng);
      Vector12 xn, xs, a, xb;
      Matrix12 A;
      Matrix12x4 B;
      Vector4 ub;
      model.stepJacobians(x, u, xn, A, B);
      model.stepStages(x, u, xs, stages.data());
      EXPECT_LT((xs - xn).cwiseAbs().maxCoeff(), 1e-14);
      for (int i = 0; i < 12; ++i) a[i] = std::uniform_real_distribution<double>(-1, 1)(rng);
      model.stepAdjoint(stages.data(), u, a, xb, ub);
      EXPECT_LT((xb - A.transpose() * a).cwiseAbs().maxCoeff(), 1e-12);
      EXPECT_LT((ub - B.transpose() * a).cwiseAbs().maxCoeff(), 1e-12);
    }
  }
}

// stepStages forms the later RK4 stages' sines and cosines from the first stage's by angle
// sums and short series (three accuracy tiers by the angle's change over a stage, the last
// the library call): at every body rate up to 40 rad/s (changes up to 0.8 rad per step) the
// step agrees with stepJacobians' (the library's sin and cos at every stage) to rounding.
TEST(Model, StagesAgreeWithTheLibraryTrigAtEveryRate) {
  const QuadrotorModel model = shippedModel(1);
  std::mt19937_64 rng(21);
  std::vector<RkStage, Eigen::aligned_allocator<RkStage>> stages(4);
  double worst = 0.0;
  for (int trial = 0; trial < 3000; ++trial) {
    Vector12 x = randomState(rng);
    x.segment<3>(kWx) *= (trial % 100) / 10.0;  // |w_i| up to 4 * 9.9 rad/s
    const Vector4 u = randomInput(rng);
    Vector12 xn, xs;
    Matrix12 A;
    Matrix12x4 B;
    model.stepJacobians(x, u, xn, A, B);
    model.stepStages(x, u, xs, stages.data());
    for (int i = 0; i < 12; ++i)
      worst = std::max(worst, std::fabs(xs[i] - xn[i]) / std::max(1.0, std::fabs(xn[i])));
  }
  EXPECT_LT(worst, 1e-14);
}

// A rollout whose steps take their first stage's sines and cosines from the step before
// (stepStages' `previous`, the validity test's rollout) stays with the library's: over 10
// steps from body rates up to 40 rad/s the first stages' sines and cosines within 1e-15 of
// sin and cos, and each step within 5e-14 of stepJacobians' from the same state (the
// library's sin and cos at every stage) at rates up to 20 rad/s and away from the Euler
// angles' singularity (|cos pitch| >= 0.1): the random tumbles reach both, where tan, sec
// and the rates magnify any rounding.
TEST(Model, ChainedStagesAgreeWithTheLibraryTrigOverARollout) {
  const QuadrotorModel model = shippedModel(1);
  std::mt19937_64 rng(23);
  constexpr int kSteps = 10;
  std::vector<RkStage, Eigen::aligned_allocator<RkStage>> stages(4 * kSteps);
  double worst_step = 0.0, worst_trig = 0.0;
  int compared = 0;
  for (int trial = 0; trial < 500; ++trial) {
    Vector12 x = randomState(rng);
    x.segment<3>(kWx) *= (trial % 100) / 10.0;
    for (int k = 0; k < kSteps; ++k) {
      const Vector4 u = randomInput(rng);
      Vector12 xn, xs;
      Matrix12 A;
      Matrix12x4 B;
      model.stepJacobians(x, u, xn, A, B);  // the same step from the same state
      model.stepStages(x, u, xs, &stages[4 * k], Vector6::Zero(),
                       k > 0 ? &stages[4 * (k - 1)] : nullptr);
      const RkStage& f = stages[4 * k];
      for (const double e :
           {f.sr - std::sin(x[kRoll]), f.cr - std::cos(x[kRoll]), f.sp - std::sin(x[kPitch]),
            f.cp - std::cos(x[kPitch]), f.sy - std::sin(x[kYaw]), f.cy - std::cos(x[kYaw])})
        worst_trig = std::max(worst_trig, std::fabs(e));
      if (std::fabs(std::cos(x[kPitch])) >= 0.1 &&
          x.segment<3>(kWx).cwiseAbs().maxCoeff() <= 20.0) {
        for (int i = 0; i < 12; ++i)
          worst_step =
              std::max(worst_step, std::fabs(xs[i] - xn[i]) / std::max(1.0, std::fabs(xn[i])));
        ++compared;
      }
      x = xs;
    }
  }
  EXPECT_LT(worst_trig, 1e-15);
  EXPECT_LT(worst_step, 5e-14);
  EXPECT_GT(compared, 3000);
}

TEST(Model, HoverIsAFixedPoint) {
  const QuadrotorModel model = shippedModel();
  Vector12 x = Vector12::Zero();
  x.segment<3>(kPx) = Eigen::Vector3d(1.0, -2.0, 1.5);
  x[kYaw] = 0.7;
  const Vector12 xn = model.step(x, model.hoverInput());
  EXPECT_LT((xn - x).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_NEAR(model.hoverInput()[0], 0.68 * 9.81, 1e-12);
}

TEST(Model, FreeFallMatchesClosedForm) {
  const QuadrotorModel model = dragFreeModel();
  Vector12 x = Vector12::Zero();
  x[kPz] = 10.0;
  x[kVx] = 0.5;
  x[kVz] = 1.0;
  const Vector12 x0 = x;
  for (int k = 0; k < 50; ++k) x = model.step(x, Vector4::Zero());
  const double t = 50 * 0.02;
  EXPECT_NEAR(x[kPz], 10.0 + 1.0 * t - 0.5 * 9.81 * t * t, 1e-12);
  EXPECT_NEAR(x[kVz], 1.0 - 9.81 * t, 1e-12);
  EXPECT_NEAR(x[kPx], 0.5 * t, 1e-12);
  EXPECT_LT((x.segment<6>(kRoll) - x0.segment<6>(kRoll)).norm(), 1e-15);
}

// With the drag and no thrust, each velocity entry obeys v' = -c v / m (- g for z), whose
// solution is exponential; RK4 at c dt / m = 0.003 matches it to rounding.
TEST(Model, DragDecaysVelocityAsTheClosedForm) {
  const QuadrotorModel model = shippedModel();
  const Eigen::Vector3d c = model.drag();
  const double m = model.mass(), g = model.gravity();
  Vector12 x = Vector12::Zero();
  x.segment<3>(kVx) = Eigen::Vector3d(2.0, -1.0, 0.5);
  const Vector12 x0 = x;
  for (int k = 0; k < 50; ++k) x = model.step(x, Vector4::Zero());
  const double t = 50 * model.dt();
  for (int i = 0; i < 3; ++i) {
    const double tau = m / c[i], e = std::exp(-t / tau);
    const double vinf = i == 2 ? -g * tau : 0.0;  // terminal velocity
    const double v = vinf + (x0[kVx + i] - vinf) * e;
    const double p = vinf * t + (x0[kVx + i] - vinf) * tau * (1.0 - e);
    EXPECT_NEAR(x[kVx + i], v, 1e-10) << "axis " << i;
    EXPECT_NEAR(x[kPx + i], p, 1e-10) << "axis " << i;
  }
}

TEST(Model, TorqueFreeRotationConservesEnergyAndMomentum) {
  // Euler's equations: with tau = 0, |J w| and w'Jw are invariant (RK4: to its accuracy).
  const QuadrotorModel model = shippedModel(4);
  Vector12 x = Vector12::Zero();
  x.segment<3>(kWx) = Eigen::Vector3d(0.3, 2.0, 0.5);
  const Eigen::Matrix3d J = model.inertia();
  const Eigen::Vector3d w0 = x.segment<3>(kWx);
  for (int k = 0; k < 20; ++k) x = model.step(x, Vector4::Zero());
  const Eigen::Vector3d w = x.segment<3>(kWx);
  EXPECT_NEAR(w.dot(J * w), w0.dot(J * w0), 1e-9);
  EXPECT_NEAR((J * w).norm(), (J * w0).norm(), 1e-9);
}

TEST(Model, Rk4OfAnyLengthIsFourthOrderAgainstAFineIntegration) {
  // rk4(x, u, d, h) is what the odometry-age and worker-lead predictions integrate with:
  // its error against 4096 stages of h / 4096 must fall by about 2^5 = 32 per halving of h
  // (local error O(h^5)), and one stage of dt must be step() of a one-substep model.
  const QuadrotorModel model = shippedModel();
  std::mt19937_64 rng(7);
  Vector6 d;
  d << 0.3, -0.2, 0.5, 0.01, -0.02, 0.005;
  for (int trial = 0; trial < 20; ++trial) {
    const Vector12 x = randomState(rng);
    const Vector4 u = randomInput(rng);
    EXPECT_EQ(model.rk4(x, u, d, model.dt()), model.step(x, u, d));
    double previous = 0.0;
    for (const double h : {0.016, 0.008, 0.004}) {
      Vector12 fine = x;
      for (int i = 0; i < 4096; ++i) fine = model.rk4(fine, u, d, h / 4096);
      const double error = (model.rk4(x, u, d, h) - fine).norm();
      if (previous > 0.0) {
        EXPECT_GT(previous / error, 20.0) << "h " << h;
        EXPECT_LT(previous / error, 45.0) << "h " << h;
      }
      previous = error;
    }
  }
}
TEST(Condensing, BBIsTheJacobianOfTheRollout) {
  const NpeSettings s = loadSettings(kConfig);
  const MpcProblem problem(s, s.model.horizon);
  const QuadrotorModel& model = problem.model();
  const int N = problem.horizon(), n = problem.numInputs();
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 10; ++trial) {
    const Vector12 x0 = randomState(rng);
    Eigen::VectorXd U(n);
    for (int k = 0; k < N; ++k) U.segment<4>(4 * k) = randomInput(rng);
    Trajectory traj(N);
    rolloutJacobians(model, x0, U, traj);
    Eigen::MatrixXd AA(12 * N, 12), BB(12 * N, n);
    condense(traj, AA, BB);
    auto stacked = [&](const Vector12& x_init, const Eigen::VectorXd& u) {
      Trajectory t(N);
      rolloutStates(model, x_init, u, t.x);
      Eigen::VectorXd X(12 * N);
      for (int k = 0; k < N; ++k) X.segment<12>(12 * k) = t.x[k + 1];
      return X;
    };
    const double h = 1e-5;
    double worst = 0.0;
    const auto of_u = [&](const Eigen::VectorXd& uu) { return stacked(x0, uu); };
    const auto of_x = [&](const Vector12& xx) { return stacked(xx, U); };
    for (int j = 0; j < n; ++j) {
      const Eigen::VectorXd fd = centralDifference(of_u, U, j, h);
      worst = std::max(worst, (fd - BB.col(j)).cwiseAbs().maxCoeff() / (1 + fd.norm()));
    }
    for (int j = 0; j < 12; ++j) {
      const Eigen::VectorXd fd = centralDifference(of_x, x0, j, h);
      worst = std::max(worst, (fd - AA.col(j)).cwiseAbs().maxCoeff() / (1 + fd.norm()));
    }
    EXPECT_LT(worst, 1e-7) << "trial " << trial;
  }
}

// DD = dX/dd (the disturbance's condensed sensitivity, built from B by the structure argument
// of QuadrotorModel::disturbanceJacobian) against central differences of the rollout under d,
// with substeps too (the double-integrator columns must survive the sub-step chain).
TEST(Condensing, DDIsTheJacobianOfTheRolloutInTheDisturbance) {
  for (int substeps : {1, 3}) {
    const QuadrotorModel model = shippedModel(substeps);
    const int N = 10;
    std::mt19937_64 rng(17 + substeps);
    std::normal_distribution<double> n01(0.0, 1.0);
    double worst = 0.0;
    for (int trial = 0; trial < 10; ++trial) {
      const Vector12 x0 = randomState(rng);
      Eigen::VectorXd U(4 * N);
      for (int k = 0; k < N; ++k) U.segment<4>(4 * k) = randomInput(rng);
      Vector6 d;
      for (int i = 0; i < 6; ++i) d[i] = (i < 3 ? 1.0 : 0.05) * n01(rng);
      Trajectory traj(N);
      rolloutJacobians(model, x0, U, traj, d);
      Eigen::MatrixXd DD(12 * N, 6);
      condenseDisturbance(model, traj, DD);
      auto stacked = [&](const Vector6& dd) {
        Trajectory t(N);
        rolloutStates(model, x0, U, t.x, dd);
        Eigen::VectorXd X(12 * N);
        for (int k = 0; k < N; ++k) X.segment<12>(12 * k) = t.x[k + 1];
        return X;
      };
      const double h = 1e-5;
      for (int j = 0; j < 6; ++j) {
        const Eigen::VectorXd fd = centralDifference(stacked, d, j, h);
        worst = std::max(worst, (fd - DD.col(j)).cwiseAbs().maxCoeff() / (1 + fd.norm()));
      }
    }
    EXPECT_LT(worst, 1e-7) << "substeps " << substeps;
  }
}

TEST(Riccati, TerminalCostSolvesTheDare) {
  const NpeSettings s = loadSettings(kConfig);
  const MpcProblem problem(s, s.model.horizon);
  Vector12 xn;
  Matrix12 A;
  Matrix12x4 B;
  problem.model().stepJacobians(Vector12::Zero(), problem.uHover(), xn, A, B);
  const Eigen::MatrixXd R = problem.rDiag().asDiagonal().toDenseMatrix();
  const Eigen::MatrixXd& P = problem.Pf();
  EXPECT_LT(dareResidual(A, B, problem.Q(), R, P), 1e-8 * P.cwiseAbs().maxCoeff());
  EXPECT_GT(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(P).eigenvalues().minCoeff(), 0.0);
  // The LQR gain from P stabilises the hover linearisation.
  const Eigen::MatrixXd K = (R + B.transpose() * P * B).ldlt().solve(B.transpose() * P * A);
  const Eigen::MatrixXd closed = A - B * K;
  EXPECT_LT(closed.eigenvalues().cwiseAbs().maxCoeff(), 1.0);
}

// doc/formulation.md "NLP": the unconstrained linearised MPC at hover must be stable with the
// shipped config (spectral radius < 1), which needs the terminal cost.
double hoverMpcSpectralRadius(const NpeSettings& s) {
  const MpcProblem problem(s, s.model.horizon);
  const int N = problem.horizon(), n = problem.numInputs();
  Trajectory traj(N);
  rolloutJacobians(problem.model(), Vector12::Zero(), problem.UHover(), traj);
  Eigen::MatrixXd AA(12 * N, 12), BB(12 * N, n);
  condense(traj, AA, BB);
  Eigen::MatrixXd QQ = Eigen::MatrixXd::Zero(12 * N, 12 * N);
  for (int k = 0; k < N; ++k) QQ.block<12, 12>(12 * k, 12 * k) = problem.weight(k + 1);
  Eigen::MatrixXd H = BB.transpose() * QQ * BB;
  H.diagonal() += problem.rDiag().replicate(N, 1);
  // U = -H^-1 BB' QQ AA x0 (reference 0): first input's gain.
  const Eigen::MatrixXd K = -H.ldlt().solve(BB.transpose() * QQ * AA).topRows(4);
  const Eigen::MatrixXd closed = traj.A[0] + traj.B[0] * K;
  return closed.eigenvalues().cwiseAbs().maxCoeff();
}

TEST(Riccati, HoverMpcIsStableWithTerminalCost) {
  NpeSettings s = loadSettings(kConfig);
  const double rho = hoverMpcSpectralRadius(s);
  EXPECT_LT(rho, 1.0);
  std::printf("closed-loop spectral radius at hover (shipped config): %.4f\n", rho);
}

}  // namespace
}  // namespace npe
