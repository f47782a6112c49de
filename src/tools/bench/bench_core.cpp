// Model, condensing and NLP benchmarks on the shipped configuration (N = 10, dt = 20 ms).
#include "npe_control/core/condensing.h"
#include "npe_control/core/local_qp.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/nlp.h"
#include "npe_control/core/settings.h"

#include <benchmark/benchmark.h>

namespace npe {
namespace {

const MpcProblem& shippedProblem() {
  static const NpeSettings settings = loadSettings(defaultConfigPath());
  static const MpcProblem problem(settings, settings.model.horizon);
  return problem;
}

Vector12 movingState() {
  Vector12 x = Vector12::Zero();
  x << 0.1, -0.2, 1.2, 1.5, -0.4, 0.3, 0.15, -0.1, 0.4, 0.5, -0.3, 0.2;
  return x;
}

void BM_Rk4StepJacobians(benchmark::State& state) {
  const QuadrotorModel& model = shippedProblem().model();
  Vector12 x = movingState(), xn;
  Vector4 u(7.0, 0.05, -0.02, 0.01);
  Matrix12 A;
  Matrix12x4 B;
  for (auto _ : state) {
    model.stepJacobians(x, u, xn, A, B);
    benchmark::DoNotOptimize(A.data());
    benchmark::DoNotOptimize(B.data());
  }
}
BENCHMARK(BM_Rk4StepJacobians);

// Condensing AA, BB from the A[k], B[k] of a trajectory (the rollout is BM_Rollout).
void BM_Condense(benchmark::State& state) {
  const MpcProblem& p = shippedProblem();
  Trajectory traj(p.horizon());
  rolloutJacobians(p.model(), movingState(), p.UHover(), traj);
  Eigen::MatrixXd AA(kNx * p.horizon(), kNx), BB(kNx * p.horizon(), p.numInputs());
  for (auto _ : state) {
    condense(traj, AA, BB);
    benchmark::DoNotOptimize(BB.data());
  }
}
BENCHMARK(BM_Condense);

// Rollout with exact Jacobians over the horizon (N steps of BM_Rk4StepJacobians).
void BM_RolloutJacobians(benchmark::State& state) {
  const MpcProblem& p = shippedProblem();
  Trajectory traj(p.horizon());
  const Vector12 x0 = movingState();
  for (auto _ : state) {
    rolloutJacobians(p.model(), x0, p.UHover(), traj);
    benchmark::DoNotOptimize(traj.A.back().data());
  }
}
BENCHMARK(BM_RolloutJacobians);

// Local QP data (rollout, condensing, H, h, Gamma) about an NLP solution.
void BM_BuildLocalQp(benchmark::State& state) {
  const MpcProblem& p = shippedProblem();
  NlpSolver nlp(p);
  const Eigen::VectorXd refs = p.constantReference({0, 0, 1.5}, 0.0);
  nlp.solve(Vector12::Zero(), refs, p.UHover());
  LocalQp qp;
  for (auto _ : state) {
    buildLocalQp(p, Vector12::Zero(), refs, Vector6::Zero(), nlp.solution(), qp);
    benchmark::DoNotOptimize(qp.H.data());
  }
}
BENCHMARK(BM_BuildLocalQp)->Unit(benchmark::kMicrosecond);

// The shipped problem with the SQP off (nlp.sqp_max_iterations 0): SLSQP alone.
const MpcProblem& slsqpProblem() {
  static const NpeSettings settings = [] {
    NpeSettings s = loadSettings(defaultConfigPath());
    s.nlp.sqp_max_iterations = 0;
    return s;
  }();
  static const MpcProblem problem(settings, settings.model.horizon);
  return problem;
}

// One NLP solved from x0 to a hold at target, cold start (hover inputs), per iteration.
void nlpSolve(benchmark::State& state, const MpcProblem& p, const Vector12& x0,
              const Eigen::Vector3d& target) {
  NlpSolver nlp(p);
  const Eigen::VectorXd refs = p.constantReference(target, 0.0);
  for (auto _ : state) nlp.solve(x0, refs, p.UHover());
  if (nlp.info().status != NlpStatus::kSolved) state.SkipWithError("NLP not solved");
  state.counters["evaluations"] = nlp.info().evaluations;
  state.counters["sqp_iterations"] = nlp.info().sqp_iterations;
}

Vector12 hoverAt(double z) {
  Vector12 x = Vector12::Zero();
  x[kPz] = z;
  return x;
}

// NLP from hover on the ground to a 1.5 m step.
void BM_NlpHoverToStep(benchmark::State& state) {
  nlpSolve(state, shippedProblem(), hoverAt(0.0), {0, 0, 1.5});
}
BENCHMARK(BM_NlpHoverToStep)->Unit(benchmark::kMillisecond);

// NLP from hover to a lateral target 2 m away (harder: more active rows).
void BM_NlpLateralStep(benchmark::State& state) {
  nlpSolve(state, shippedProblem(), hoverAt(1.5), {2.0, 0.0, 1.5});
}
BENCHMARK(BM_NlpLateralStep)->Unit(benchmark::kMillisecond);

// The same two with SLSQP alone, for the ratio.
void BM_NlpHoverToStepSlsqp(benchmark::State& state) {
  nlpSolve(state, slsqpProblem(), hoverAt(0.0), {0, 0, 1.5});
}
BENCHMARK(BM_NlpHoverToStepSlsqp)->Unit(benchmark::kMillisecond);

void BM_NlpLateralStepSlsqp(benchmark::State& state) {
  nlpSolve(state, slsqpProblem(), hoverAt(1.5), {2.0, 0.0, 1.5});
}
BENCHMARK(BM_NlpLateralStepSlsqp)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace npe
