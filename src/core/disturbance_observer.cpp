#include "npe_control/core/disturbance_observer.h"

#include "npe_control/core/finite.h"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace npe {
namespace {

void require(bool ok, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("DisturbanceObserver: ") + what);
}

// Gains of one channel for a step of dt (see the header): both poles at exp(-omega dt).
struct Gains {
  double l1;  // share of the innovation added to the velocity (rate) estimate
  double k;   // [1/s] innovation -> disturbance per unit mass (inertia)
};

Gains gainsFor(double omega, double dt) {
  const double p = std::exp(-omega * dt);
  return {1.0 - p * p, (1.0 - p) * (1.0 - p) / dt};
}

}  // namespace

DisturbanceObserver::DisturbanceObserver(const ObserverSettings& settings,
                                         const QuadrotorModel& model)
    : settings_(settings), model_(model) {
  const ObserverSettings& s = settings_;
  require(s.force_bandwidth_radps > 0.0 && s.force_bandwidth_radps <= 50.0,
          "force_bandwidth_radps must be in (0, 50]");
  require(s.torque_bandwidth_radps > 0.0 && s.torque_bandwidth_radps <= 50.0,
          "torque_bandwidth_radps must be in (0, 50]");
  require((s.force_max_n.array() > 0.0).all(), "force_max_n must be > 0");
  require((s.torque_max_nm.array() > 0.0).all(), "torque_max_nm must be > 0");
  require(s.max_gap_s > 0.0 && s.max_gap_s <= 1.0, "max_gap_s must be in (0, 1]");
  require(s.thrust_effectiveness_bandwidth_radps >= 0.0 &&
              s.thrust_effectiveness_bandwidth_radps <= 5.0,
          "thrust_effectiveness_bandwidth_radps must be in [0, 5]");
  require(s.thrust_effectiveness_range[0] > 0.0 && s.thrust_effectiveness_range[0] <= 1.0 &&
              s.thrust_effectiveness_range[1] >= 1.0 && s.thrust_effectiveness_range[1] <= 2.0,
          "thrust_effectiveness_range must satisfy 0 < min <= 1 <= max <= 2");
  inertia_inv_ = model_.inertia().inverse();
  require(inertia_inv_.allFinite(), "singular inertia");
}

DisturbanceObserver::DisturbanceObserver(const NpeSettings& settings)
    : DisturbanceObserver(
          settings.observer,
          QuadrotorModel(settings.vehicle, settings.model.gravity_mps2, settings.model.dt_s,
                         settings.model.rk4_substeps, settings.model.drag_nspm)) {}

bool DisturbanceObserver::reject(ObserverRejection reason) noexcept {
  last_rejection_ = reason;
  ++rejected_[static_cast<std::size_t>(reason)];  // called for the counted reasons only
  return false;
}

void DisturbanceObserver::restartFrom(double t_s, const Vector12& x) noexcept {
  v_hat_ = x.segment<3>(kVx);
  w_hat_ = x.segment<3>(kWx);
  x_prev_ = x;
  t_prev_ = t_s;
}

