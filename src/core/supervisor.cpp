#include "npe_control/core/supervisor.h"

#include "npe_control/core/mpc_problem.h"

#include <algorithm>
#include <stdexcept>
#include <utility>

namespace npe {

ControlMode decideMode(const OdometryInput& odometry, double now_s,
                       const SupervisorSettings& settings, double* age_s) {
  const double age = odometry.have_good ? now_s - odometry.received_s : kNoOdometryAge;
  if (age_s) *age_s = age;
  if (!odometry.have_good) return ControlMode::kNoOdometry;
  if (!odometry.last_was_bad && age <= settings.odometry_timeout_s) return ControlMode::kControl;
  return age <= settings.hover_hold_time_s ? ControlMode::kStaleHover : ControlMode::kStaleZero;
}

Supervisor::Supervisor(std::unique_ptr<Controller> controller, const NpeSettings& settings,
                       const SupervisorSettings& supervision)
    : controller_(std::move(controller)), supervision_(supervision), observer_(settings) {
  if (!controller_) throw std::invalid_argument("Supervisor: no controller");
  if (!(supervision_.odometry_timeout_s > 0.0))
    throw std::invalid_argument("Supervisor: odometry_timeout_s must be > 0");
  if (!(supervision_.hover_hold_time_s >= 0.0))
    throw std::invalid_argument("Supervisor: hover_hold_time_s must be >= 0");
  const MpcProblem problem(settings, settings.model.horizon);
  horizon_ = problem.horizon();
  dt_s_ = problem.model().dt();
  u_hover_ = problem.uHover();
  thrust_max_n_ =
      settings.bounds.thrust_max_weight * problem.model().mass() * problem.model().gravity();
  refs_ = Eigen::VectorXd::Zero(kNx * horizon_);
}

const TickResult& Supervisor::tick(double t_s, double reference_time_s,
                                   const OdometryInput& odometry,
                                   const ReferenceSource* reference) {
  const Vector4 u_previous = result_.u;  // held by the vehicle since the previous tick
  TickResult& r = result_;
  r.mode = decideMode(odometry, t_s, supervision_, &r.odometry_age_s);

  if (hold_.count == 0 && odometry.have_good) {
    hold_.count = 1;
    hold_.time_s[0] = reference_time_s;
    hold_.position_m[0] = odometry.x.segment<3>(kPx);
    hold_.velocity_mps[0].setZero();
    hold_.yaw_rad[0] = odometry.x(kYaw);
  }
  sampleHorizon(reference ? *reference : hold_, reference_time_s, dt_s_, refs_);

  // The estimate needs the state at this tick; in the safe modes the state is old, and a
  // gap longer than observer.max_gap_s re-initialises the observer (estimate kept).
  if (r.mode == ControlMode::kControl) observer_.update(t_s, odometry.x, u_previous);
  r.d = observer_.estimate();
  r.thrust_effectiveness = observer_.thrustEffectiveness();
  const auto send = [&](Vector4 u) {  // the model's thrust -> the thrust to ask for
    u(0) = std::min(u(0) / r.thrust_effectiveness, thrust_max_n_);
    return u;
  };

  r.control = ControlReport();
  ++counters_.ticks;
  if (r.mode != ControlMode::kControl) {
    ++counters_.safe_ticks;
    r.u = r.mode == ControlMode::kStaleHover ? send(u_hover_) : Vector4::Zero();
    return r;
  }
  controller_->step(odometry.x, refs_, t_s, r.d, r.control);
  // The controllers promise finite output; belt and braces.
  r.u = send(r.control.u.allFinite() ? r.control.u : u_hover_);
  const int id = r.control.controller_id;
  if (id == 0) ++counters_.intermediate_ticks;
  if (id > 0) ++counters_.table_ticks;

  // The worker's result is taken only inside a step, so the job record changes only here.
  const ControlReport& c = r.control;
  if (c.job_posted) {
    ++counters_.jobs_posted;
    job_posted_s_ = t_s;
  }
  if (jobs_.running && !c.nlp_running) jobs_.job_ms = (t_s - job_posted_s_) * 1e3;
  jobs_.running = c.nlp_running;
  if (c.job_finished) {
    jobs_.nlp_ms = c.job_nlp_ms;
    jobs_.local_qp_ms = c.job_local_qp_ms;
    jobs_.add_element_ms = c.job_add_element_ms;
  }
  return r;
}

}  // namespace npe
