#include "npe_control/core/supervisor.h"

#include "npe_control/core/mpc_problem.h"

#include <algorithm>
#include <stdexcept>
#include <utility>

namespace npe {

ControlMode decideMode(const OdometryInput& odometry, double now_s,
                       const SupervisorSettings& settings, double* age_s) {
  const double age =
      odometry.have_good ? now_s - odometry.received_s + odometry.delay_s : kNoOdometryAge;
  if (age_s) *age_s = age;
  if (!odometry.have_good) return ControlMode::kNoOdometry;
  if (!odometry.last_was_bad && age <= settings.odometry_timeout_s) return ControlMode::kControl;
  return age <= settings.hover_hold_time_s ? ControlMode::kStaleHover : ControlMode::kStaleZero;
}

Supervisor::Supervisor(std::unique_ptr<Controller> controller, const NpeSettings& settings,
                       const SupervisorSettings& supervision)
    : controller_(std::move(controller)),
      supervision_(supervision),
      observer_(settings),
      model_(settings.vehicle, settings.model.gravity_mps2, settings.model.dt_s, 1,
             settings.model.drag_nspm) {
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

  // The observer runs on the measurements' own times, once per new measurement, with the
  // command that acted since the previous one; in the safe modes the state is old, and a
  // gap longer than observer.max_gap_s re-initialises the observer (estimate kept).
  const double measured_s = odometry.received_s - odometry.delay_s;
  if (r.mode == ControlMode::kControl && measured_s > measured_s_) {
    observer_.update(measured_s, odometry.x, commandAt(measured_s_));
    measured_s_ = measured_s;
  }
  r.d = observer_.estimate();
  r.thrust_effectiveness = observer_.thrustEffectiveness();
  const auto send = [&](Vector4 u) {  // the model's thrust -> the thrust to ask for
    u(0) = std::min(u(0) / r.thrust_effectiveness, thrust_max_n_);
    return u;
  };

  r.control = ControlReport();
  r.predicted_s = 0.0;
  ++counters_.ticks;
  const auto record = [&] {  // the command as sent, for the observer and the prediction
    sent_[sent_head_] = {t_s, r.u};
    sent_head_ = (sent_head_ + 1) % kSentCapacity;
    sent_count_ = std::min(sent_count_ + 1, kSentCapacity);
  };
  if (r.mode != ControlMode::kControl) {
    ++counters_.safe_ticks;
    r.u = r.mode == ControlMode::kStaleHover ? send(u_hover_) : Vector4::Zero();
    record();
    explain(odometry.x);
    return r;
  }
  const bool ahead = supervision_.compensate_odometry_delay && t_s > measured_s;
  if (ahead) {
    x_ = predict(odometry.x, measured_s, t_s, r.d);
    r.predicted_s = t_s - measured_s;
  }
  controller_->step(ahead ? x_ : odometry.x, refs_, t_s, r.d, r.control);
  // The controllers promise finite output; belt and braces.
  r.u = send(r.control.u.allFinite() ? r.control.u : u_hover_);
  record();
  explain(ahead ? x_ : odometry.x);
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

void Supervisor::explain(const Vector12& x) {
  TickResult& r = result_;
  r.explained = r.d;
  const Eigen::Vector3d b3 = rotationFromEuler(x(kRoll), x(kPitch), x(kYaw)).col(2);
  r.explained.head<3>() += ((r.thrust_effectiveness - 1.0) * r.u(0)) * b3;
}

Vector4 Supervisor::commandAt(double t_s) const {
  for (int i = 0; i < sent_count_; ++i) {  // newest first
    const Sent& c = sent_[(sent_head_ + kSentCapacity - 1 - i) % kSentCapacity];
    if (c.t_s <= t_s) return c.u;
  }
  return Vector4::Zero();  // before the first command the motors were off
}

Vector12 Supervisor::predict(const Vector12& x0, double from_s, double to_s,
                             const Vector6& d) const {
  // Zero-order hold of each command from its send time to the next one's, through RK4 steps
  // of at most one tick; the thrust as achieved (sent times the effectiveness).
  constexpr double kMaxStepS = 0.005;
  Vector12 x = x0;
  double t = from_s;
  while (t < to_s) {
    // The segment ends at the next send time after t (or at to_s).
    double end = to_s;
    for (int i = 0; i < sent_count_; ++i) {
      const double ts = sent_[(sent_head_ + kSentCapacity - 1 - i) % kSentCapacity].t_s;
      if (ts <= t) break;
      end = std::min(end, ts);
    }
    end = std::min(end, t + kMaxStepS);
    Vector4 u = commandAt(t);
    u(0) *= observer_.thrustEffectiveness();
    x = model_.rk4(x, u, d, end - t);
    t = end;
  }
  return x.allFinite() ? x : x0;
}

}  // namespace npe
