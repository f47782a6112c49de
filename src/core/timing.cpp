#include "npe_control/core/timing.h"

#include <algorithm>
#include <cmath>

namespace npe {

TimingStats::TimingStats(std::size_t capacity) { samples_.reserve(capacity); }

void TimingStats::record(double ms) {
  ++count_;
  const double d = ms - mean_;
  mean_ += d / static_cast<double>(count_);
  m2_ += d * (ms - mean_);
  max_ = count_ == 1 ? ms : std::max(max_, ms);
  if (samples_.size() < samples_.capacity()) samples_.push_back(ms);
}

void TimingStats::clear() {
  samples_.clear();
  count_ = 0;
  mean_ = m2_ = max_ = 0.0;
}

TimingSummary TimingStats::summary() const {
  TimingSummary s;
  s.count = count_;
  if (count_ == 0) return s;
  s.mean = mean_;
  s.std = count_ > 1 ? std::sqrt(m2_ / static_cast<double>(count_ - 1)) : 0.0;
  s.max = max_;
  std::vector<double> sorted = samples_;
  std::sort(sorted.begin(), sorted.end());
  auto pct = [&](double p) {
    const double pos = p * static_cast<double>(sorted.size() - 1);
    const std::size_t lo = static_cast<std::size_t>(std::floor(pos));
    const std::size_t hi = std::min(lo + 1, sorted.size() - 1);
    return sorted[lo] + (pos - static_cast<double>(lo)) * (sorted[hi] - sorted[lo]);
  };
  s.p50 = pct(0.5);
  s.p99 = pct(0.99);
  return s;
}

}  // namespace npe
