#include "npe_control/core/nmpc_controller.h"

namespace npe {

namespace {

// The baseline flies whatever the NLP returns, so where the plant is past a state bound
// SLSQP's least-violating point matters (the worker keeps solved points only).
NpeSettings bestEffort(NpeSettings s) {
  s.nlp.slsqp_on_infeasible_start = true;
  return s;
}

}  // namespace

NmpcController::NmpcController(const NpeSettings& settings)
    : problem_(bestEffort(settings), settings.model.horizon), nlp_(problem_) {
  warm_ = problem_.UHover();
  refs_.setZero(kNx * problem_.horizon());
}

NlpStatus NmpcController::compute(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                                  Vector4& u, const Vector6& d) {
  refs_ = refs.head(refs_.size());
  const NlpStatus status = nlp_.solve(x0, refs_, warm_, d);
  const Eigen::VectorXd& U = nlp_.solution();
  if (U.allFinite()) {
    u = U.head<kNu>();
    warm_ = NlpSolver::shifted(U);
  } else {
    u = problem_.uHover();
    warm_ = problem_.UHover();
  }
  u = u.cwiseMax(problem_.uMin()).cwiseMin(problem_.uMax());
  return status;
}

void NmpcController::plannedInputs(Eigen::Ref<Eigen::VectorXd> U) const {
  const Eigen::VectorXd& solution = nlp_.solution();
  if (solution.size() == U.size() && solution.allFinite())
    U = solution;
  else
    U = problem_.UHover();
  U.head<kNu>() = U.head<kNu>().cwiseMax(problem_.uMin()).cwiseMin(problem_.uMax());
}

}  // namespace npe
