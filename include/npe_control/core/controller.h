/// @file controller.h
/// One interface for the four controllers: NPE (Alg. 1) and the baselines of the paper's
/// Sect. IV (linear MPC, cascaded PD, ideal NMPC). Each computes the command from the
/// state, the reference samples r1..rN and the time under a disturbance estimate, and
/// reports what it did. One factory makes them from the settings and the controller's
/// name; the Supervisor (supervisor.h), which owns the disturbance observer in front of
/// every controller, calls them in the node and in npe_eval alike.
#pragma once

#include "npe_control/core/model.h"
#include "npe_control/core/npe_scheduler.h"
#include "npe_control/core/settings.h"

#include <Eigen/Core>

#include <memory>
#include <string>

namespace npe {

/// controller_id of a tick that no NPE controller served (a baseline, or a safe command).
constexpr int kBaselineId = -1;

/// What one Controller::step() did. Plain data: no allocation.
struct ControlReport {
  Vector4 u = Vector4::Zero();  ///< command [F tau_x tau_y tau_z] [N, N m], within bounds
  /// NPE: the serving element's id (>= 1), 0 the intermediate controller; kBaselineId
  /// for the others.
  int controller_id = kBaselineId;
  bool fallback = false;         ///< npe, lmpc: the (intermediate) QP failed; its fallback was used
  double query_ms = 0.0;         ///< npe: the table query [ms]; 0 otherwise
  double intermediate_ms = 0.0;  ///< npe: the intermediate controller [ms]; 0 if not run
  /// The controller's whole step [ms] (npe: without a job run inline in deterministic
  /// mode, which is the worker's time).
  double control_step_ms = 0.0;
  bool nlp_solved = false;  ///< nmpc: the step solved the NLP (eq. 1) itself
  double nlp_ms = 0.0;      ///< [ms] that solve's time
  // NPE's worker (false / 0 for the baselines).
  bool job_posted = false;          ///< a worker job was started in this step
  bool job_finished = false;        ///< a worker job's result was taken in this step
  bool element_added = false;       ///< that result was a new element
  bool nlp_running = false;         ///< a job is in progress after this step
  double job_nlp_ms = 0.0;          ///< the finished job's NLP time [ms]
  double job_local_qp_ms = 0.0;     ///< its local QP time [ms] (if an element was made)
  double job_add_element_ms = 0.0;  ///< its law + insert time [ms] (if an element was made)
};

/// A controller of the 200 Hz loop. Thread rules: construct on any thread; step() and the
/// accessors on one thread (the control thread). step() of npe, lmpc and pd is real-time
/// safe (no allocation, lock or exception after construction); nmpc's allocates inside
/// NLopt and takes milliseconds (a quality reference, not a 200 Hz controller).
class Controller {
 public:
  virtual ~Controller() = default;
  Controller(const Controller&) = delete;
  Controller& operator=(const Controller&) = delete;

  /// "npe", "lmpc", "pd" or "nmpc".
  virtual const char* name() const = 0;

  /// One control tick at time t_s [s] (a monotonic clock; NPE's table ages and worker
  /// back-off use it).
  /// @param x0 measured state [p v xi w] (world, ZYX Euler angles, body rates)
  /// @param refs the references r1..rN at t + k dt (12 N entries, sampleHorizon())
  /// @param d disturbance estimate [world force [N]; body torque [N m]] (model.h)
  /// @param out [out] every field written
  virtual void step(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs, double t_s,
                    const Vector6& d, ControlReport& out) = 0;

  /// The inputs over the horizon (4N entries in U) of the command the last step() applied,
  /// as its controller planned them, the first being the applied one: NPE the serving
  /// element's law or the intermediate MPC's plan, lmpc and nmpc their solutions. False (U
  /// untouched) for pd, which plans nothing, and before the first step. No allocation.
  virtual bool plannedInputs(Eigen::Ref<Eigen::VectorXd> U) const { return false; }

  /// NPE's scheduler (table, counters, timings, worker), nullptr for the baselines.
  NpeScheduler* scheduler() { return scheduler_; }
  const NpeScheduler* scheduler() const { return scheduler_; }

 protected:
  Controller() = default;
  NpeScheduler* scheduler_ = nullptr;  // set by the NPE controller only
};

/// True for the names makeController() knows: npe, lmpc, pd, nmpc.
bool isControllerName(const std::string& name);

/// The controller `name` on `settings`:
/// - npe: NpeScheduler with `npe_options` (worker mode, control period, delivery delay);
/// - lmpc: LinearMpc with the NLP's horizon N (settings.model.horizon);
/// - pd: PdController, tracking r1 (see controller.cpp);
/// - nmpc: NmpcController.
/// @throws std::invalid_argument if !isControllerName(name), and what the controller's
///         constructor throws on bad settings. Setup time only.
std::unique_ptr<Controller> makeController(const std::string& name, const NpeSettings& settings,
                                           const SchedulerOptions& npe_options);

}  // namespace npe
