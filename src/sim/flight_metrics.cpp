#include "npe_control/sim/flight_metrics.h"

#include "npe_control/core/model.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace npe {
namespace {

constexpr double kConstantPositionM = 1e-9;  // reference moves less than this: constant
constexpr double kConstantYawRad = 1e-9;
constexpr double kTimeToleranceS = 1e-9;  // slack on durations and the window's start

void requireNonNegative(const char* name, double value) {
  if (!(std::isfinite(value) && value >= 0.0))
    throw std::invalid_argument(std::string("SteadyStateMeter: ") + name +
                                " must be finite and >= 0, got " + std::to_string(value));
}

}  // namespace

SteadyStateMeter::SteadyStateMeter(double min_hold_s, double window_s, double end_margin_s)
    : min_hold_s_(min_hold_s), window_s_(window_s), end_margin_s_(end_margin_s) {
  requireNonNegative("min_hold_s", min_hold_s);
  requireNonNegative("window_s", window_s);
  requireNonNegative("end_margin_s", end_margin_s);
}

void SteadyStateMeter::add(double t_s, const Eigen::Vector3d& ref_position_m, double ref_yaw_rad,
                           const Eigen::Vector3d& position_m) {
  if (!std::isfinite(t_s) || !ref_position_m.allFinite() || !std::isfinite(ref_yaw_rad) ||
      !position_m.allFinite()) {
    closeStretch();
    return;
  }
  if (have_last_t_ && !(t_s > last_t_s_))
    throw std::invalid_argument("SteadyStateMeter::add: time " + std::to_string(t_s) +
                                " s is not after the previous sample's " +
                                std::to_string(last_t_s_) + " s");
  have_last_t_ = true;
  last_t_s_ = t_s;

  if (open_) {
    const bool constant = (ref_position_m - ref_position_m_).norm() < kConstantPositionM &&
                          std::fabs(wrapAngle(ref_yaw_rad - ref_yaw_rad_)) < kConstantYawRad;
    if (!constant) closeStretch();
  }
  if (!open_) {
    open_ = true;
    start_s_ = t_s;
    window_.clear();
  }
  // Compared with the previous sample (not the stretch's first): "between samples".
  ref_position_m_ = ref_position_m;
  ref_yaw_rad_ = ref_yaw_rad;
  window_.push_back({t_s, (position_m - ref_position_m).norm()});
  // Keep the newest sample older than the window too (the fallback of closeStretch()).
  const double cut = t_s - end_margin_s_ - window_s_ - kTimeToleranceS;
  while (window_.size() >= 2 && window_[1].t_s < cut) window_.pop_front();
}

void SteadyStateMeter::finish() { closeStretch(); }

void SteadyStateMeter::closeStretch() {
  if (!open_) return;
  open_ = false;
  const double end_s = window_.back().t_s;
  if (end_s - start_s_ >= std::max(min_hold_s_, end_margin_s_) - kTimeToleranceS) {
    // The window [end - margin - window, end - margin]; if no sample lies in it, the last
    // sample at or before end - margin (it exists: start <= end - margin).
    const double w_end = end_s - end_margin_s_ + kTimeToleranceS;
    const double w_begin = end_s - end_margin_s_ - window_s_ - kTimeToleranceS;
    double sum = 0.0, max = 0.0;
    int count = 0;
    const Sample* last_before = nullptr;
    for (const Sample& s : window_) {
      if (s.t_s > w_end) break;
      last_before = &s;
      if (s.t_s < w_begin) continue;
      sum += s.error_m;
      max = std::max(max, s.error_m);
      ++count;
    }
    if (count == 0 && last_before) {
      sum = max = last_before->error_m;
      count = 1;
    }
    if (count > 0) {
      HoldError h;
      h.start_s = start_s_;
      h.end_s = end_s;
      h.ref_position_m = ref_position_m_;
      h.ref_yaw_rad = ref_yaw_rad_;
      h.mean_error_m = sum / count;
      h.max_error_m = max;
      h.window_samples = count;
      holds_.push_back(h);
    }
  }
  window_.clear();
}

double SteadyStateMeter::maxError() const {
  if (holds_.empty()) return std::numeric_limits<double>::quiet_NaN();
  double m = holds_.front().mean_error_m;
  for (const HoldError& h : holds_) m = std::max(m, h.mean_error_m);
  return m;
}

double SteadyStateMeter::meanError() const {
  if (holds_.empty()) return std::numeric_limits<double>::quiet_NaN();
  double sum = 0.0;
  for (const HoldError& h : holds_) sum += h.mean_error_m;
  return sum / static_cast<double>(holds_.size());
}

}  // namespace npe
