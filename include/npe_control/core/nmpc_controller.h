/// @file nmpc_controller.h
/// Ideal NMPC baseline: the NLP (paper eq. 1) solved at every tick, warm-started from the
/// previous solution shifted by one step. Far too slow for 200 Hz (milliseconds per
/// solve); used by npe_eval with no latency as the quality reference. Where the NLP has no
/// feasible point it flies SLSQP's (nlp.slsqp_on_infeasible_start is on for it).
#pragma once

#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/nlp.h"

namespace npe {

class NmpcController {
 public:
  explicit NmpcController(const NpeSettings& settings);

  /// Solves the NLP at (x0, refs) under the disturbance estimate d (model.h) and returns its
  /// first input in u (within the input bounds). If the NLP is not solved (e.g. infeasible
  /// from x0), its best point is still applied, and the status says so. Allocates inside
  /// NLopt: not real-time safe.
  NlpStatus compute(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs, Vector4& u,
                    const Vector6& d = Vector6::Zero());

  const NlpInfo& info() const { return nlp_.info(); }
  const MpcProblem& problem() const { return problem_; }
  void reset() { warm_ = problem_.UHover(); }
  /// The last compute()'s NLP solution over the horizon (4N; hover before the first), its
  /// first input clamped as applied.
  void plannedInputs(Eigen::Ref<Eigen::VectorXd> U) const;

 private:
  MpcProblem problem_;
  NlpSolver nlp_;
  Eigen::VectorXd warm_, refs_;
};

}  // namespace npe
