// DisturbanceObserver against ground truth: states from integrating the model's own
// dynamics (RK4 of 1 ms) with a known external force and torque added, measured at 200 Hz.
// Convergence time and overshoot at hover, while moving and tilting, and after a step;
// refused measurements (non-finite, time not increasing, gap), reset, limits without windup,
// disabled, and no allocation in update().
#include "npe_control/core/disturbance_observer.h"
#include "npe_control/core/model.h"
#include "npe_control/core/pd_controller.h"
#include "npe_control/core/settings.h"

#include <gtest/gtest.h>

#include "../common/test_util.h"

#include <Eigen/Dense>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
#include <new>
#include <stdexcept>
#include <vector>

#include "../common/alloc_counter.h"  // after all system and Eigen headers

namespace npe {
namespace {

using test::shipped;

constexpr double kTick = 0.005;  // [s] the control thread's period
constexpr int kSubsteps = 5;     // truth: RK4 steps of 1 ms per tick
constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

using Vectors6 = std::vector<Vector6, Eigen::aligned_allocator<Vector6>>;
using States = std::vector<Vector12, Eigen::aligned_allocator<Vector12>>;
using DisturbanceAt = std::function<Vector6(double t_s)>;
using ControllerAt = std::function<Vector4(double t_s, const Vector12& x)>;

QuadrotorModel shippedModel() {
  return QuadrotorModel(shipped().vehicle, shipped().model.gravity_mps2, shipped().model.dt_s, 1,
                        shipped().model.drag_nspm);
}

Vector6 wrench(double fx, double fy, double fz, double tx, double ty, double tz) {
  Vector6 d;
  d << fx, fy, fz, tx, ty, tz;
  return d;
}

// The truth: eq. 14 plus the disturbance (force in the world frame, torque in the body frame).
// With thrust effectiveness s the vehicle achieves s F for a commanded thrust F.
class Truth {
 public:
  explicit Truth(const QuadrotorModel& model, double thrust_effectiveness = 1.0)
      : model_(model), inertia_inv_(model.inertia().inverse()), s_(thrust_effectiveness) {}

  Vector12 derivative(const Vector12& x, const Vector4& u, const Vector6& d) const {
    Vector4 achieved = u;
    achieved(0) *= s_;
    Vector12 f = model_.derivative(x, achieved);
    f.segment<3>(kVx) += d.head<3>() / model_.mass();
    f.segment<3>(kWx) += inertia_inv_ * d.tail<3>();
    return f;
  }
  Vector12 rk4(const Vector12& x, const Vector4& u, const Vector6& d, double h) const {
    const Vector12 k1 = derivative(x, u, d);
    const Vector12 k2 = derivative(x + 0.5 * h * k1, u, d);
    const Vector12 k3 = derivative(x + 0.5 * h * k2, u, d);
    const Vector12 k4 = derivative(x + h * k3, u, d);
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  }

