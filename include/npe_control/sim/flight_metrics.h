/// @file flight_metrics.h
/// Metrics of a flown trajectory against its reference that need more than a running sum:
/// the steady-state error over the reference's holds. ROS-free; not real-time code (it
/// allocates), meant for npe_eval and the tests.
#pragma once

#include <Eigen/Core>

#include <deque>
#include <vector>

namespace npe {

/// One hold of the reference and the steady-state error flown on it.
struct HoldError {
  double start_s = 0.0;  ///< [s] time of the hold's first sample
  double end_s = 0.0;    ///< [s] time of the hold's last sample
  Eigen::Vector3d ref_position_m = Eigen::Vector3d::Zero();  ///< [m] the held position
  double ref_yaw_rad = 0.0;                                  ///< [rad] the held yaw
  double mean_error_m = 0.0;  ///< [m] mean of |p - r| over the samples of the last window
  double max_error_m = 0.0;   ///< [m] max of |p - r| over the same samples
  int window_samples = 0;     ///< how many samples the window held (>= 1)
};

/// Steady-state error over the reference's holds. A hold is a maximal stretch of
/// consecutive samples during which the reference position and yaw are constant (velocity
/// zero) and which lasts at least min_hold_s (end_s - start_s, the times of its first and
/// last samples). Its steady-state error is the mean |p - r| over the samples of its last
/// window_s seconds (t >= end_s - window_s, both ends included). "Constant": the reference
/// position moves by less than 1e-9 m (Euclidean) and the yaw by less than 1e-9 rad
/// (difference wrapped to [-pi, pi]) from one sample to the next. Durations are compared
/// with a 1e-9 s tolerance, so that times summed from a fixed step still count.
///
/// Optionally the window ends end_margin_s before the hold's end, i.e. it is
/// [end_s - end_margin_s - window_s, end_s - end_margin_s]: a predictive controller sees
/// the next setpoint one horizon (N dt = 0.2 s with the shipped config) before the step and
/// starts moving early, which the default window (margin 0) counts as steady-state error
/// (measured on takeoff_land: 3-4 mm with margin 0, < 0.1 mm with 0.25 s). With a margin, a
/// hold must last at least max(min_hold_s, end_margin_s); if no sample falls inside the
/// window (samples coarser than window_s), the last sample at or before
/// end_s - end_margin_s alone is used.
///
/// Usage: add() every sample in time order, finish() at the end of the flight, then read
/// holds(), maxError(), meanError(). Only closed holds are reported (a stretch closes when
/// the reference moves, at a non-finite sample, or at finish()). Memory: the samples of the
/// current stretch's last window_s + end_margin_s seconds.
class SteadyStateMeter {
 public:
  /// @param min_hold_s shortest stretch counted as a hold [s], >= 0;
  /// @param window_s length of the averaging window at the end of each hold [s], >= 0
  /// (0: one sample);
  /// @param end_margin_s how long before the hold's end the window ends [s], >= 0 (default
  /// 0: the window ends with the hold).
  /// Throws std::invalid_argument if any is negative or not finite.
  explicit SteadyStateMeter(double min_hold_s = 4.0, double window_s = 2.0,
                            double end_margin_s = 0.0);

  /// One sample: the reference position and yaw and the flown (true) position at time t.
  /// Times must increase from sample to sample (std::invalid_argument otherwise). A sample
  /// with a non-finite value closes the current stretch and is otherwise ignored.
  void add(double t_s, const Eigen::Vector3d& ref_position_m, double ref_yaw_rad,
           const Eigen::Vector3d& position_m);
  /// Closes the current stretch (counted if it lasted min_hold_s). Idempotent; samples added
  /// afterwards start a new stretch.
  void finish();

  /// The closed holds in time order.
  const std::vector<HoldError>& holds() const { return holds_; }
  /// [m] max over the holds of mean_error_m; NaN if there is no hold.
  double maxError() const;
  /// [m] mean over the holds of mean_error_m; NaN if there is no hold.
  double meanError() const;

 private:
  struct Sample {
    double t_s;
    double error_m;
  };
  void closeStretch();

  double min_hold_s_;
  double window_s_;
  double end_margin_s_;
  bool open_ = false;  // a stretch is under way
  bool have_last_t_ = false;
  double last_t_s_ = 0.0;
  double start_s_ = 0.0;
  Eigen::Vector3d ref_position_m_ = Eigen::Vector3d::Zero();
  double ref_yaw_rad_ = 0.0;
  // The current stretch's samples with t >= t_last - window - margin, and the newest older one.
  std::deque<Sample> window_;
  std::vector<HoldError> holds_;
};

}  // namespace npe
