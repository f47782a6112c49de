#include "npe_control/core/nlp.h"

#include <nlopt.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <exception>

namespace npe {
namespace {

double objectiveTrampoline(unsigned, const double* u, double* grad, void* data) {
  return static_cast<NlpSolver*>(data)->objective(u, grad);
}

void constraintTrampoline(unsigned, double* result, unsigned, const double* u, double* grad,
                          void* data) {
  static_cast<NlpSolver*>(data)->constraints(result, u, grad);
}

double elapsedS(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

}  // namespace

const char* toString(NlpStatus s) {
  switch (s) {
    case NlpStatus::kSolved:
      return "solved";
    case NlpStatus::kInfeasible:
      return "infeasible";
    case NlpStatus::kTimeLimit:
      return "time_limit";
    case NlpStatus::kFailed:
      return "failed";
    case NlpStatus::kInvalidInput:
      return "invalid_input";
    case NlpStatus::kElastic:
      return "elastic";
  }
  return "unknown";
}

NlpSolver::NlpSolver(const MpcProblem& problem)
    : problem_(problem),
      traj_(problem.horizon()),
      sqp_solver_(problem.numInputs(), problem.numStateRows() + 2 * problem.numInputs(),
                  problem.settings().qp),
      elastic_qp_(problem) {
  const int n = problem.numInputs(), N = problem.horizon();
  const NlpSettings& s = problem.settings().nlp;
  opt_ = std::make_unique<nlopt::opt>(nlopt::LD_SLSQP, n);
  // SLSQP is not scale invariant: optimise s = (U - U_h) / scale with scale the half range
  // of each input, so thrust [N] and torques [N m] weigh alike (fewer iterations).
  scale_ = 0.5 * (problem.UMax() - problem.UMin());
  const Eigen::VectorXd s_lo = (problem.UMin() - problem.UHover()).cwiseQuotient(scale_);
  const Eigen::VectorXd s_hi = (problem.UMax() - problem.UHover()).cwiseQuotient(scale_);
  opt_->set_lower_bounds(std::vector<double>(s_lo.data(), s_lo.data() + n));
  opt_->set_upper_bounds(std::vector<double>(s_hi.data(), s_hi.data() + n));
  opt_->set_min_objective(objectiveTrampoline, this);
  opt_->add_inequality_mconstraint(constraintTrampoline, this,
                                   std::vector<double>(problem.numStateRows(), s.constraint_tol));
  opt_->set_ftol_rel(s.ftol_rel);
  opt_->set_xtol_rel(s.xtol_rel);
  opt_->set_maxeval(s.max_evaluations);
  opt_->set_maxtime(s.time_limit_s);
  time_limit_s_ = s.time_limit_s;
  refs_.setZero(kNx * N);
  U_.setZero(n);
  U_target_ = problem.UHover();
  X_target_.setZero(kNx * N);
  u_cached_.setZero(n);
  s_cached_.setZero(n);
  terminal_weight_ = problem.weight(N);
  AA_.setZero(kNx * N, kNx);
  BB_.setZero(kNx * N, n);
  qe_.setZero(kNx * N);
  g_.setZero(problem.numStateRows());
  sqp_qp_.resize(problem);
  sqp_trial_.setZero(n);
}

NlpSolver::~NlpSolver() = default;

void NlpSolver::evaluate(const double* s) {
  const int n = problem_.numInputs();
  if (cache_valid_ && std::memcmp(s, s_cached_.data(), sizeof(double) * n) == 0) return;
  std::memcpy(s_cached_.data(), s, sizeof(double) * n);
  u_cached_ = problem_.UHover() + scale_.cwiseProduct(Eigen::Map<const Eigen::VectorXd>(s, n));
  const Eigen::VectorXd& U = u_cached_;
  rolloutJacobians(problem_.model(), x0_, U, traj_, d_);
  condense(traj_, AA_, BB_);
  const int N = problem_.horizon();
  cost_ = 0.0;
  for (int k = 0; k < N; ++k) {
    const Vector12 e = MpcProblem::stateError(traj_.x[k + 1], X_target_.segment<kNx>(kNx * k));
    auto qe = qe_.segment<kNx>(kNx * k);
    qe.noalias() = (k + 1 < N ? problem_.weight(k + 1) : terminal_weight_) * e;
    const Vector4 du = U.segment<kNu>(kNu * k) - U_target_.segment<kNu>(kNu * k);
    cost_ += 0.5 * e.dot(qe) + 0.5 * du.dot(problem_.rDiag().cwiseProduct(du));
  }
  problem_.stateConstraints(traj_.x, g_);
  cache_valid_ = true;
}

double NlpSolver::merit(const Eigen::VectorXd& U, double nu, double* violation) {
  ++evaluations_;
  rolloutStates(problem_.model(), x0_, U, traj_.x, d_);
  problem_.stateConstraints(traj_.x, g_);
  *violation = g_.cwiseMax(0.0).sum();
  return problem_.cost(traj_.x, refs_, U, d_) + nu * *violation;
}

bool NlpSolver::sqp(const Eigen::VectorXd& U_init) {
  // Sequential quadratic programming with the Gauss-Newton Hessian: each iteration solves
  // the local QP of doc/formulation.md "Local QP" at the iterate (theta = 0: its gradient is
  // the NLP's, its rows the state bounds linearised and the input bounds) and steps along
  // its solution, backtracking on the exact L1 merit J + nu sum max(0, g). The input rows
  // keep every trial point inside the input box. It stops where the step is below
  // sqp_step_ratio * accept_max_ubar, without taking it: the element builder's acceptance
  // test solves that same QP.
  const NlpSettings& s = problem_.settings().nlp;
  const int ns = problem_.numStateRows();
  const double tol = s.sqp_step_ratio * s.accept_max_ubar;
  cache_valid_ = false;
  U_ = U_init;
  double nu = 0.0, viol = 0.0, phi = 0.0;
  for (int it = 0; it < s.sqp_max_iterations; ++it) {
    if (elapsedS(start_) >= time_limit_s_) return false;  // SLSQP then reports the limit
    buildLocalQp(problem_, x0_, refs_, d_, U_, sqp_qp_);
    ++info_.sqp_iterations;
    if (sqp_solver_.solve(sqp_qp_.H, sqp_qp_.h0, sqp_qp_.Gamma, sqp_qp_.gamma0) !=
        QpStatus::kOptimal) {
      // E.g. the linearised state bounds cannot all hold. At the start (U_init's own rollout
      // is then outside them too: Ubar = 0 would be feasible otherwise) the plant is past a
      // bound that no input brings it back inside of in time.
      start_infeasible_ = it == 0 && sqp_solver_.info().status == QpStatus::kInfeasible;
      return false;
    }
    const Eigen::VectorXd& step = sqp_solver_.solution();
    if (!step.allFinite()) return false;
    if (step.cwiseAbs().maxCoeff() <= tol) {
      // Not taken: the builder's local QP at U_ is this one, so its |Ubar(0)| is |step|.
      merit(U_, 0.0, &viol);  // a fixed point outside the state bounds is SLSQP's to judge
      return g_.maxCoeff() <= s.accept_max_violation;
    }
    // nu above the state rows' multipliers makes the merit exact (Nocedal & Wright 18.3).
    nu = std::max(nu, 2.0 * sqp_solver_.multipliers().head(ns).maxCoeff());
    phi = merit(U_, nu, &viol);
    const double slope = sqp_qp_.h0.dot(step) - nu * viol;  // directional derivative bound
    double alpha = 1.0;
    for (;;) {
      sqp_trial_ = (U_ + alpha * step).cwiseMax(problem_.UMin()).cwiseMin(problem_.UMax());
      double trial_viol = 0.0;
      const double trial = merit(sqp_trial_, nu, &trial_viol);
      if (std::isfinite(trial) && trial <= phi + 1e-4 * alpha * std::min(slope, 0.0)) {
        U_ = sqp_trial_;
        phi = trial;
        viol = trial_viol;
        break;
      }
      alpha *= 0.5;
      if (alpha < 1.0 / 64.0) return false;
    }
  }
  return false;
}

double NlpSolver::elasticMerit(const Eigen::VectorXd& U) {
  ++evaluations_;
  rolloutStates(problem_.model(), x0_, U, traj_.x, d_);
  problem_.stateConstraints(traj_.x, g_);
  return problem_.cost(traj_.x, refs_, U, d_) + problem_.elasticPenalty(g_);
}

bool NlpSolver::elasticSqp(const Eigen::VectorXd& U_init) {
  // sqp() on the elastic NLP, min J + sum_i rho c_i + eps c_i^2 / 2 with c_i = max(0, g_i):
  // each step the elastic local QP's, backtracking on that objective itself (smooth enough:
  // its gradient is continuous, its kinks are where a slack starts, which the QP models).
  const NlpSettings& s = problem_.settings().nlp;
  const double tol = s.sqp_step_ratio * s.accept_max_ubar;
  cache_valid_ = false;
  U_ = U_init;
  double phi = elasticMerit(U_);
  for (int it = 0; it < s.sqp_max_iterations; ++it) {
    if (elapsedS(start_) >= time_limit_s_) return false;
    buildLocalQp(problem_, x0_, refs_, d_, U_, sqp_qp_);
    ++info_.sqp_iterations;
    if (!elastic_qp_.solve(sqp_qp_, sqp_qp_.h0, sqp_qp_.gamma0)) return false;
    const Eigen::VectorXd& step = elastic_qp_.step();
    const double predicted = elastic_qp_.predictedChange();
    if (step.cwiseAbs().maxCoeff() <= tol) return std::isfinite(phi);
    double alpha = 1.0;
    for (;;) {
      sqp_trial_ = (U_ + alpha * step).cwiseMax(problem_.UMin()).cwiseMin(problem_.UMax());
      const double trial = elasticMerit(sqp_trial_);
      if (std::isfinite(trial) && trial <= phi + 1e-4 * alpha * std::min(predicted, 0.0)) {
        U_ = sqp_trial_;
        phi = trial;
        break;
      }
      alpha *= 0.5;
      if (alpha < 1.0 / 64.0) return false;
    }
  }
  return false;
}

void NlpSolver::setTimeLimit(double seconds) {
  time_limit_s_ = seconds;
  opt_->set_maxtime(seconds);
}

double NlpSolver::objective(const double* s, double* grad) {
  ++evaluations_;
  if (fault_ == Fault::kForcedStop) opt_->force_stop();
  if (fault_ == Fault::kNaNObjective) {
    if (grad) std::fill(grad, grad + problem_.numInputs(), std::nan(""));
    return std::nan("");
  }
  evaluate(s);
  if (grad) {
    const int n = problem_.numInputs();
    Eigen::Map<Eigen::VectorXd> gr(grad, n);
    gr.noalias() = BB_.transpose() * qe_;
    gr.array() +=
        problem_.rDiag().replicate(problem_.horizon(), 1).array() * (u_cached_ - U_target_).array();
    gr.array() *= scale_.array();  // chain rule through U = U_h + scale s
  }
  return cost_;
}

void NlpSolver::constraints(double* result, const double* s, double* grad) {
  evaluate(s);
  const int m = problem_.numStateRows(), n = problem_.numInputs(), per = problem_.rowsPerStep();
  Eigen::Map<Eigen::VectorXd>(result, m) = g_;
  if (grad) {
    // Row-major m x n: d g_(k,i) / dU = sign * BB row (12 k + index).
    Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> gr(grad, m,
                                                                                          n);
    for (int k = 0; k < problem_.horizon(); ++k)
      for (int i = 0; i < per; ++i) {
        const StateRow& row = problem_.stateRows()[i];
        gr.row(k * per + i) =
            row.sign * BB_.row(kNx * k + row.index).cwiseProduct(scale_.transpose());
      }
  }
}

bool NlpSolver::slsqp(const Eigen::VectorXd& U_init) {
  const int n = problem_.numInputs();
  std::vector<double> u(n);  // scaled variables s
  for (int i = 0; i < n; ++i) u[i] = (U_init[i] - problem_.UHover()[i]) / scale_[i];
  double f = 0.0;
  bool threw = false;
  try {
    const nlopt::result r = opt_->optimize(u, f);
    info_.nlopt_code = static_cast<int>(r);
  } catch (const nlopt::roundoff_limited& e) {
    // SLSQP often reports this at good points: judged below by checking the point.
    info_.nlopt_code = static_cast<int>(nlopt::ROUNDOFF_LIMITED);
    info_.nlopt_message = e.what();
  } catch (const nlopt::forced_stop& e) {
    info_.nlopt_code = static_cast<int>(nlopt::FORCED_STOP);
    info_.nlopt_message = e.what();
    threw = true;
  } catch (const std::exception& e) {
    info_.nlopt_code = static_cast<int>(nlopt::FAILURE);
    info_.nlopt_message = e.what();
    threw = true;
  }
  if (info_.nlopt_message.empty())
    info_.nlopt_message = opt_->get_errmsg() ? opt_->get_errmsg() : "";
  // Rounding in the unscaling may step a bound by an ulp: the caller clamps.
  U_ = problem_.UHover() + scale_.cwiseProduct(Eigen::Map<const Eigen::VectorXd>(u.data(), n));
  return !threw;
}

NlpStatus NlpSolver::solve(const Vector12& x0, const Eigen::VectorXd& refs,
                           const Eigen::VectorXd& U_init, const Vector6& d) {
  start_ = std::chrono::steady_clock::now();
  info_ = NlpInfo();
  evaluations_ = 0;
  const int n = problem_.numInputs();
  if (refs.size() != refs_.size() || U_init.size() != n || !x0.allFinite() || !refs.allFinite() ||
      !U_init.allFinite() || !d.allFinite()) {
    info_.status = NlpStatus::kInvalidInput;
    info_.nlopt_message =
        "non-finite or wrongly sized x0, references, initial inputs or disturbance";
    return info_.status;
  }
  x0_ = x0;
  d_ = d;
  // The step targets depend on the references and d only: once per solve, not per evaluation.
  problem_.horizonTargets(refs, d, X_target_, U_target_);
  terminal_weight_ = problem_.terminalWeight(MpcProblem::terminalYaw(refs));
  refs_ = refs;
  cache_valid_ = false;
  const Eigen::VectorXd u0 = U_init.cwiseMax(problem_.UMin()).cwiseMin(problem_.UMax());
  bool threw = false;
  start_infeasible_ = false;
  if (problem_.settings().nlp.sqp_max_iterations > 0 && fault_ == Fault::kNone && sqp(u0)) {
    info_.sqp_converged = true;
    info_.nlopt_message = "sqp";
  } else if (start_infeasible_ && problem_.settings().nlp.elastic && elasticSqp(u0)) {
    info_.sqp_converged = info_.elastic = true;
    info_.nlopt_message = "elastic sqp";
  } else if (start_infeasible_ && !problem_.settings().nlp.slsqp_on_infeasible_start) {
    U_ = u0;  // judged infeasible below
    info_.nlopt_message = problem_.settings().nlp.elastic
                              ? "sqp: the local QP at the initial inputs has no solution, and "
                                "the elastic SQP did not converge"
                              : "sqp: the local QP at the initial inputs has no solution";
  } else {
    // SLSQP has what is left of the time limit (NLopt reads maxtime <= 0 as none).
    opt_->set_maxtime(std::max(time_limit_s_ - elapsedS(start_), 1e-9));
    threw = !slsqp(u0);
    opt_->set_maxtime(time_limit_s_);
  }
  U_ = U_.cwiseMax(problem_.UMin()).cwiseMin(problem_.UMax());
  info_.evaluations = evaluations_;
  if (!U_.allFinite()) {
    info_.status = NlpStatus::kFailed;
  } else {
    // Judge the point itself: a fresh nonlinear rollout (states only: no Jacobians, no
    // condensing; the cache no longer matches AA_, BB_ afterwards).
    cache_valid_ = false;
    rolloutStates(problem_.model(), x0_, U_, traj_.x, d_);
    cost_ = problem_.cost(traj_.x, refs_, U_, d_);
    problem_.stateConstraints(traj_.x, g_);
    info_.cost = cost_;
    info_.max_violation = std::max(0.0, g_.maxCoeff());
    const bool feasible = info_.max_violation <= problem_.settings().nlp.accept_max_violation;
    if (feasible && !threw && std::isfinite(cost_)) {
      info_.status = NlpStatus::kSolved;
    } else if (info_.elastic && std::isfinite(cost_)) {
      info_.status = NlpStatus::kElastic;
    } else if (threw || !std::isfinite(cost_)) {
      info_.status = NlpStatus::kFailed;
      if (info_.nlopt_message.empty()) info_.nlopt_message = "non-finite cost";
    } else if (info_.nlopt_code == nlopt::MAXTIME_REACHED ||
               info_.nlopt_code == nlopt::MAXEVAL_REACHED) {
      info_.status = NlpStatus::kTimeLimit;
    } else {
      info_.status = NlpStatus::kInfeasible;
    }
  }
  info_.solve_time_ms = 1e3 * elapsedS(start_);
  return info_.status;
}

Eigen::VectorXd NlpSolver::shifted(const Eigen::VectorXd& U) {
  Eigen::VectorXd out(U.size());
  const int n = static_cast<int>(U.size());
  out.head(n - kNu) = U.tail(n - kNu);
  out.tail<kNu>() = U.tail<kNu>();
  return out;
}

}  // namespace npe