 private:
  QuadrotorModel model_;
  Eigen::Matrix3d inertia_inv_;
  double s_;
};

// What a flight recorded at each tick: time, the estimate after the update, true state,
// the thrust effectiveness and the thrust sent.
struct Flight {
  std::vector<double> t;
  Vectors6 estimate;
  States x;
  std::vector<double> effectiveness, thrust;
};

// One flight at 200 Hz: at each tick the observer gets the measured state and the command
// of the previous tick, then the controller's command (its thrust divided by the estimated
// effectiveness, as the Supervisor sends it) is held for the tick while the truth integrates
// with the disturbance of each 1 ms sub-step.
Flight fly(DisturbanceObserver& observer, const Vector12& x0, const ControllerAt& controller,
           const DisturbanceAt& disturbance, double duration_s, double thrust_effectiveness = 1.0) {
  const Truth truth(shippedModel(), thrust_effectiveness);
  Flight f;
  Vector12 x = x0;
  Vector4 u_prev = shippedModel().hoverInput();
  const int ticks = static_cast<int>(std::lround(duration_s / kTick));
  const double h = kTick / kSubsteps;
  for (int k = 0; k <= ticks; ++k) {
    const double t = k * kTick;
    observer.update(t, x, u_prev);
    f.t.push_back(t);
    f.estimate.push_back(observer.estimate());
    f.x.push_back(x);
    Vector4 u = controller(t, x);
    u(0) /= observer.thrustEffectiveness();
    f.effectiveness.push_back(observer.thrustEffectiveness());
    f.thrust.push_back(u(0));
    for (int s = 0; s < kSubsteps; ++s)
      x = truth.rk4(x, u, disturbance((k * kSubsteps + s) * h), h);
    u_prev = u;
  }
  return f;
}

// Settling of entry i after the disturbance stepped from `before` to `after` at t_step:
// the time from the step to the last sample off `after` by more than 2 % of the step, and
// the largest overshoot past `after`, as a share of the step.
struct Settling {
  double time_s = 0.0;
  double overshoot = 0.0;
};

Settling settling(const Flight& f, int i, double t_step, double before, double after,
                  double t_end = std::numeric_limits<double>::infinity()) {
  const double step = after - before;
  Settling s;
  for (std::size_t k = 0; k < f.t.size(); ++k) {
    if (f.t[k] <= t_step || f.t[k] > t_end) continue;
    const double off = f.estimate[k][i] - after;
    if (std::abs(off) > 0.02 * std::abs(step)) s.time_s = f.t[k] - t_step;
    s.overshoot = std::max(s.overshoot, (step > 0 ? off : -off) / std::abs(step));
  }
  return s;
}

const char* kEntry[kNd] = {"fx", "fy", "fz", "tau_x", "tau_y", "tau_z"};

// Every entry settles within 3 s (2 %) and overshoots by at most 5 %; prints the worst
// force and torque settling times.
void expectSettles(const Flight& f, double t_step, const Vector6& before, const Vector6& after,
                   const char* what) {
  double force_s = 0.0, torque_s = 0.0, overshoot = 0.0;
  for (int i = 0; i < kNd; ++i) {
    const Settling s = settling(f, i, t_step, before[i], after[i]);
    EXPECT_LE(s.time_s, 3.0) << what << ": " << kEntry[i];
    EXPECT_LE(s.overshoot, 0.05) << what << ": " << kEntry[i];
    (i < 3 ? force_s : torque_s) = std::max(i < 3 ? force_s : torque_s, s.time_s);
    overshoot = std::max(overshoot, s.overshoot);
  }
  std::printf("[ measured ] %s: 2 %% settling force %.3f s, torque %.3f s, overshoot %.2f %%\n",
              what, force_s, torque_s, 100.0 * overshoot);
}

ControllerAt pdHolding(const Eigen::Vector3d& p_ref, double yaw_ref) {
  auto pd = std::make_shared<PdController>(shipped());
  return [pd, p_ref, yaw_ref](double, const Vector12& x) {
    Vector4 u;
    pd->compute(x, p_ref, Eigen::Vector3d::Zero(), yaw_ref, u);
    return u;
  };
}

// A circle of 1 m at 1 rad/s with the yaw swinging: the vehicle moves, tilts and turns.
ControllerAt pdCircling() {
  auto pd = std::make_shared<PdController>(shipped());
  return [pd](double t, const Vector12& x) {
    const Eigen::Vector3d p(std::cos(t), std::sin(t), 1.5), v(-std::sin(t), std::cos(t), 0.0);
    Vector4 u;
    pd->compute(x, p, v, 0.4 * std::sin(0.5 * t), u);
    return u;
  };
}

Vector12 circleStart() {
  Vector12 x = test::hoverState(Eigen::Vector3d(1.0, 0.0, 1.5), 0.0);
  x[kVy] = 1.0;
  return x;
}

// The force channel alone: with the thrust effectiveness estimated, a force along the
// thrust moves into the effectiveness (tested on its own below).
NpeSettings forceOnly() {
  NpeSettings s = shipped();
  s.observer.thrust_effectiveness_bandwidth_radps = 0.0;
  return s;
}

const Vector6 kD = wrench(0.6, -0.4, 1.0, 0.02, -0.015, 0.01);

TEST(DisturbanceObserver, ConvergesAtHover) {
  DisturbanceObserver obs(forceOnly());
  const Flight f = fly(
      obs, test::hoverState(Eigen::Vector3d(0, 0, 1.5), 0.3),
      pdHolding(Eigen::Vector3d(0, 0, 1.5), 0.3), [](double) { return kD; }, 6.0);
  expectSettles(f, 0.0, Vector6::Zero(), kD, "hover");
  EXPECT_LE((f.estimate.back() - kD).cwiseAbs().maxCoeff(), 1e-4);
  EXPECT_EQ(obs.rejectionsTotal(), 0u);
}

TEST(DisturbanceObserver, ConvergesWhileMovingAndTilting) {
  DisturbanceObserver obs(forceOnly());
  const Flight f = fly(
      obs, circleStart(), pdCircling(), [](double) { return kD; }, 8.0);
  double speed = 0.0, tilt = 0.0, yaw_rate = 0.0;
  for (const Vector12& x : f.x) {
    speed = std::max(speed, x.segment<3>(kVx).norm());
    tilt = std::max(tilt, std::acos(std::cos(x[kRoll]) * std::cos(x[kPitch])));
    yaw_rate = std::max(yaw_rate, std::abs(x[kWz]));
  }
  EXPECT_GT(speed, 0.9);      // it flies the circle
  EXPECT_GT(tilt, 0.1);       // tilted against the centripetal and external forces
  EXPECT_GT(yaw_rate, 0.15);  // and turning
  expectSettles(f, 0.0, Vector6::Zero(), kD, "moving");
  double late = 0.0;
  for (std::size_t k = 0; k < f.t.size(); ++k)
    if (f.t[k] >= 3.0)
      late = std::max(late, ((f.estimate[k] - kD).array() / kD.array()).abs().maxCoeff());
  EXPECT_LE(late, 0.02);
  std::printf("[ measured ] moving: largest relative error after 3 s %.3f %%\n", 100.0 * late);
}

TEST(DisturbanceObserver, StepAtFiveSecondsSettlesWithinThreeSeconds) {
  const Vector6 d1 = wrench(0.3, 0.2, -0.5, 0.01, 0.01, -0.005);
  const Vector6 d2 = wrench(-0.6, 0.4, 1.0, -0.02, 0.015, 0.01);
  const DisturbanceAt d = [&](double t) { return t < 5.0 ? d1 : d2; };
  {
    DisturbanceObserver obs(forceOnly());
    const Flight f = fly(obs, test::hoverState(Eigen::Vector3d(0, 0, 1.5), 0.0),
                         pdHolding(Eigen::Vector3d(0, 0, 1.5), 0.0), d, 9.0);
    expectSettles(f, 5.0, d1, d2, "step at hover");
  }
  {
    DisturbanceObserver obs(forceOnly());
    const Flight f = fly(obs, circleStart(), pdCircling(), d, 9.0);
    expectSettles(f, 5.0, d1, d2, "step while moving");
  }
}

// Level hover commanded with the torque that cancels the disturbance's (so the vehicle does
// not rotate) and hover thrust: the truth is simple and the observer must find d.
ControllerAt cancellingTorque(const DisturbanceAt& d) {
  return [d](double t, const Vector12&) {
    Vector4 u = shippedModel().hoverInput();
    u.tail<3>() = -d(t).tail<3>();
    return u;
  };
}

TEST(DisturbanceObserver, SettlingTimeFollowsTheBandwidth) {
  // Critically damped: a step settles to 2 % in 5.83 / omega ((1 + omega t) exp(-omega t)
  // = 0.02), without overshoot, over the whole range of bandwidths (at 50 rad/s, 4 ticks per
  // time constant, the sampled response is within two ticks of that). Level and not rotating,
  // so that the prediction is exact and only the observer's own dynamics show.
  const DisturbanceAt d = [](double) { return kD; };
  for (double omega : {0.5, 2.5, 10.0, 50.0}) {
    NpeSettings s = forceOnly();
    s.observer.force_bandwidth_radps = omega;
    s.observer.torque_bandwidth_radps = omega;
    DisturbanceObserver obs(s);
    const Flight f = fly(obs, test::hoverState(Eigen::Vector3d(0, 0, 100), 0.0),
                         cancellingTorque(d), d, 10.0 / omega);
    for (int i = 0; i < kNd; ++i) {
      const Settling st = settling(f, i, 0.0, 0.0, kD[i]);
      EXPECT_NEAR(st.time_s, 5.83 / omega, std::max(0.02 / omega, 2 * kTick))
          << kEntry[i] << " omega " << omega;
      EXPECT_LE(st.overshoot, 1e-9) << kEntry[i] << " omega " << omega;
    }
  }
}

TEST(DisturbanceObserver, LimitsHoldAndReleaseWithoutWindup) {
  const ObserverSettings& lim = shipped().observer;
  // Beyond the limits in fx (2x) and tau_x (2.5x), inside elsewhere; removed at 5 s.
  const Vector6 big =
      wrench(2.0 * lim.force_max_n[0], 0.5, -1.0, 2.5 * lim.torque_max_nm[0], 0.01, -0.01);
  // The same, but fx and tau_x at their limits (not clamped): the release to compare with.
  Vector6 at_limit = big;
  at_limit[0] = lim.force_max_n[0];
  at_limit[3] = lim.torque_max_nm[0];
  auto run = [&](const Vector6& d_on) {
    const DisturbanceAt d = [d_on](double t) { return t < 5.0 ? d_on : Vector6::Zero(); };
    DisturbanceObserver obs(forceOnly());
    return fly(obs, test::hoverState(Eigen::Vector3d(0, 0, 10), 0.0), cancellingTorque(d), d, 9.0);
  };
  const Flight f_big = run(big), f_ref = run(at_limit);
  for (std::size_t k = 0; k < f_big.t.size(); ++k) {
    const Vector6& e = f_big.estimate[k];
    EXPECT_LE(e.head<3>().cwiseAbs().maxCoeff() - lim.force_max_n.maxCoeff(), 0.0);
    for (int i = 0; i < 3; ++i) {
      ASSERT_LE(std::abs(e[i]), lim.force_max_n[i]) << k;
      ASSERT_LE(std::abs(e[3 + i]), lim.torque_max_nm[i]) << k;
    }
    if (f_big.t[k] >= 3.0 && f_big.t[k] < 5.0) {
      EXPECT_EQ(e[0], lim.force_max_n[0]);
      EXPECT_EQ(e[3], lim.torque_max_nm[0]);
    }
  }
  // The clamped entries do not delay the others.
  for (int i : {1, 2, 4, 5})
    EXPECT_LE(settling(f_big, i, 0.0, 0.0, big[i], 5.0).time_s, 3.0) << kEntry[i];
  // Release: the estimate leaves the limit at the first update that sees the drop (the
  // sample 5 ms after it), and is back at 0 as fast as one that was never clamped.
  const std::size_t k_release = static_cast<std::size_t>(std::lround(5.0 / kTick)) + 1;
  ASSERT_NEAR(f_big.t[k_release], 5.0 + kTick, 1e-9);
  EXPECT_LT(f_big.estimate[k_release][0], lim.force_max_n[0]);
  EXPECT_LT(f_big.estimate[k_release][3], lim.torque_max_nm[0]);
  for (int i : {0, 3}) {
    const Settling from_big = settling(f_big, i, 5.0, at_limit[i], 0.0);
    const Settling from_ref = settling(f_ref, i, 5.0, at_limit[i], 0.0);
    EXPECT_LE(from_big.time_s, 3.0) << kEntry[i];
    EXPECT_LE(from_big.time_s, from_ref.time_s + 2 * kTick) << kEntry[i];
    EXPECT_LE(from_big.overshoot, 0.05) << kEntry[i];
    std::printf("[ measured ] release of %s from the limit: %.3f s (never clamped: %.3f s)\n",
                kEntry[i], from_big.time_s, from_ref.time_s);
  }
}

// A converged observer at level hover with d acting; returns the last state and time.
struct Converged {
  Vector12 x;
  double t;
  Vector4 u;
};

// The vehicle drifts under d against the model's drag, so its acceleration decays while the
// observer predicts each tick with the derivative at its start (Euler): that leaves about
// c dt |a| / 2 = 0.1 * 0.005 * 0.7 / 2 = 2e-4 N of the force unexplained (the truth is RK4).
constexpr double kConvergedTol = 3e-4;

Converged converge(DisturbanceObserver& obs, const Vector6& d) {
  const DisturbanceAt at = [d](double) { return d; };
  const Flight f =
      fly(obs, test::hoverState(Eigen::Vector3d(0, 0, 5), 0.0), cancellingTorque(at), at, 6.0);
  EXPECT_LE((obs.estimate() - d).cwiseAbs().maxCoeff(), kConvergedTol);
  return {f.x.back(), f.t.back(), cancellingTorque(at)(0.0, f.x.back())};
}

TEST(DisturbanceObserver, NonFiniteInputIsRejectedAndCounted) {
  DisturbanceObserver obs(forceOnly());
  const Converged c = converge(obs, kD);
  const Vector6 before = obs.estimate();
  const Truth truth(shippedModel());
  const Vector12 x1 = truth.rk4(c.x, c.u, kD, kTick);
  struct Bad {
    double t;
    Vector12 x;
    Vector4 u;
  };
  std::vector<Bad> bad;
  for (int j = 0; j < kNx; ++j) {
    Vector12 x = x1;
    x[j] = j % 2 ? kNan : std::numeric_limits<double>::infinity();
    bad.push_back({c.t + kTick, x, c.u});
  }
  for (int j = 0; j < kNu; ++j) {
    Vector4 u = c.u;
    u[j] = -std::numeric_limits<double>::infinity();
    bad.push_back({c.t + kTick, x1, u});
  }
  bad.push_back({kNan, x1, c.u});
  bad.push_back({std::numeric_limits<double>::infinity(), x1, c.u});
  Vector4 huge = c.u;
  huge[0] = 1.7e308;  // finite, but F / m overflows
  bad.push_back({c.t + kTick, x1, huge});
  std::uint64_t n = 0;
  for (const Bad& b : bad) {
    EXPECT_FALSE(obs.update(b.t, b.x, b.u));
    EXPECT_EQ(obs.lastRejection(), ObserverRejection::kNonFinite);
    EXPECT_EQ(obs.rejections(ObserverRejection::kNonFinite), ++n);
    EXPECT_EQ(std::memcmp(obs.estimate().data(), before.data(), sizeof(Vector6)), 0);
  }
  EXPECT_EQ(obs.rejectionsTotal(), n);
  // The history is untouched: the next good measurement is used as if nothing happened.
  EXPECT_TRUE(obs.update(c.t + kTick, x1, c.u));
  EXPECT_EQ(obs.lastRejection(), ObserverRejection::kNone);
  EXPECT_LE((obs.estimate() - kD).cwiseAbs().maxCoeff(), kConvergedTol);
}

TEST(DisturbanceObserver, TimeThatDoesNotIncreaseIsRejected) {
  DisturbanceObserver obs(forceOnly());
  const Converged c = converge(obs, kD);
  const Vector6 before = obs.estimate();
  EXPECT_FALSE(obs.update(c.t, c.x, c.u));  // dt = 0
  EXPECT_EQ(obs.lastRejection(), ObserverRejection::kTimeNotIncreasing);
  EXPECT_FALSE(obs.update(c.t - 1.0, c.x, c.u));  // dt < 0
  EXPECT_EQ(obs.rejections(ObserverRejection::kTimeNotIncreasing), 2u);
  EXPECT_EQ(obs.rejectionsTotal(), 2u);
  EXPECT_EQ(obs.estimate(), before);
  const Vector12 x1 = Truth(shippedModel()).rk4(c.x, c.u, kD, kTick);
  EXPECT_TRUE(obs.update(c.t + kTick, x1, c.u));
  EXPECT_LE((obs.estimate() - kD).cwiseAbs().maxCoeff(), kConvergedTol);
}

TEST(DisturbanceObserver, GapReinitialisesWithoutDisturbingTheEstimate) {
  const ObserverSettings& s = shipped().observer;
  DisturbanceObserver obs(forceOnly());
  const Converged c = converge(obs, kD);
  const Vector6 before = obs.estimate();
  // During the gap something unmodelled happened: velocity and rates jumped.
  Vector12 x = c.x;
  x.segment<3>(kVx) += Eigen::Vector3d(1.0, -1.0, 0.5);
  x.segment<3>(kWx) += Eigen::Vector3d(0.3, -0.2, 0.1);
  double t = c.t + 2.0 * s.max_gap_s;
  EXPECT_FALSE(obs.update(t, x, c.u));
  EXPECT_EQ(obs.lastRejection(), ObserverRejection::kGap);
  EXPECT_EQ(obs.rejections(ObserverRejection::kGap), 1u);
  EXPECT_EQ(obs.estimate(), before);
  // From there the prediction starts at the measurement: the estimate stays put.
  const Truth truth(shippedModel());
  double worst = 0.0;
  for (int k = 0; k < 200; ++k) {
    for (int j = 0; j < kSubsteps; ++j) x = truth.rk4(x, c.u, kD, kTick / kSubsteps);
    t += kTick;
    ASSERT_TRUE(obs.update(t, x, c.u));
    worst = std::max(worst, ((obs.estimate() - kD).array() / kD.array()).abs().maxCoeff());
  }
  EXPECT_LE(worst, 0.01);
  // A gap of exactly max_gap_s is not a gap.
  EXPECT_TRUE(obs.update(t + s.max_gap_s, x, c.u));
}

TEST(DisturbanceObserver, FirstUpdateOnlyInitialisesAndResetForgets) {
  DisturbanceObserver obs(forceOnly());
  EXPECT_FALSE(obs.initialized());
  Vector12 x = test::hoverState(Eigen::Vector3d(0, 0, 1), 0.0);
  x.segment<3>(kVx) = Eigen::Vector3d(3.0, -2.0, 1.0);  // a large velocity: no jump in d
  EXPECT_TRUE(obs.update(100.0, x, Vector4::Zero()));
  EXPECT_TRUE(obs.initialized());
  EXPECT_EQ(obs.lastRejection(), ObserverRejection::kNone);
  EXPECT_EQ(obs.estimate(), Vector6::Zero());
  // The next one estimates: without thrust the model predicts a fall, yet the velocity did
  // not change, so something held the vehicle up.
  EXPECT_TRUE(obs.update(100.005, x, Vector4::Zero()));
  EXPECT_GT(obs.estimate()[2], 0.0);

  obs.reset();
  EXPECT_EQ(obs.estimate(), Vector6::Zero());
  converge(obs, kD);
  EXPECT_NE(obs.estimate(), Vector6::Zero());
  obs.reset();
  EXPECT_FALSE(obs.initialized());
  EXPECT_EQ(obs.estimate(), Vector6::Zero());
  // After reset the time may start again anywhere, also earlier.
  EXPECT_TRUE(obs.update(-5.0, x, Vector4::Zero()));
  EXPECT_EQ(obs.estimate(), Vector6::Zero());
  EXPECT_EQ(obs.rejectionsTotal(), 0u);
}

TEST(DisturbanceObserver, DisabledEstimateStaysZero) {
  NpeSettings s = shipped();
  s.observer.enabled = false;
  DisturbanceObserver obs(s);
  EXPECT_FALSE(obs.enabled());
  const Flight f = fly(
      obs, test::hoverState(Eigen::Vector3d(0, 0, 1.5), 0.0),
      pdHolding(Eigen::Vector3d(0, 0, 1.5), 0.0), [](double) { return kD; }, 2.0);
  for (const Vector6& e : f.estimate) ASSERT_EQ(e, Vector6::Zero());
  EXPECT_FALSE(obs.update(10.0, f.x.back(), Vector4::Zero()));
  EXPECT_EQ(obs.lastRejection(), ObserverRejection::kDisabled);
  EXPECT_EQ(obs.rejectionsTotal(), 0u);
  EXPECT_FALSE(obs.initialized());
}

// First time after which s_hat stays within `tol` (relative) of `s`; infinity if never.
double settledAfter(const Flight& f, double s, double tol) {
  double last_off = -1.0;
  for (std::size_t k = 0; k < f.t.size(); ++k)
    if (std::abs(f.effectiveness[k] - s) > tol * s) last_off = f.t[k];
  return last_off < f.t.back() ? last_off + kTick : std::numeric_limits<double>::infinity();
}

// A vehicle 30 % heavier than the model (it achieves 1 / 1.3 of the thrust its model
// predicts) circling in a wind across it: the effectiveness converges to 1 / 1.3 without
// overshoot, and the force estimate to the wind's force (its part along the thrust does
// not stay in the effectiveness).
TEST(DisturbanceObserver, ThrustEffectivenessOfAHeavyVehicle) {
  const double s_true = 1.0 / 1.3;
  const Vector6 d = wrench(0.6, -0.4, 0.0, 0.02, -0.015, 0.01);
  DisturbanceObserver obs(shipped());
  const Flight f = fly(
      obs, circleStart(), pdCircling(), [&](double) { return d; }, 20.0, s_true);
  const double t2 = settledAfter(f, s_true, 0.02), t05 = settledAfter(f, s_true, 0.005);
  double below = 0.0;  // overshoot: s_hat falls from 1 towards s_true
  for (double e : f.effectiveness) below = std::max(below, (s_true - e) / (1.0 - s_true));
  std::printf(
      "[ measured ] heavy vehicle: s_hat within 2 %% after %.2f s, 0.5 %% after %.2f s, "
      "overshoot %.2f %%, end %.5f (true %.5f), force error %.4f N\n",
      t2, t05, 100.0 * below, f.effectiveness.back(), s_true,
      (f.estimate.back().head<3>() - d.head<3>()).norm());
  EXPECT_LE(t2, 10.0);
  EXPECT_LE(t05, 15.0);
  EXPECT_LE(below, 0.05);
  EXPECT_NEAR(f.effectiveness.back(), s_true, 1e-3);
  EXPECT_LE((f.estimate.back().head<3>() - d.head<3>()).norm(), 0.01);
  EXPECT_LE((f.estimate.back().tail<3>() - d.tail<3>()).norm(), 1e-3);
}

// At hover a vertical force and an effectiveness explain the same measurement:
// their sum, the force the observer explains beyond the model, (s_hat - 1) F + f_z,
// follows a vertical force step within the force channel's settling time, and then the
// estimate moves into s_hat without the explained force leaving the step's value.
TEST(DisturbanceObserver, AVerticalForceIsExplainedAtOnceThenMovesIntoTheEffectiveness) {
  const double fz = 1.0;
  DisturbanceObserver obs(shipped());
  const Flight f = fly(
      obs, test::hoverState(Eigen::Vector3d(0, 0, 1.5), 0.0),
      pdHolding(Eigen::Vector3d(0, 0, 1.5), 0.0),
      [&](double) { return wrench(0.0, 0.0, fz, 0.0, 0.0, 0.0); }, 20.0);
  double settled = 0.0, overshoot = 0.0;
  for (std::size_t k = 1; k < f.t.size(); ++k) {
    // The thrust that acted before this update (what the update explained).
    const double explained = (f.effectiveness[k] - 1.0) * f.thrust[k - 1] + f.estimate[k][2];
    if (std::abs(explained - fz) > 0.02 * fz) settled = f.t[k];
    overshoot = std::max(overshoot, (explained - fz) / fz);
  }
  std::printf(
      "[ measured ] vertical force: explained to 2 %% after %.3f s, overshoot %.2f %%, "
      "after 20 s s_hat %.4f, f_z %.4f N\n",
      settled, 100.0 * overshoot, f.effectiveness.back(), f.estimate.back()[2]);
  EXPECT_LE(settled, 3.0);
  EXPECT_LE(overshoot, 0.05);
  EXPECT_GT(f.effectiveness.back(), 1.0 + 0.9 * fz / shippedModel().hoverInput()(0));
  EXPECT_LE(std::abs(f.estimate.back()[2]), 0.1 * fz);
}

// The effectiveness stays in its range (the rest stays in the force, itself clamped), is 1
// with a bandwidth of 0, and reset() brings it back to 1.
TEST(DisturbanceObserver, EffectivenessStaysInItsRangeOffAndReset) {
  const auto level = [](double, const Vector12&) { return shippedModel().hoverInput(); };
  const DisturbanceAt none = [](double) { return Vector6::Zero(); };
  const Vector12 x0 = test::hoverState(Eigen::Vector3d(0, 0, 100), 0.0);
  NpeSettings s = shipped();
  s.observer.thrust_effectiveness_range << 0.8, 1.2;
  {
    DisturbanceObserver obs(s);
    const Flight f = fly(obs, x0, level, none, 30.0, 0.6);
    for (double e : f.effectiveness) ASSERT_GE(e, 0.8);
    EXPECT_EQ(f.effectiveness.back(), 0.8);
    obs.reset();
    EXPECT_EQ(obs.thrustEffectiveness(), 1.0);
  }
  {
    DisturbanceObserver obs(s);
    const Flight f = fly(obs, x0, level, none, 30.0, 1.5);
    for (double e : f.effectiveness) ASSERT_LE(e, 1.2);
    EXPECT_EQ(f.effectiveness.back(), 1.2);
  }
  {
    s.observer.thrust_effectiveness_bandwidth_radps = 0.0;
    DisturbanceObserver obs(s);
    const Flight f = fly(obs, x0, level, none, 5.0, 0.9);
    for (double e : f.effectiveness) ASSERT_EQ(e, 1.0);
  }
}

TEST(DisturbanceObserver, SettingsFromNpeSettingsAndBadSettingsThrow) {
  const DisturbanceObserver obs(shipped());
  EXPECT_EQ(obs.settings().force_bandwidth_radps, shipped().observer.force_bandwidth_radps);
  EXPECT_EQ(obs.settings().torque_max_nm, shipped().observer.torque_max_nm);
  const QuadrotorModel model = shippedModel();
  auto bad = [&](auto change) {
    ObserverSettings s;
    change(s);
    EXPECT_THROW(DisturbanceObserver(s, model), std::invalid_argument);
  };
  bad([](ObserverSettings& s) { s.force_bandwidth_radps = 0.0; });
  bad([](ObserverSettings& s) { s.torque_bandwidth_radps = 50.1; });
  bad([](ObserverSettings& s) { s.force_bandwidth_radps = kNan; });
  bad([](ObserverSettings& s) { s.force_max_n[2] = 0.0; });
  bad([](ObserverSettings& s) { s.torque_max_nm[1] = -0.1; });
  bad([](ObserverSettings& s) { s.max_gap_s = 0.0; });
  bad([](ObserverSettings& s) { s.max_gap_s = 1.5; });
  bad([](ObserverSettings& s) { s.thrust_effectiveness_bandwidth_radps = -0.1; });
  bad([](ObserverSettings& s) { s.thrust_effectiveness_bandwidth_radps = 5.1; });
  bad([](ObserverSettings& s) { s.thrust_effectiveness_range[0] = 0.0; });
  bad([](ObserverSettings& s) { s.thrust_effectiveness_range[0] = 1.1; });
  bad([](ObserverSettings& s) { s.thrust_effectiveness_range[1] = 0.9; });
  bad([](ObserverSettings& s) { s.thrust_effectiveness_range[1] = 2.1; });
  bad([](ObserverSettings& s) { s.thrust_effectiveness_range[1] = kNan; });
  EXPECT_NO_THROW(DisturbanceObserver(ObserverSettings(), model));
}

TEST(DisturbanceObserver, UpdateDoesNotAllocate) {
  DisturbanceObserver obs(shipped());  // with the effectiveness
  // A flight recorded beforehand (the recording allocates), replayed with counting on, with
  // hover input instead of the flown one (so the clamps act too), and every refusal path.
  DisturbanceObserver recorder(forceOnly());
  const Flight f = fly(
      recorder, circleStart(), pdCircling(), [](double) { return kD; }, 2.0);
  const Vector4 u = shippedModel().hoverInput();
  Vector12 nan_x = f.x[0];
  nan_x[kRoll] = kNan;
  Vector6 sum = Vector6::Zero();
  g_allocations = 0;
  g_count_allocations = true;
  for (std::size_t k = 0; k < f.x.size(); ++k) {
    obs.update(f.t[k], f.x[k], u);
    sum += obs.estimate();
  }
  obs.update(f.t.back() + kTick, nan_x, u);     // non-finite
  obs.update(f.t.back(), f.x.back(), u);        // time not increasing
  obs.update(f.t.back() + 1.0, f.x.back(), u);  // gap
  obs.reset();
  obs.update(0.0, f.x[0], u);
  g_count_allocations = false;
  EXPECT_EQ(g_allocations.load(), 0);
  EXPECT_TRUE(sum.allFinite());
  EXPECT_EQ(obs.rejectionsTotal(), 3u);
}

}  // namespace
}  // namespace npe
