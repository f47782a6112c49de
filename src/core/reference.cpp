#include "npe_control/core/reference.h"

#include <algorithm>

namespace npe {

void sampleHorizon(const ReferenceSource& source, double t_s, double dt_s,
                   Eigen::Ref<Eigen::VectorXd> refs) {
  refs.setZero();
  const int n = static_cast<int>(refs.size()) / kNx;
  for (int k = 1; k <= n; ++k) {
    const ReferencePoint r = source.sample(t_s + k * dt_s);
    auto rk = refs.segment<kNx>(kNx * (k - 1));
    rk.segment<3>(kPx) = r.position_m;
    rk.segment<3>(kVx) = r.velocity_mps;
    rk(kYaw) = r.yaw_rad;
  }
}

ReferencePoint ReferenceSamples::sample(double t_s) const {
  ReferencePoint r;
  const int n = count;
  if (n <= 0) return r;
  // value = (1 - a) sample[lo] + a sample[hi]; outside the samples the first / last one.
  int lo = 0, hi = 0;
  double a = 0.0;
  if (n > 1 && t_s > time_s[0]) {
    if (t_s >= time_s[n - 1]) {
      lo = hi = n - 1;
    } else {
      // The last segment [lo, lo + 1], lo in [0, n - 2], that starts at or before t.
      lo = static_cast<int>(std::upper_bound(time_s.begin() + 1, time_s.begin() + n - 1, t_s) -
                            (time_s.begin() + 1));
      hi = lo + 1;
      const double span = time_s[hi] - time_s[lo];
      a = span > 1e-12 ? (t_s - time_s[lo]) / span : 1.0;
    }
  }
  r.position_m = (1.0 - a) * position_m[lo] + a * position_m[hi];
  if (n > 1) r.velocity_mps = (1.0 - a) * velocity_mps[lo] + a * velocity_mps[hi];
  r.yaw_rad = wrapAngle((1.0 - a) * yaw_rad[lo] + a * yaw_rad[hi]);
  return r;
}

}  // namespace npe
