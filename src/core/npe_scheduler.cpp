#include "npe_control/core/npe_scheduler.h"

#include "npe_control/core/table_file.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <stdexcept>

namespace npe {
namespace {

void copyMessage(char* dst, std::size_t size, const char* src) {
  std::snprintf(dst, size, "%s", src);
}

}  // namespace

const char* toString(WorkerFault f) {
  switch (f) {
    case WorkerFault::kNone:
      return "none";
    case WorkerFault::kNlpFailure:
      return "nlp_failure";
    case WorkerFault::kNlpTimeout:
      return "nlp_timeout";
    case WorkerFault::kNlpNaN:
      return "nlp_nan";
    case WorkerFault::kQpInfeasible:
      return "qp_infeasible";
    case WorkerFault::kQpMaxIterations:
      return "qp_max_iterations";
    case WorkerFault::kException:
      return "exception";
  }
  return "unknown";
}

NpeScheduler::NpeScheduler(const NpeSettings& settings, const SchedulerOptions& options)
    : settings_(settings),
      options_(options),
      problem_(settings_, settings_.model.horizon),
      table_(problem_, settings_.table.max_size),
      saver_(problem_, settings_.table.max_size),
      intermediate_(settings_, settings_.intermediate.horizon),
      local_(problem_),
      nlp_(problem_),
      builder_(problem_),
      region_checker_(problem_) {
  warm_ = problem_.UHover();
  local_plan_ = lmpc_plan_ = problem_.UHover();
  if (!(options_.control_dt_s > 0.0))
    throw std::invalid_argument("NpeScheduler: control_dt_s must be > 0");
  job_.refs.setZero(kNx * problem_.horizon());
  job_.u_init = problem_.UHover();
  job_.parent_x0.setZero();
  job_.parent_d.setZero();
  job_.parent_refs.setZero(kRefPerStep * problem_.horizon());
  job_.parent_U = problem_.UHover();
  region_theta_.setZero(thetaSize(problem_.horizon()));
  missed_.x0.setZero();
  missed_.d.setZero();
  missed_.refs.setZero(kNx * problem_.horizon());
  missed_.u_init = problem_.UHover();
  result_.snapshot = std::make_unique<LocalSnapshot>(problem_);
  if (options_.mode == WorkerMode::kDeterministic && options_.deliver_after_ticks >= 0)
    delivery_s_ = options_.deliver_after_ticks * options_.control_dt_s;
  if (options_.mode == WorkerMode::kThreaded) worker_ = std::thread([this] { workerLoop(); });
}

NpeScheduler::~NpeScheduler() { stop(); }

void NpeScheduler::stop() {
  stop_.store(true, std::memory_order_release);
  wake_.notify_all();
  if (worker_.joinable()) worker_.join();
}

void NpeScheduler::workerLoop() {
  while (!stop_.load(std::memory_order_acquire)) {
    {
      std::unique_lock<std::mutex> lock(wake_mutex_);
      // The query thread notifies without the mutex (it must never wait for it), so a
      // wake-up can be missed; the timed wait bounds that to 2 ms.
      wake_.wait_for(lock, std::chrono::milliseconds(2), [this] {
        return job_ready_.load(std::memory_order_acquire) || stop_.load(std::memory_order_acquire);
      });
    }
    if (stop_.load(std::memory_order_acquire)) break;
    if (!job_ready_.load(std::memory_order_acquire)) continue;
    job_ready_.store(false, std::memory_order_relaxed);
    runJob();
    result_ready_.store(true, std::memory_order_release);
  }
}

void NpeScheduler::runJob() {
  // Worker side (or inside step() in deterministic mode). Everything may allocate here.
  result_.element.reset();
  result_.nlp_solved = false;
  result_.from_region = false;
  result_.region_tried = false;
  result_.nlp_ms = result_.local_qp_ms = result_.law_ms = 0.0;
  result_.failure[0] = '\0';
  result_.snapshot_filled = false;
  const WorkerFault fault = options_.fault_for_job ? options_.fault_for_job() : WorkerFault::kNone;
  // Drills arm the solvers' real failure paths; they are disarmed after the job.
  nlp_.setFault(fault == WorkerFault::kNlpFailure ? NlpSolver::Fault::kForcedStop
                : fault == WorkerFault::kNlpNaN   ? NlpSolver::Fault::kNaNObjective
                                                  : NlpSolver::Fault::kNone);
  nlp_.setTimeLimit(fault == WorkerFault::kNlpTimeout ? 1e-6 : settings_.nlp.time_limit_s);
  builder_.setInjectInfeasible(fault == WorkerFault::kQpInfeasible);
  builder_.setQpMaxIterations(fault == WorkerFault::kQpMaxIterations ? 1
                                                                     : settings_.qp.max_iterations);
  try {
    if (options_.before_job) options_.before_job();
    if (fault == WorkerFault::kException) throw std::runtime_error("injected worker exception");
    // A miss: first the law of a neighbouring region of the newest element's local QP (no
    // NLP if it is valid here). Not in the drills, which arm the NLP's and the QP's failures.
    if (job_.try_region && fault == WorkerFault::kNone && job_.lead_s <= 0.0) {
      result_.region_tried = true;
      if (regionElement()) return;
    }
    // The timeout drill starts from hover, where a 1 us limit always stops SLSQP short (from
    // a good start the point it returns may already pass the acceptance tests).
    if (job_.lead_s > 0.0) solveAhead();
    const NlpStatus st =
        nlp_.solve(job_.x0, job_.refs,
                   fault == WorkerFault::kNlpTimeout ? problem_.UHover() : job_.u_init, job_.d);
    result_.nlp_ms = nlp_.info().solve_time_ms;
    if (st != NlpStatus::kSolved && st != NlpStatus::kElastic) {
      std::snprintf(result_.failure, sizeof(result_.failure), "nlp %s (max violation %.3g, %s)",
                    toString(st), nlp_.info().max_violation, nlp_.info().nlopt_message.c_str());
      return;
    }
    result_.nlp_solved = true;
    auto element = std::make_unique<TableElement>();
    BuildInfo info;
    const bool ok = builder_.build(job_.x0, job_.refs, job_.d, nlp_.solution(), *element, info,
                                   nullptr, nlp_.localQpAtSolution());
    result_.local_qp_ms = info.local_qp_ms;
    result_.law_ms = info.law_ms;
    if (!ok) {
      std::snprintf(result_.failure, sizeof(result_.failure),
                    "element %s (local QP %s, |Ubar(0)| %.3g)", toString(info.status),
                    toString(info.qp_status), info.ubar0_inf);
      return;
    }
    // The local intermediate's QP: the one the element was built from, about the NLP's
    // point, without the elastic rows' penalties (its soft rows take their place).
    if (settings_.intermediate.local_qp) {
      const LocalQp* qp = nlp_.localQpAtSolution();
      result_.snapshot_filled =
          result_.snapshot->fill(qp ? *qp : builder_.localQp(), job_.x0, job_.refs, job_.d,
                                 nlp_.solution(), settings_.nlp);
    }
    result_.element = std::move(element);
  } catch (const std::exception& e) {
    std::snprintf(result_.failure, sizeof(result_.failure), "worker exception: %s", e.what());
    result_.element.reset();
  } catch (...) {
    copyMessage(result_.failure, sizeof(result_.failure), "worker exception (unknown)");
    result_.element.reset();
  }
}

bool NpeScheduler::regionElement() {
  // The parent's local QP is a second-order model of the NLP about the parent's solution
  // whose other critical regions (other active sets) the parent's law does not cover; the
  // missed tick's theta lies in one of them. Its law costs a QP solve and a law instead of
  // an NLP, and it is kept only if it passes both validity tests at the missed tick.
  const Eigen::VectorXd parent_refs = expandRefs(job_.parent_refs);  // the worker may allocate
  computeTheta(job_.x0, job_.refs, job_.d, job_.parent_x0, job_.parent_refs, job_.parent_d,
               region_theta_);
  BuildInfo qp_info, info;
  if (!builder_.regionActiveSet(job_.parent_x0, parent_refs, job_.parent_d, job_.parent_U,
                                region_theta_, region_active_, qp_info, &region_elastic_))
    return false;
  auto element = std::make_unique<TableElement>();
  if (!builder_.build(job_.parent_x0, parent_refs, job_.parent_d, job_.parent_U, *element, info,
                      nullptr, &builder_.localQp(), &region_active_, &region_elastic_))
    return false;
  KktReport report;
  if (!region_checker_.check(*element, job_.x0, job_.refs, job_.d, report)) return false;
  result_.element = std::move(element);
  result_.from_region = true;
  result_.local_qp_ms = qp_info.local_qp_ms + info.local_qp_ms;
  result_.law_ms = info.law_ms;
  return true;
}

void NpeScheduler::solveAhead() {
  // The state: RK4 of the model over the lead with the tick's command held (the worker's
  // model, so the prediction is the one the NLP itself would make).
  const Vector12 x_ahead = problem_.model().rk4(job_.x0, job_.u_hold, job_.d, job_.lead_s);
  if (!x_ahead.allFinite()) return;
  job_.x0 = x_ahead;
  // The references r(t + lead + k dt), linear between the samples r(t + k dt) (and past the
  // last one); exact for a hold and for a reference linear over the step.
  const int N = problem_.horizon();
  const double a = std::min(job_.lead_s / problem_.model().dt(), 1.0);
  Eigen::VectorXd& r = job_.refs;
  const Vector12 last_step =
      N > 1 ? Vector12(r.segment<kNx>(kNx * (N - 1)) - r.segment<kNx>(kNx * (N - 2)))
            : Vector12::Zero();
  for (int k = 0; k + 1 < N; ++k)
    r.segment<kNx>(kNx * k) += a * (r.segment<kNx>(kNx * (k + 1)) - r.segment<kNx>(kNx * k));
  r.segment<kNx>(kNx * (N - 1)) += a * last_step;
}

void NpeScheduler::postJob(double t_s, const Vector12& x0,
                           const Eigen::Ref<const Eigen::VectorXd>& refs, const Vector6& d,
                           const Eigen::Ref<const Eigen::VectorXd>& u_init, const Vector4& u_hold,
                           double lead_s, bool try_region) {
  posted_at_s_ = t_s;
  job_.try_region = try_region && settings_.table.neighbour_regions && table_.size() > 0;
  if (job_.try_region) {
    // The newest element: the one that served the last table tick, or the last learnt.
    const TableElement& parent = *table_.elements().front();
    job_.try_region =
        parent.refs.size() == job_.parent_refs.size() && parent.U.size() == job_.parent_U.size();
    if (job_.try_region) {
      job_.parent_x0 = parent.x0;
      job_.parent_d = parent.d;
      job_.parent_refs = parent.refs;  // same sizes: no allocation
      job_.parent_U = parent.U;
    }
  }
  job_.x0 = x0;
  job_.u_hold = u_hold;
  job_.lead_s = lead_s;
  job_.u_init = u_init;  // same size: no allocation
  job_.d = d;
  job_.refs = refs.head(job_.refs.size());  // same size: no allocation
  ++counters_.jobs;
  job_running_.store(true, std::memory_order_release);
  if (options_.mode == WorkerMode::kThreaded) {
    job_ready_.store(true, std::memory_order_release);
    wake_.notify_one();
  } else {
    const auto start = std::chrono::steady_clock::now();
    runJob();
    inline_job_ms_ = elapsedMs(start);
    const double wall_s = inline_job_ms_ * 1e-3;
    const long delay =
        options_.deliver_after_ticks_for_job ? std::max(0, options_.deliver_after_ticks_for_job())
        : options_.deliver_after_ticks >= 0
            ? options_.deliver_after_ticks
            : std::max(1L, static_cast<long>(std::ceil(wall_s / options_.control_dt_s)));
    deliver_at_tick_ = tick_ + delay;
  }
}

void NpeScheduler::rememberMiss(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                                const Vector6& d, bool near) {
  missed_.pending = true;
  missed_.x0 = x0;
  missed_.d = d;
  missed_.refs = refs.head(missed_.refs.size());  // same size: no allocation
  missPlan(missed_.u_init, near);
}

void NpeScheduler::missPlan(Eigen::Ref<Eigen::VectorXd> U, bool near) const {
  if (near)
    U = table_.nearInputs();
  else if (plan_ == Plan::kLocal)
    local_.plannedInputs(U);
  else
    intermediate_.plannedInputs(U);
}

bool NpeScheduler::workerIdle(double t_s) const {
  return !job_running_.load(std::memory_order_acquire) && t_s >= retry_at_s_;
}

bool NpeScheduler::settled(const Vector12& x0) const {
  // An offset is steady only at rest; during the approach every tick is a new point.
  const ValiditySettings& v = settings_.validity;
  return x0.segment<3>(kVx).norm() <= v.refine_max_speed_mps &&
         x0.segment<3>(kWx).norm() <= v.refine_max_rate_radps;
}

bool NpeScheduler::referenceHolds(const Eigen::Ref<const Eigen::VectorXd>& refs) const {
  // Every sample equals the first and none moves: a setpoint, not a trajectory.
  const int N = problem_.horizon();
  const auto r0 = refs.head<kNx>();
  if (r0.segment<3>(kVx).cwiseAbs().maxCoeff() > 1e-9) return false;
  for (int k = 1; k < N; ++k)
    if ((refs.segment<kNx>(kNx * k) - r0).cwiseAbs().maxCoeff() > 1e-9) return false;
  return true;
}

void NpeScheduler::takeResult(StepResult& out, double t_s) {
  if (options_.mode == WorkerMode::kThreaded) {
    if (!result_ready_.load(std::memory_order_acquire)) return;
    result_ready_.store(false, std::memory_order_relaxed);
  } else {
    if (deliver_at_tick_ < 0 || tick_ < deliver_at_tick_) return;
    deliver_at_tick_ = -1;
  }
  const auto start = std::chrono::steady_clock::now();
  // Every job is one NLP solve, successful or not, unless a neighbouring region made its
  // element.
  counters_.region_attempts += result_.region_tried;
  if (result_.from_region) {
    ++counters_.region_elements;
  } else {
    ++counters_.nlp_solves;
    timings_.nlp.record(result_.nlp_ms);
  }
  const double delivery = t_s - posted_at_s_;
  delivery_s_ = delivery_s_ < 0.0 ? delivery : 0.75 * delivery_s_ + 0.25 * delivery;
  out.job_finished = true;
  out.job_nlp_ms = result_.nlp_ms;
  if (result_.snapshot_filled) {
    local_.swap(result_.snapshot);
    result_.snapshot_filled = false;
    // A new QP: judged again at the next miss if the linear MPC was chosen (a QP nearer the
    // vehicle may now be the better plan); a chosen local intermediate takes it as it is.
    if (!local_chosen_) local_judged_ = false;
  }
  if (result_.element) {
    timings_.local_qp.record(result_.local_qp_ms);
    ControllerTable::ElementPtr evicted = table_.insert(std::move(result_.element), t_s);
    if (evicted) {
      ++counters_.evictions;
      saver_.retire(std::move(evicted));  // freed on the saver thread
    }
    ++counters_.elements_added;
    out.element_added = true;
    // Every other element already failed at the missed tick; only the new one can cover it.
    if (missed_.pending &&
        table_.validAt(*table_.elements().front(), missed_.x0, missed_.refs, missed_.d))
      missed_.pending = false;
    // Table I's "add element": computing the law (worker) plus inserting it (here).
    out.job_local_qp_ms = result_.local_qp_ms;
    out.job_add_element_ms = result_.law_ms + elapsedMs(start);
    timings_.add_element.record(out.job_add_element_ms);
  } else {
    if (result_.nlp_solved)
      ++counters_.build_failures;
    else
      ++counters_.nlp_failures;
    copyMessage(counters_.last_failure, sizeof(counters_.last_failure), result_.failure);
    retry_at_s_ = t_s + options_.retry_after_s;
  }
  job_running_.store(false, std::memory_order_release);
}

bool NpeScheduler::plannedInputs(Eigen::Ref<Eigen::VectorXd> U) const {
  if (plan_ == Plan::kNone) return false;
  if (plan_ == Plan::kElement)
    U = table_.checker().lastInputs();  // the serving element passed the last nonlinear test
  else
    missPlan(U, plan_ == Plan::kNear);
  U.head<kNu>() = applied_;
  return true;
}

StepResult NpeScheduler::step(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                              double t_s, const Vector6& d) {
  const auto start = std::chrono::steady_clock::now();
  StepResult out;
  takeResult(out, t_s);
  saver_.poll();  // hands dropped elements to the saver thread to free
  ++counters_.ticks;

  const auto q_start = std::chrono::steady_clock::now();
  // While the reference holds, an exact element serves before an inexact one that is met
  // first (refinement below), so that a hold learnt on an earlier flight is not solved again.
  const double refine_eps = settings_.validity.refine_eps;
  const bool holds = refine_eps > 0.0 && referenceHolds(refs);
  const QueryResult q = table_.query(x0, refs, d, t_s, holds ? refine_eps : 0.0);
  out.query_ms = elapsedMs(q_start);
  timings_.query.record(out.query_ms);
  out.report = q.last_report;
  counters_.examined += q.examined();
  counters_.linear_checks += q.checked;
  counters_.nonlinear_checks += q.nonlinear_checked;
  counters_.max_nonlinear_checks =
      std::max<long>(counters_.max_nonlinear_checks, q.nonlinear_checked);
  if (q.found && q.u.allFinite()) {
    out.u = q.u;
    out.controller_id = q.id;
    ++counters_.table_ticks;
    counters_.successor_ticks += q.successor;
    // Refinement (not in the paper): a law used near the edge of its region is valid but not
    // optimal, and during a hold it stays valid forever, leaving a steady offset. The worker
    // is idle then, so it solves the NLP here; the new element, exact at this point, goes to
    // the front of the table and serves from the next tick on.
    if (missed_.pending && workerIdle(t_s)) {
      // Backfill: the worker is free and this tick needs nothing, so it learns the tick the
      // table missed while it was busy (not covered by what arrived since).
      missed_.pending = false;
      postJob(t_s, missed_.x0, missed_.refs, missed_.d, missed_.u_init);
      out.job_posted = true;
      ++counters_.backfills;
    } else if (holds && q.exact_search_done && q.last_report.stationarity > refine_eps &&
               settled(x0) && workerIdle(t_s) && x0.allFinite() && d.allFinite()) {
      // The serving element (now at the front) solved a neighbouring NLP: its U* is a start
      // close to this one's solution.
      postJob(t_s, x0, refs, d, table_.elements().front()->U);
      out.job_posted = true;
      ++counters_.refinements;
    }
  } else {
    if (q.near && q.near_u.allFinite()) {
      // A nearly valid element: its rollout on the nonlinear model is feasible and its
      // inputs are within near_eps of stationary, closer to the NLP than the intermediate's
      // model linearised about hover. The tick is still a miss: the worker learns it.
      out.u = q.near_u;
      out.controller_id = q.near_id;
      out.near = true;
      ++counters_.table_ticks;
      ++counters_.near_ticks;
    } else {
      out.controller_id = 0;
      ++counters_.intermediate_ticks;
      const auto i_start = std::chrono::steady_clock::now();
      // Far from the newest element its local QP is no model of the NLP. So at the first tick
      // of a run of misses both intermediates run, and the one whose plan the elastic NLP's
      // objective on the nonlinear model prefers flies the run (the linear MPC until a new
      // snapshot, which is judged again); the other ticks run that one alone.
      Vector4 u_local;
      const bool judge = !local_judged_;
      const bool local = settings_.intermediate.local_qp && (judge || local_chosen_) &&
                         local_.compute(x0, refs, d, u_local);
      if (!local || judge) out.fallback = !intermediate_.compute(x0, refs, out.u, d);
      if (local && !judge) {
        out.local = true;
      } else if (local) {
        local_.plannedInputs(local_plan_);
        local_plan_.head<kNu>() = u_local;
        intermediate_.plannedInputs(lmpc_plan_);
        lmpc_plan_.head<kNu>() = out.u;
        const auto r = refs.head(kNx * problem_.horizon());
        out.local = out.fallback || local_.objective(x0, r, d, local_plan_) <=
                                        local_.objective(x0, r, d, lmpc_plan_);
        local_chosen_ = out.local;
        local_judged_ = true;
      }
      if (out.local) {
        out.u = u_local;
        out.fallback = false;
        ++counters_.local_ticks;
      }
      out.intermediate_ms = elapsedMs(i_start);
      timings_.intermediate.record(out.intermediate_ms);
    }
    // The plan of this tick, which missPlan() reads.
    plan_ = out.near ? Plan::kNear : out.local ? Plan::kLocal : Plan::kIntermediate;
    // Alg. 1 lines 17-19: start the worker if it is idle (and not backing off).
    if (workerIdle(t_s) && x0.allFinite() && refs.allFinite() && d.allFinite()) {
      // The NLP starts from the plan that flew the tick: the nearly valid element's inputs,
      // or the intermediate's (the same cost on the linear model), extended by its last
      // input if Nt < N; after a fallback, from hover.
      missPlan(warm_, out.near);
      const double lead = settings_.table.solve_ahead ? std::max(delivery_s_, 0.0) : 0.0;
      postJob(t_s, x0, refs, d, warm_, out.u.cwiseMax(problem_.uMin()).cwiseMin(problem_.uMax()),
              lead, true);
      out.job_posted = true;
      // Solved ahead, the element may not cover this tick itself: remember it as missed.
      if (lead > 0.0 && settings_.table.backfill_misses) rememberMiss(x0, refs, d, out.near);
    } else if (settings_.table.backfill_misses && x0.allFinite() && refs.allFinite() &&
               d.allFinite()) {
      rememberMiss(x0, refs, d, out.near);
    }
  }
  // The law may leave the bounds slightly (outside its linear region's tolerance): saturate.
  out.u = out.u.cwiseMax(problem_.uMin()).cwiseMin(problem_.uMax());
  if (!out.u.allFinite()) out.u = problem_.uHover();
  if (out.controller_id != 0 && !out.near) plan_ = Plan::kElement;
  if (out.controller_id != 0) local_judged_ = false;  // a run of misses ended
  applied_ = out.u;
  ++tick_;
  out.nlp_running = job_running_.load(std::memory_order_acquire);
  out.table_size = table_.size();
  // Deterministic mode runs the job inline; it is the worker's time, not this tick's.
  out.control_step_ms = elapsedMs(start) - inline_job_ms_;
  inline_job_ms_ = 0.0;
  timings_.control_step.record(out.control_step_ms);
  return out;
}

bool NpeScheduler::loadTable(const std::string& path, std::string* error, std::uint64_t* checksum) {
  return loadTableInto(path, problem_, table_, error, checksum);
}

bool NpeScheduler::saveTable(const std::string& path, std::string* error) const {
  saver_.waitIdle();
  return ::npe::saveTable(path, table_, problem_, error);
}

void NpeScheduler::clearTable() {
  table_.clear([this](ControllerTable::ElementPtr e) { saver_.retire(std::move(e)); });
}

}  // namespace npe
