/// @file timing.h
/// Steady-clock timing of components (the rows of the paper's Table I).
#pragma once

#include <chrono>
#include <string>
#include <vector>

namespace npe {

/// Summary of one component's timings [ms].
struct TimingSummary {
  long count = 0;
  double mean = 0.0, std = 0.0, p50 = 0.0, p99 = 0.0, max = 0.0;
};

/// Accumulates samples [ms]. record() never allocates: samples beyond the capacity given
/// at construction still update count, mean, std and max (Welford), but not the
/// percentiles, which then come from the first `capacity` samples.
class TimingStats {
 public:
  explicit TimingStats(std::size_t capacity = 1 << 18);
  void record(double ms);
  TimingSummary summary() const;  ///< allocates (sorts a copy); not for the 200 Hz path
  long count() const { return count_; }
  void clear();

 private:
  std::vector<double> samples_;
  long count_ = 0;
  double mean_ = 0.0, m2_ = 0.0, max_ = 0.0;
};

/// Milliseconds since `start` on the steady clock.
inline double elapsedMs(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
      .count();
}

}  // namespace npe