bool DisturbanceObserver::update(double t_s, const Vector12& x, const Vector4& u) noexcept {
  if (!settings_.enabled) {
    last_rejection_ = ObserverRejection::kDisabled;
    return false;
  }
  if (!std::isfinite(t_s) || !allFiniteFast(x) || !allFiniteFast(u))
    return reject(ObserverRejection::kNonFinite);
  const Eigen::Vector3d v = x.segment<3>(kVx), w = x.segment<3>(kWx);
  if (!initialized_) {
    restartFrom(t_s, x);
    initialized_ = true;
    last_rejection_ = ObserverRejection::kNone;
    return true;
  }
  const double dt = t_s - t_prev_;
  if (!(dt > 0.0)) return reject(ObserverRejection::kTimeNotIncreasing);
  if (dt > settings_.max_gap_s) {
    // The command and state between the two measurements are unknown: start the
    // prediction again from here, keeping what was learnt about the disturbance.
    restartFrom(t_s, x);
    return reject(ObserverRejection::kGap);
  }

  Vector4 u_eff = u;
  u_eff(0) *= thrust_eff_;
  const Vector12 f = model_.derivative(x_prev_, u_eff);
  const double m = model_.mass();
  const Gains gf = gainsFor(settings_.force_bandwidth_radps, dt);
  const Gains gt = gainsFor(settings_.torque_bandwidth_radps, dt);

  const Eigen::Vector3d v_pred = v_hat_ + dt * (f.segment<3>(kVx) + force_ / m);
  const Eigen::Vector3d e_v = v - v_pred;
  Eigen::Vector3d v_new = v_pred + gf.l1 * e_v;
  Eigen::Vector3d f_new = force_ + (m * gf.k) * e_v;

  const Eigen::Vector3d w_pred = w_hat_ + dt * (f.segment<3>(kWx) + inertia_inv_ * torque_);
  const Eigen::Vector3d e_w = w - w_pred;
  Eigen::Vector3d w_new = w_pred + gt.l1 * e_w;
  Eigen::Vector3d tau_new = torque_ + gt.k * (model_.inertia() * e_w);

  // Huge but finite inputs can still overflow; then nothing is committed.
  if (!allFiniteFast(v_new) || !allFiniteFast(f_new) || !allFiniteFast(w_new) ||
      !allFiniteFast(tau_new))
    return reject(ObserverRejection::kNonFinite);

  // The vertical force estimate moves into the effectiveness (header).
  double s_new = thrust_eff_;
  const double omega_s = settings_.thrust_effectiveness_bandwidth_radps;
  const Eigen::Vector3d b3 =
      rotationFromEuler(x_prev_(kRoll), x_prev_(kPitch), x_prev_(kYaw)).col(2);
  if (omega_s > 0.0 && u(0) >= 0.25 * m * model_.gravity() && b3.z() >= 0.5) {
    const double share = 1.0 - std::exp(-omega_s * dt);
    const Eigen::Vector2d& range = settings_.thrust_effectiveness_range;
    s_new = std::clamp(thrust_eff_ + share * f_new.z() / (u(0) * b3.z()), range[0], range[1]);
    f_new -= ((s_new - thrust_eff_) * u(0)) * b3;
  }

  for (int i = 0; i < 3; ++i) {
    const double fmax = settings_.force_max_n[i];
    if (std::abs(f_new[i]) > fmax) {
      f_new[i] = std::clamp(f_new[i], -fmax, fmax);
      v_new[i] = v[i];  // anti-windup: the unexplained part is not kept in v_hat either
    }
    const double tmax = settings_.torque_max_nm[i];
    if (std::abs(tau_new[i]) > tmax) {
      tau_new[i] = std::clamp(tau_new[i], -tmax, tmax);
      w_new[i] = w[i];
    }
  }

  force_ = f_new;
  torque_ = tau_new;
  thrust_eff_ = s_new;
  v_hat_ = v_new;
  w_hat_ = w_new;
  x_prev_ = x;
  t_prev_ = t_s;
  last_rejection_ = ObserverRejection::kNone;
  return true;
}

void DisturbanceObserver::reset() noexcept {
  thrust_eff_ = 1.0;
  force_.setZero();
  torque_.setZero();
  v_hat_.setZero();
  w_hat_.setZero();
  x_prev_.setZero();
  t_prev_ = 0.0;
  initialized_ = false;
  last_rejection_ = ObserverRejection::kNone;
}

Vector6 DisturbanceObserver::estimate() const noexcept {
  Vector6 d;
  d << force_, torque_;
  return d;
}

std::uint64_t DisturbanceObserver::rejections(ObserverRejection reason) const noexcept {
  const auto i = static_cast<std::size_t>(reason);
  return i < rejected_.size() ? rejected_[i] : 0;
}

std::uint64_t DisturbanceObserver::rejectionsTotal() const noexcept {
  std::uint64_t total = 0;
  for (std::uint64_t n : rejected_) total += n;
  return total;
}

}  // namespace npe
