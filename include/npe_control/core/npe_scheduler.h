/// @file npe_scheduler.h
/// NPE (Alg. 1 and 2): the 200 Hz step that queries the table and falls back to the
/// intermediate controller, and the worker that solves NLP + local QP to grow the table.
#pragma once

#include "npe_control/core/controller_table.h"
#include "npe_control/core/linear_mpc.h"
#include "npe_control/core/local_intermediate.h"
#include "npe_control/core/local_law.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/nlp.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/table_saver.h"
#include "npe_control/core/timing.h"

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

namespace npe {

/// How the worker runs.
enum class WorkerMode {
  kThreaded,       ///< a long-lived worker thread (the node)
  kDeterministic,  ///< the job runs inside step(); its element is delivered after a delay
};

/// Faults the worker can be made to suffer (tests and fault drills). Each one drives the
/// real failure path of the solvers, not a stand-in.
enum class WorkerFault {
  kNone,
  kNlpFailure,       ///< NLopt stops with forced_stop
  kNlpTimeout,       ///< the NLP's wall-time limit is 1 us
  kNlpNaN,           ///< the NLP's objective returns NaN
  kQpInfeasible,     ///< the local QP has contradicting rows
  kQpMaxIterations,  ///< the local QP may take 1 iteration
  kException,        ///< the job throws
};
const char* toString(WorkerFault fault);

/// Options of the scheduler that are not controller settings.
struct SchedulerOptions {
  WorkerMode mode = WorkerMode::kThreaded;
  double control_dt_s = 0.005;  ///< period of step() [s] (200 Hz), > 0
  /// Deterministic mode: deliver an element this many ticks after its job started; < 0
  /// models the worker faithfully: ceil(job wall time / control_dt_s) ticks (>= 1).
  int deliver_after_ticks = -1;
  /// Deterministic mode: when set, asked as each job is posted for that job's delay [ticks]
  /// instead (a replay delivers each element when the recorded flight's arrived).
  std::function<int()> deliver_after_ticks_for_job;
  /// After a failed job (e.g. infeasible NLP), wait this long before the next one [s].
  double retry_after_s = 0.05;
  /// Test and fault-injection hook, called on the worker at the start of every job (may
  /// sleep or throw). Empty in production.
  std::function<void()> before_job;
  /// Fault drill hook, asked on the worker at the start of every job. Empty: no faults.
  std::function<WorkerFault()> fault_for_job;
};

/// What one step() did. Plain data; no allocation.
struct StepResult {
  Vector4 u = Vector4::Zero();      ///< command, within the input bounds
  std::uint32_t controller_id = 0;  ///< 0 = intermediate controller, else the element's id
  bool job_posted = false;          ///< a worker job was started in this tick
  bool nlp_running = false;         ///< a job is in progress after this tick
  bool element_added = false;       ///< an element arrived at the start of this tick
  bool job_finished = false;        ///< a worker job's result was taken in this tick
  double job_nlp_ms = 0.0;          ///< that job's NLP time [ms] (if job_finished)
  double job_local_qp_ms = 0.0;     ///< its local QP time [ms] (if an element was made)
  double job_add_element_ms = 0.0;  ///< its law + insert time [ms] (if an element was made)
  bool fallback = false;            ///< the intermediate QP failed and its safe fallback was used
  bool local = false;               ///< the local intermediate (LocalIntermediate) flew this miss
  bool near = false;                ///< a nearly valid element flew this miss (QueryResult::near)
  int table_size = 0;
  double query_ms = 0.0;
  double intermediate_ms = 0.0;  ///< 0 if the table served the tick
  double control_step_ms = 0.0;
  KktReport report;  ///< last validity report of the query
};

/// Counters over the scheduler's life (read on the query thread, or after stop()).
struct SchedulerCounters {
  long ticks = 0, table_ticks = 0, intermediate_ticks = 0;
  /// Of intermediate_ticks, those flown by the newest element's local QP (LocalIntermediate;
  /// the others by the linear MPC about hover).
  long local_ticks = 0;
  /// Of table_ticks, the misses flown by a nearly valid element (ValiditySettings::near_eps).
  long near_ticks = 0;
  /// Of table_ticks, those served by a successor link (TableSettings::successor_links).
  long successor_ticks = 0;
  long jobs = 0, nlp_solves = 0, nlp_failures = 0, build_failures = 0;
  /// Jobs whose element is a neighbouring region's law of an earlier element's local QP
  /// (TableSettings::neighbour_regions): no NLP was solved for them (not in nlp_solves).
  /// region_attempts: the jobs that tried one (the others of them solved the NLP).
  long region_elements = 0, region_attempts = 0;
  long elements_added = 0, evictions = 0, worker_exceptions = 0;
  long refinements = 0;  ///< jobs posted to refine a hold served by an inexact law
  long backfills = 0;    ///< jobs posted for a tick missed while the worker was busy
  /// Query effort summed over ticks: elements examined (QueryResult::examined), elements whose
  /// linear test ran (the others passed over by their rejection bound or rejected again by
  /// their retest) and whose nonlinear test ran; and the most nonlinear tests in one tick.
  long examined = 0, linear_checks = 0, nonlinear_checks = 0, max_nonlinear_checks = 0;
  char last_failure[160] = {0};  ///< why the last job made no element (one line)
};

/// Timings of the paper's Table I [ms] (recorded on the query thread).
struct SchedulerTimings {
  TimingStats query, intermediate, nlp, local_qp, add_element, control_step;
};

/// The NPE controller. Threads: step(), table(), loadTable(), saveTable(), clearTable()
/// and the accessors belong to the query thread (one thread). The worker thread is owned
/// by this object and never touches the table. step() never blocks on the worker, never
/// allocates after construction and never throws.
class NpeScheduler {
 public:
  NpeScheduler(const NpeSettings& settings, const SchedulerOptions& options);
  ~NpeScheduler();  ///< stops and joins the worker
  NpeScheduler(const NpeScheduler&) = delete;
  NpeScheduler& operator=(const NpeScheduler&) = delete;

