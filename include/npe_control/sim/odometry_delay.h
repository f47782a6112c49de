/// @file odometry_delay.h
/// A transport delay for simulated odometry (SimSettings::odometry_delay_s): states go in
/// with their measurement time and come out `delay` later, still stamped with it.
#pragma once

#include "npe_control/core/model.h"

#include <cmath>
#include <stdexcept>
#include <vector>

namespace npe {

/// Fixed capacity, chosen at construction for the delay and the period of push(): no
/// allocation afterwards. Not thread-safe.
class OdometryDelayLine {
 public:
  /// @param delay_s [s] >= 0
  /// @param period_s [s] > 0, the spacing of push() calls (the delay holds for any spacing
  ///        not shorter than this)
  /// @throws std::invalid_argument on a negative or non-finite delay or a bad period
  OdometryDelayLine(double delay_s, double period_s) : delay_s_(delay_s) {
    if (!(delay_s >= 0.0) || !std::isfinite(delay_s) || !(period_s > 0.0))
      throw std::invalid_argument("OdometryDelayLine: delay must be >= 0 and period > 0");
    samples_.resize(static_cast<std::size_t>(std::ceil(delay_s / period_s)) + 2);
  }

  /// Adds the state measured at t_s (times increasing).
  void push(double t_s, const Vector12& x) {
    samples_[head_] = {t_s, x};
    head_ = (head_ + 1) % samples_.size();
    if (count_ < samples_.size()) ++count_;
  }

  /// The newest state measured at or before now_s - delay: false if there is none yet.
  bool output(double now_s, double* t_measured_s, Vector12* x) const {
    for (std::size_t i = 0; i < count_; ++i) {  // newest first
      const Sample& s = samples_[(head_ + samples_.size() - 1 - i) % samples_.size()];
      if (s.t_s <= now_s - delay_s_ + 1e-12) {
        *t_measured_s = s.t_s;
        *x = s.x;
        return true;
      }
    }
    return false;
  }

  double delay() const { return delay_s_; }

 private:
  struct Sample {
    double t_s = 0.0;
    Vector12 x = Vector12::Zero();
  };
  double delay_s_;
  std::vector<Sample> samples_;
  std::size_t head_ = 0, count_ = 0;
};

}  // namespace npe
