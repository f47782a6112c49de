#include "npe_control/core/controller.h"

#include "npe_control/core/linear_mpc.h"
#include "npe_control/core/nmpc_controller.h"
#include "npe_control/core/pd_controller.h"
#include "npe_control/core/timing.h"

#include <chrono>
#include <stdexcept>

namespace npe {
namespace {

class NpeControl final : public Controller {
 public:
  NpeControl(const NpeSettings& settings, const SchedulerOptions& options)
      : npe_(settings, options) {
    scheduler_ = &npe_;
  }
  const char* name() const override { return "npe"; }
  void step(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs, double t_s,
            const Vector6& d, ControlReport& out) override {
    const StepResult r = npe_.step(x0, refs, t_s, d);
    out = ControlReport();
    out.u = r.u;
    out.controller_id = static_cast<int>(r.controller_id);
    out.fallback = r.fallback;
    out.query_ms = r.query_ms;
    out.intermediate_ms = r.intermediate_ms;
    out.control_step_ms = r.control_step_ms;
    out.job_posted = r.job_posted;
    out.job_finished = r.job_finished;
    out.element_added = r.element_added;
    out.nlp_running = r.nlp_running;
    out.job_nlp_ms = r.job_nlp_ms;
    out.job_local_qp_ms = r.job_local_qp_ms;
    out.job_add_element_ms = r.job_add_element_ms;
  }
  bool plannedInputs(Eigen::Ref<Eigen::VectorXd> U) const override { return npe_.plannedInputs(U); }

 private:
  NpeScheduler npe_;
};

class LmpcControl final : public Controller {
 public:
  explicit LmpcControl(const NpeSettings& settings) : lmpc_(settings, settings.model.horizon) {}
  const char* name() const override { return "lmpc"; }
  void step(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs, double,
            const Vector6& d, ControlReport& out) override {
    const auto start = std::chrono::steady_clock::now();
    out = ControlReport();
    lmpc_.compute(x0, refs, out.u, d);
    out.fallback = lmpc_.info().fallback;
    out.control_step_ms = elapsedMs(start);
    applied_ = out.u;
    stepped_ = true;
  }
  bool plannedInputs(Eigen::Ref<Eigen::VectorXd> U) const override {
    if (!stepped_) return false;
    lmpc_.plannedInputs(U);
    U.head<kNu>() = applied_;  // with the tilt compensation the plan's thrust has not
    return true;
  }

 private:
  LinearMpc lmpc_;
  Vector4 applied_ = Vector4::Zero();
  bool stepped_ = false;
};

class PdControl final : public Controller {
 public:
  explicit PdControl(const NpeSettings& settings) : pd_(settings) {}
  const char* name() const override { return "pd"; }
  void step(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs, double,
            const Vector6& d, ControlReport& out) override {
    const auto start = std::chrono::steady_clock::now();
    out = ControlReport();
    // The PD tracks r1 = r(t + dt), the first of the samples every controller is given: the
    // node has nothing else (the reference player sends r1..rN, and a message is sampled
    // from its first point on), and the command acts over the step ahead, as the MPCs'
    // first predicted state x1 does. So the PD flies the same reference in npe_eval as in
    // the node.
    pd_.compute(x0, refs.segment<3>(kPx), refs.segment<3>(kVx), refs(kYaw), out.u, d);
    out.control_step_ms = elapsedMs(start);
  }

 private:
  PdController pd_;
};

class NmpcControl final : public Controller {
 public:
  explicit NmpcControl(const NpeSettings& settings) : nmpc_(settings) {}
  const char* name() const override { return "nmpc"; }
  void step(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs, double,
            const Vector6& d, ControlReport& out) override {
    const auto start = std::chrono::steady_clock::now();
    out = ControlReport();
    nmpc_.compute(x0, refs, out.u, d);
    out.nlp_solved = true;
    out.nlp_ms = nmpc_.info().solve_time_ms;
    out.control_step_ms = elapsedMs(start);
    stepped_ = true;
  }
  bool plannedInputs(Eigen::Ref<Eigen::VectorXd> U) const override {
    if (!stepped_) return false;
    nmpc_.plannedInputs(U);
    return true;
  }

 private:
  NmpcController nmpc_;
  bool stepped_ = false;
};

}  // namespace

bool isControllerName(const std::string& name) {
  return name == "npe" || name == "lmpc" || name == "pd" || name == "nmpc";
}

std::unique_ptr<Controller> makeController(const std::string& name, const NpeSettings& settings,
                                           const SchedulerOptions& npe_options) {
  if (name == "npe") return std::make_unique<NpeControl>(settings, npe_options);
  if (name == "lmpc") return std::make_unique<LmpcControl>(settings);
  if (name == "pd") return std::make_unique<PdControl>(settings);
  if (name == "nmpc") return std::make_unique<NmpcControl>(settings);
  throw std::invalid_argument("controller '" + name + "' is not one of npe, lmpc, pd, nmpc");
}

}  // namespace npe