  /// One control tick at time t_s (Alg. 1 lines 5-21): x0 state, refs (12 N) references
  /// r1..rN at t + k dt, d the disturbance estimate (model.h; zero without an observer),
  /// part of theta. Real-time safe.
  StepResult step(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs, double t_s,
                  const Vector6& d = Vector6::Zero());

  /// Stops the worker (a job in progress finishes first). Idempotent.
  void stop();

  /// M_prior: load elements from a table file (false + one-line reason if refused; the
  /// table is then left empty; `checksum`, if given, gets the file's verified trailer). Call
  /// before the first step().
  bool loadTable(const std::string& path, std::string* error, std::uint64_t* checksum = nullptr);
  /// Atomic save of the current table, here and now (waits for a background save first).
  /// Not real-time safe: for shutdown and tools.
  bool saveTable(const std::string& path, std::string* error) const;
  /// Starts a background save of the table to `path` (TableSaver: the query thread copies
  /// pointers and importances, the saver thread writes). False if one is still running or
  /// the path is unusable. Real-time safe.
  bool requestSave(const char* path) { return saver_.startSave(table_, path); }
  /// True once per finished background save, with its outcome. Real-time safe.
  bool takeSaveResult(bool& ok, char* message, std::size_t size) {
    return saver_.takeResult(ok, message, size);
  }
  /// Removes every element; they are freed on the saver thread. Real-time safe.
  void clearTable();
  const TableSaver& saver() const { return saver_; }

  const ControllerTable& table() const { return table_; }
  const SchedulerCounters& counters() const { return counters_; }
  const SchedulerTimings& timings() const { return timings_; }
  const MpcProblem& problem() const { return problem_; }
  bool jobRunning() const { return job_running_.load(std::memory_order_acquire); }
  /// The inputs over the horizon (4N) of the last step()'s command: the serving element's
  /// law, or the intermediate controller's plan, the first input replaced by the one
  /// applied (the law's after its Newton step). False (U untouched) before the first step.
  /// No allocation.
  bool plannedInputs(Eigen::Ref<Eigen::VectorXd> U) const;

 private:
  struct Job {
    Vector12 x0;
    Vector6 d;
    Eigen::VectorXd refs;
    Eigen::VectorXd u_init;            // the NLP's start (4N)
    Vector4 u_hold = Vector4::Zero();  // the command held while the element is made
    double lead_s = 0.0;               // > 0: solve at the state this much later
    // TableSettings::neighbour_regions: the nominal point of the newest element (its NLP
    // solution), whose local QP's region at this job's theta is tried before the NLP.
    bool try_region = false;
    Vector12 parent_x0;
    Vector6 parent_d;
    Eigen::VectorXd parent_refs;  // reduced, 7 N (TableElement::refs)
    Eigen::VectorXd parent_U;     // 4 N
  };
  // The latest tick the table missed while the worker was busy (table.backfill_misses).
  struct Missed {
    bool pending = false;
    Vector12 x0;
    Vector6 d;
    Eigen::VectorXd refs;    // 12 N
    Eigen::VectorXd u_init;  // the intermediate's plan at that tick (4 N)
  };
  struct Result {
    std::unique_ptr<TableElement> element;  // nullptr: the job failed
    bool nlp_solved = false;
    bool from_region = false;  // the element is a neighbouring region's law: no NLP
    bool region_tried = false;
    double nlp_ms = 0.0, local_qp_ms = 0.0, law_ms = 0.0;
    char failure[160] = {0};
    // The new element's local QP for the local intermediate (filled: valid), swapped with
    // the one in use when the result is taken: the two snapshots change hands, none is made
    // or freed on the query thread.
    std::unique_ptr<LocalSnapshot> snapshot;
    bool snapshot_filled = false;
  };

  void workerLoop();
  void runJob();  // worker side: NLP + element from job_, into result_
  void takeResult(StepResult& out, double t_s);
  bool workerIdle(double t_s) const;  // no job running and not backing off
  bool referenceHolds(const Eigen::Ref<const Eigen::VectorXd>& refs) const;
  bool settled(const Vector12& x0) const;  // slow enough for a hold refinement
  void postJob(double t_s, const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
               const Vector6& d, const Eigen::Ref<const Eigen::VectorXd>& u_init,
               const Vector4& u_hold = Vector4::Zero(), double lead_s = 0.0,
               bool try_region = false);  // try_region: a miss (TableSettings::neighbour_regions)
  void solveAhead();
  bool regionElement();  // worker side: job_'s parent region law, if valid at job_'s point
  void rememberMiss(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs,
                    const Vector6& d,
                    bool near);  // near: the tick's start is nearInputs()
  // The plan of a miss tick (4N): the nearly valid element's inputs, or the intermediate's.
  void missPlan(Eigen::Ref<Eigen::VectorXd> U, bool near) const;

  NpeSettings settings_;
  SchedulerOptions options_;
  MpcProblem problem_;
  ControllerTable table_;
  TableSaver saver_;  // background saves; frees what the table drops
  LinearMpc intermediate_;
  LocalIntermediate local_;  // query thread: the intermediate near the newest element
  Eigen::VectorXd local_plan_, lmpc_plan_;  // query thread: the two plans of a miss (4N)
  bool local_judged_ = false;               // the choice between them holds for this run of misses
  bool local_chosen_ = false;               // ... and it is the local intermediate
  // Worker-owned solvers.
  NlpSolver nlp_;
  ElementBuilder builder_;
  ValidityChecker region_checker_;   // the worker's, for regionElement()
  Eigen::VectorXd region_theta_;     // worker: the job's theta about its parent
  std::vector<int> region_active_;   // worker: the active set of the local QP there
  std::vector<int> region_elastic_;  // worker: and its elastic rows (ElasticQp)
  Eigen::VectorXd warm_;             // query thread: the intermediate's planned inputs (4N)

  // Hand-over: the query thread writes job_ then sets job_ready_; the worker writes
  // result_ then sets result_ready_. Each flag has one writer per transition, so neither
  // side ever waits for the other (single-slot mailboxes).
  Job job_;
  Result result_;
  Missed missed_;  // query thread only
  std::atomic<bool> job_ready_{false}, result_ready_{false}, job_running_{false};
  std::atomic<bool> stop_{false};
  std::mutex wake_mutex_;  // only the worker holds it (condition-variable wait)
  std::condition_variable wake_;
  std::thread worker_;

  // Deterministic mode: delivery of the pending result.
  long deliver_at_tick_ = -1;
  double inline_job_ms_ = 0.0;  // deterministic mode: job time inside this step()
  long tick_ = 0;
  enum class Plan {
    kNone,
    kElement,
    kNear,
    kIntermediate,
    kLocal
  } plan_ = Plan::kNone;               // of the last step
  Vector4 applied_ = Vector4::Zero();  // its command
  double retry_at_s_ = -1e300;
  double posted_at_s_ = 0.0;  // when the running job was posted
  double delivery_s_ = -1.0;  // recent post-to-delivery time [s] (< 0: none measured yet)

  SchedulerCounters counters_;
  SchedulerTimings timings_;
};

}  // namespace npe
