// Tests of the Simbody plant and the scenario files.
#include "npe_control/core/disturbance_observer.h"
#include "npe_control/core/model.h"
#include "npe_control/core/vehicle.h"
#include "npe_control/core/yaml_util.h"
#include "npe_control/sim/odometry_delay.h"
#include "npe_control/sim/quadrotor_plant.h"
#include "npe_control/sim/scenario.h"

#include <sys/stat.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include "../common/numdiff.h"
#include "../common/test_util.h"

#include <Eigen/LU>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>
#include <string>
#include <utility>
#include <vector>

namespace npe {
namespace {

using State = QuadrotorPlant::State;

const std::string kSourceDir = NPE_SOURCE_DIR;

VehicleParams vehicle() { return loadVehicleFromUrdf(kSourceDir + "/config/quadrotor.urdf"); }

SimSettings ideal(double motor_tau = 0.0) {
  SimSettings s;
  s.motor_time_constant_s = motor_tau;
  return s;
}

State hoverAt(double z) {
  State x = State::Zero();
  x[2] = z;
  return x;
}

// ---------------------------------------------------------------------------------------
// Plant
// ---------------------------------------------------------------------------------------

class HoverTest : public ::testing::TestWithParam<double> {};

TEST_P(HoverTest, HoverThrustHoldsAltitude) {
  const VehicleParams v = vehicle();
  QuadrotorPlant plant(v, ideal(GetParam()), 1);
  const double hover = v.mass_kg * 9.81;
  plant.resetState(hoverAt(2.0), Eigen::Vector4d::Constant(hover / 4.0));
  for (int i = 0; i < 2000; ++i) plant.step(Eigen::Vector4d(hover, 0, 0, 0), 0.005);  // 10 s
  const State x = plant.state();
  EXPECT_NEAR(plant.time(), 10.0, 1e-12);
  EXPECT_NEAR(x[2], 2.0, 1e-6);
  EXPECT_LT(x.head<2>().norm(), 1e-9);
  EXPECT_LT(x.segment<3>(3).norm(), 1e-6);
  EXPECT_LT(x.tail<6>().norm(), 1e-9);
  EXPECT_FALSE(plant.failed());
  EXPECT_NEAR(plant.appliedWrench()[0], hover, 1e-9);
}

INSTANTIATE_TEST_SUITE_P(MotorLagOffAndOn, HoverTest, ::testing::Values(0.0, 0.02));

TEST(Plant, FreeFallMatchesGravity) {
  QuadrotorPlant plant(vehicle(), ideal(0.02), 1);
  plant.resetState(hoverAt(10.0));
  for (int i = 0; i < 200; ++i) plant.step(Eigen::Vector4d::Zero(), 0.005);  // 1 s
  const State x = plant.state();
  EXPECT_NEAR(x[2], 10.0 - 0.5 * 9.81, 1e-9);
  EXPECT_NEAR(x[5], -9.81, 1e-9);
  EXPECT_LT(x.head<2>().norm(), 1e-12);
  EXPECT_FALSE(plant.inContact());
}

TEST(Plant, PureYawMomentSpinsAboutZOnly) {
  const VehicleParams v = vehicle();
  QuadrotorPlant plant(v, ideal(0.0), 1);
  const double hover = v.mass_kg * 9.81;
  plant.resetState(hoverAt(2.0), Eigen::Vector4d::Constant(hover / 4.0));
  const double tau_z = 0.01;
  for (int i = 0; i < 200; ++i) plant.step(Eigen::Vector4d(hover, 0, 0, tau_z), 0.005);  // 1 s
  const State x = plant.state();
  const double jz = v.inertia_kgm2(2, 2);
  EXPECT_NEAR(x[11], tau_z / jz, 1e-9);
  EXPECT_NEAR(x[8], 0.5 * tau_z / jz, 1e-9);
  EXPECT_LT(std::abs(x[9]) + std::abs(x[10]), 1e-10);
  EXPECT_LT(std::abs(x[6]) + std::abs(x[7]), 1e-10);
  EXPECT_NEAR(x[2], 2.0, 1e-8);
  EXPECT_NEAR(plant.appliedWrench()[3], tau_z, 1e-12);
}

TEST(Plant, RestsOnTheGround) {
  QuadrotorPlant plant(vehicle(), SimSettings(), 1);
  plant.reset(Eigen::Vector3d(1.0, -2.0, 0.0), 0.7);
  double min_z = 0.0, max_z = 0.0;
  for (int i = 0; i < 1000; ++i) {  // 5 s
    plant.step(Eigen::Vector4d::Zero(), 0.005);
    min_z = std::min(min_z, plant.state()[2]);
    max_z = std::max(max_z, plant.state()[2]);
  }
  const State x = plant.state();
  EXPECT_GT(min_z, -1e-3);
  EXPECT_LE(max_z, 1e-12);
  EXPECT_NEAR(x[0], 1.0, 1e-9);
  EXPECT_NEAR(x[1], -2.0, 1e-9);
  EXPECT_NEAR(x[8], 0.7, 1e-9);
  EXPECT_LT(std::abs(x[6]) + std::abs(x[7]), 1e-9);
  EXPECT_LT(x.segment<3>(3).norm(), 1e-9);
  EXPECT_TRUE(plant.inContact());
}

TEST(Plant, DropOntoGroundNeitherPassesThroughNorBounces) {
  QuadrotorPlant plant(vehicle(), SimSettings(), 1);
  State x0 = hoverAt(1.0);
  x0[3] = 1.0;  // sliding along x when it lands (impact at 4.4 m/s down)
  plant.resetState(x0);
  bool touched = false;
  double min_z = 1.0, max_after_touch = -1.0;
  for (int i = 0; i < 600; ++i) {  // 3 s
    plant.step(Eigen::Vector4d::Zero(), 0.005);
    const State x = plant.state();
    min_z = std::min(min_z, x[2]);
    touched = touched || plant.inContact();
    if (touched) max_after_touch = std::max(max_after_touch, x[2]);
    ASSERT_FALSE(plant.failed());
  }
  const State x = plant.state();
  EXPECT_TRUE(touched);
  EXPECT_GT(min_z, -0.02);           // sinks a few mm at impact, never through
  EXPECT_LT(max_after_touch, 1e-3);  // once down, it stays down: no hop
  EXPECT_NEAR(x[2], -plant.mass() * 9.81 / SimSettings().ground_stiffness_npm, 1e-6);
  EXPECT_LT(x.segment<3>(3).norm(), 1e-5);  // stopped by friction
  EXPECT_LT(x.segment<3>(6).norm(), 1e-9);
}

TEST(Plant, TiltedSpinningLandingEndsLevelAndAtRest) {
  QuadrotorPlant plant(vehicle(), SimSettings(), 1);
  State x0 = hoverAt(0.5);
  x0[4] = -0.5;  // sliding
  x0[6] = 0.3;   // rolled: one foot touches first
  x0[7] = -0.2;
  x0[11] = 2.0;  // and yawing
  plant.resetState(x0);
  double min_z = 1.0;
  for (int i = 0; i < 600; ++i) {  // 3 s
    plant.step(Eigen::Vector4d::Zero(), 0.005);
    min_z = std::min(min_z, plant.state()[2]);
    ASSERT_FALSE(plant.failed());
  }
  const State x = plant.state();
  EXPECT_GT(min_z, -0.02);
  EXPECT_NEAR(x[2], -plant.mass() * 9.81 / SimSettings().ground_stiffness_npm, 1e-5);
  EXPECT_LT(x.segment<3>(3).norm(), 1e-4);
  EXPECT_LT(std::abs(x[6]) + std::abs(x[7]), 1e-4);  // level on its four feet
  EXPECT_LT(x.tail<3>().norm(), 1e-3);
}

TEST(Plant, TakesOffFromTheGround) {
  const VehicleParams v = vehicle();
  QuadrotorPlant plant(v, SimSettings(), 1);
  for (int i = 0; i < 200; ++i) plant.step(Eigen::Vector4d::Zero(), 0.005);  // settle
  const double thrust = 1.2 * v.mass_kg * 9.81;
  for (int i = 0; i < 200; ++i) plant.step(Eigen::Vector4d(thrust, 0, 0, 0), 0.005);  // 1 s
  const State x = plant.state();
  // 0.2 g upwards for about 1 s minus the motor lag: z ~ 0.5 * 1.96 * 1 ~ 0.96 m.
  EXPECT_GT(x[2], 0.85);
  EXPECT_LT(x[2], 1.0);
  EXPECT_FALSE(plant.inContact());
}

TEST(Plant, RotorsSaturateAndLag) {
  const VehicleParams v = vehicle();
  const double tau = 0.05;
  QuadrotorPlant plant(v, ideal(tau), 1);
  plant.resetState(hoverAt(5.0));
  // Far beyond 4 * max thrust: every rotor saturates at its maximum.
  plant.step(Eigen::Vector4d(100.0, 0, 0, 0), tau);
  const Eigen::Vector4d f = plant.rotorThrusts();
  for (int i = 0; i < 4; ++i) {
    EXPECT_NEAR(plant.commandedThrusts()[i], v.rotor_max_thrust_n, 1e-12);
    EXPECT_NEAR(f[i], v.rotor_max_thrust_n * (1.0 - std::exp(-1.0)), 1e-12);
  }
  const Eigen::Vector4d w = plant.appliedWrench();
  EXPECT_NEAR(w[0], f.sum(), 1e-12);
  EXPECT_LT(w.tail<3>().norm(), 1e-12);
  // Negative thrust is clipped to 0.
  plant.step(Eigen::Vector4d(-10.0, 0, 0, 0), 1.0);
  EXPECT_LT(plant.rotorThrusts().maxCoeff(), 1e-6);
  EXPECT_GE(plant.rotorThrusts().minCoeff(), 0.0);
  // Non-finite commands and dt do not break the plant.
  plant.step(Eigen::Vector4d(NAN, 0, 0, 0), 0.01);
  plant.step(Eigen::Vector4d::Zero(), NAN);
  EXPECT_FALSE(plant.failed());
  EXPECT_TRUE(plant.state().allFinite());
}

std::vector<State> flyRandom(std::uint64_t seed, std::vector<State>* odometry) {
  const VehicleParams v = vehicle();
  SimSettings s;
  s.drag_nspm = Eigen::Vector3d(0.1, 0.2, 0.3);
  s.wind_mps = Eigen::Vector3d(1.0, -0.5, 0.0);
  s.odometry_noise = {0.01, 0.02, 0.003, 0.04};
  s.mass_scale = 1.1;
  QuadrotorPlant plant(v, s, seed);
  std::mt19937_64 inputs(42);
  std::uniform_real_distribution<double> d(-0.02, 0.02);
  std::vector<State> states;
  for (int i = 0; i < 400; ++i) {
    const Eigen::Vector4d u(v.mass_kg * 9.81 * (1.25 + 5 * d(inputs)), d(inputs), d(inputs),
                            d(inputs));
    plant.step(u, 0.005);
    states.push_back(plant.state());
    odometry->push_back(plant.odometry());
  }
  return states;
}

TEST(Plant, SameSeedSameTrajectoryBitForBit) {
  std::vector<State> odom_a, odom_b, odom_c;
  const std::vector<State> a = flyRandom(7, &odom_a);
  const std::vector<State> b = flyRandom(7, &odom_b);
  const std::vector<State> c = flyRandom(8, &odom_c);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    for (int j = 0; j < 12; ++j) {
      ASSERT_EQ(a[i][j], b[i][j]) << "tick " << i << " entry " << j;
      ASSERT_EQ(odom_a[i][j], odom_b[i][j]) << "tick " << i << " entry " << j;
    }
  }
  EXPECT_GT(a.back()[2], 0.5);                              // it did fly
  EXPECT_EQ(a.back(), c.back());                            // the seed drives the noise only
  EXPECT_GT((odom_a.back() - odom_c.back()).norm(), 1e-4);  // different seed, other noise
  EXPECT_GT((odom_a.back() - a.back()).norm(), 1e-4);       // noise is there
}

TEST(Plant, OneStepMatchesRk4OfTheModel) {
  const VehicleParams v = vehicle();
  QuadrotorPlant plant(v, ideal(0.0), 1);
  State x0;
  x0 << 0.3, -0.2, 1.5, 0.8, -0.5, 0.3, 0.2, -0.15, 0.9, 0.5, -0.4, 0.7;
  const double hover = v.mass_kg * 9.81;
  const Eigen::Vector4d u(1.1 * hover, 0.05, -0.04, 0.02);  // inside the rotor limits
  const Eigen::Vector4d f = allocationMatrix(v).fullPivLu().solve(u);
  ASSERT_GT(f.minCoeff(), 0.0);
  ASSERT_LT(f.maxCoeff(), v.rotor_max_thrust_n);
  plant.resetState(x0);
  plant.step(u, 0.02);
  const State xs = plant.state();
  // Same sub-step as the plant: only the coordinates (quaternion vs Euler) differ.
  const int substeps = static_cast<int>(std::lround(0.02 / plant.internalStep()));
  const QuadrotorModel model(v, 9.81, 0.02, substeps);
  const Vector12 xm = model.step(x0, u);
  EXPECT_LT((xs - xm).cwiseAbs().maxCoeff(), 1e-9)
      << "plant " << xs.transpose() << "\nmodel " << xm.transpose();
  // And against the controller's coarse model (one RK4 stage of 20 ms): still close.
  const Vector12 x1 = QuadrotorModel(v, 9.81, 0.02, 1).step(x0, u);
  EXPECT_LT((xs - x1).cwiseAbs().maxCoeff(), 1e-7);
  // And against a near-exact solution of eq. 14 (RK4 with 2000 sub-steps).
  const Vector12 xf = QuadrotorModel(v, 9.81, 0.02, 2000).step(x0, u);
  EXPECT_LT((xs - xf).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(Plant, MassScaleChangesTheHoverThrust) {
  const VehicleParams v = vehicle();
  SimSettings s = ideal(0.0);
  s.mass_scale = 1.2;
  QuadrotorPlant plant(v, s, 1);
  EXPECT_NEAR(plant.mass(), 1.2 * v.mass_kg, 1e-12);
  plant.resetState(hoverAt(3.0));
  for (int i = 0; i < 200; ++i) plant.step(Eigen::Vector4d(v.mass_kg * 9.81, 0, 0, 0), 0.005);
  // Nominal hover thrust on a 20 % heavier plant: a = -g / 6 downwards.
  EXPECT_NEAR(plant.state()[2], 3.0 - 0.5 * (9.81 / 6.0), 1e-9);
}

TEST(Plant, DragAndWind) {
  const VehicleParams v = vehicle();
  SimSettings s = ideal(0.0);
  s.drag_nspm = Eigen::Vector3d(0.5, 0.5, 0.5);
  s.wind_mps = Eigen::Vector3d(2.0, 0.0, 0.0);
  QuadrotorPlant plant(v, s, 1);
  plant.resetState(hoverAt(3.0), Eigen::Vector4d::Constant(v.mass_kg * 9.81 / 4.0));
  for (int i = 0; i < 4000; ++i) plant.step(Eigen::Vector4d(v.mass_kg * 9.81, 0, 0, 0), 0.005);
  // After 20 s (time constant m / c = 1.4 s) the vehicle drifts with the wind.
  EXPECT_NEAR(plant.state()[3], 2.0, 1e-3);
  EXPECT_NEAR(plant.state()[2], 3.0, 1e-9);
}

TEST(Plant, ExternalWrenchAcceleratesAsNewtonSays) {
  const VehicleParams v = vehicle();
  QuadrotorPlant plant(v, ideal(0.0), 1);
  EXPECT_EQ(plant.externalForce(), Eigen::Vector3d::Zero());
  EXPECT_EQ(plant.externalTorque(), Eigen::Vector3d::Zero());
  const Eigen::Vector3d force(0.4, -0.2, 0.3);
  const Eigen::Vector3d torque(0.0, 0.0, 0.01);  // about body z = world z while level
  plant.setExternalWrench(force, torque);
  plant.resetState(hoverAt(3.0), Eigen::Vector4d::Constant(v.mass_kg * 9.81 / 4.0));
  EXPECT_EQ(plant.externalForce(), force);  // resetState() keeps it
  EXPECT_EQ(plant.externalTorque(), torque);
  for (int i = 0; i < 200; ++i) plant.step(Eigen::Vector4d(v.mass_kg * 9.81, 0, 0, 0), 0.005);
  const State x = plant.state();
  const double t = 1.0;
  EXPECT_LT((x.segment<3>(3) - force / v.mass_kg * t).norm(), 1e-9);
  EXPECT_LT((x.head<3>() - hoverAt(3.0).head<3>() - 0.5 * force / v.mass_kg * t * t).norm(), 1e-9);
  EXPECT_NEAR(x[11], torque.z() / v.inertia_kgm2(2, 2) * t, 1e-9);
  EXPECT_LT(x.segment<2>(6).norm() + x.segment<2>(9).norm(), 1e-9);  // still level
  // reset() keeps it too; non-finite entries count as 0.
  plant.reset(Eigen::Vector3d::Zero(), 0.0);
  EXPECT_EQ(plant.externalForce(), force);
  plant.setExternalWrench(Eigen::Vector3d(NAN, 1.0, INFINITY), Eigen::Vector3d(0.1, NAN, 0.0));
  EXPECT_EQ(plant.externalForce(), Eigen::Vector3d(0.0, 1.0, 0.0));
  EXPECT_EQ(plant.externalTorque(), Eigen::Vector3d(0.1, 0.0, 0.0));
}

TEST(Plant, ExternalWrenchFromSimSettingsActsFromTheStart) {
  const VehicleParams v = vehicle();
  SimSettings s = ideal(0.0);
  s.external_force_n = Eigen::Vector3d(0.0, 0.0, 0.5);
  s.external_torque_nm = Eigen::Vector3d(0.01, 0.0, 0.0);
  QuadrotorPlant plant(v, s, 1);
  EXPECT_EQ(plant.externalForce(), s.external_force_n);
  EXPECT_EQ(plant.externalTorque(), s.external_torque_nm);
  plant.resetState(hoverAt(3.0), Eigen::Vector4d::Constant(v.mass_kg * 9.81 / 4.0));
  plant.step(Eigen::Vector4d(v.mass_kg * 9.81, 0, 0, 0), 0.1);
  // The roll the torque builds up (7 mrad) tilts the thrust a little: 5e-6 m/s less climb.
  EXPECT_NEAR(plant.state()[5], 0.5 / v.mass_kg * 0.1, 1e-5);
  EXPECT_NEAR(plant.state()[9], 0.01 / v.inertia_kgm2(0, 0) * 0.1, 1e-6);
}

TEST(Plant, ObserverFindsTheInjectedWrenchAtHover) {
  // The plant hovers (hover thrust; the commanded moment cancels the injected torque, so it
  // stays level) with an external force and torque; no motor lag, so the commanded wrench
  // is the applied one, and the model's drag, so the force is all the observer must find.
  // The observer, fed the true state and the command, finds both.
  const VehicleParams v = vehicle();
  const NpeSettings& settings = test::shipped();
  SimSettings sim = ideal(0.0);
  sim.drag_nspm = settings.model.drag_nspm;
  QuadrotorPlant plant(v, sim, 1);
  const Eigen::Vector3d force(0.5, -0.3, 0.8), torque(0.02, -0.01, 0.005);
  plant.setExternalWrench(force, torque);
  const double hover = v.mass_kg * 9.81;
  plant.resetState(hoverAt(2.0), Eigen::Vector4d::Constant(hover / 4.0));
  Eigen::Vector4d u(hover, 0, 0, 0);
  u.tail<3>() = -torque;
  // The force channel alone: with the thrust effectiveness estimated, the vertical force
  // would move into the effectiveness (test_disturbance_observer tests that on its own).
  NpeSettings force_only = settings;
  force_only.observer.thrust_effectiveness_bandwidth_radps = 0.0;
  DisturbanceObserver observer(force_only);
  Vector6 truth;
  truth << force, torque;
  double settled_s = 0.0;           // last time the estimate was off by more than 5 % in any entry
  for (int k = 0; k <= 800; ++k) {  // 4 s at 200 Hz
    ASSERT_TRUE(observer.update(plant.time(), plant.state(), u));
    const double off = ((observer.estimate() - truth).array() / truth.array()).abs().maxCoeff();
    if (off > 0.05) settled_s = plant.time();
    plant.step(u, 0.005);
  }
  EXPECT_LE(settled_s, 3.0);
  EXPECT_LE(((observer.estimate() - truth).array() / truth.array()).abs().maxCoeff(), 0.01);
  EXPECT_FALSE(plant.failed());
  std::printf("[ measured ] plant hover: every entry within 5 %% after %.3f s\n", settled_s);
}

// ---------------------------------------------------------------------------------------
// Scenarios
// ---------------------------------------------------------------------------------------

std::string writeTemp(const std::string& name, const std::string& text) {
  const std::string path = ::testing::TempDir() + "npe_test_" + name + ".yaml";
  std::ofstream(path) << text;
  return path;
}

const char* kGood = R"(
name: t
duration: 10.0
start: { position: [0, 0, 0], yaw: 0.0 }
reference:
  type: setpoints
  points:
    - { position: [0, 0, 1.5], yaw: 0.0, hold: 5.0 }
  repeat: 2
)";

std::string errorOf(const std::string& name, const std::string& text) {
  const std::string path = writeTemp(name, text);
  try {
    loadScenario(path);
  } catch (const ConfigError& e) {
    const std::string what = e.what();
    EXPECT_EQ(what.find('\n'), std::string::npos) << what;
    EXPECT_EQ(what.rfind(path + ": ", 0), 0u) << what;
    return what;
  }
  ADD_FAILURE() << name << ": no ConfigError";
  return "";
}

TEST(Scenario, GoodMinimalFileLoads) {
  const Scenario sc = loadScenario(writeTemp("good", kGood));
  EXPECT_EQ(sc.name, "t");
  EXPECT_EQ(sc.reference.type(), Reference::Type::kSetpoints);
  EXPECT_DOUBLE_EQ(sc.reference.naturalDuration(), 10.0);
  EXPECT_DOUBLE_EQ(sc.sim.motor_time_constant_s, SimSettings().motor_time_constant_s);
}

TEST(Scenario, BadFilesThrowNamingTheKey) {
  const std::string good = kGood;
  EXPECT_NE(errorOf("unknown_top", good + "colour: red\n").find("colour: unknown key"),
            std::string::npos);
  EXPECT_NE(errorOf("unknown_sim", good + "sim: { mass_scale: 1.0, mass_scael: 2 }\n")
                .find("sim.mass_scael: unknown key"),
            std::string::npos);
  std::string neg = good;
  neg.replace(neg.find("duration: 10.0"), 14, "duration: -1.0");
  EXPECT_NE(errorOf("negative_duration", neg).find("duration: must be > 0"), std::string::npos);
  EXPECT_NE(errorOf("list_length", good + "sim: { drag: [0.1, 0.2] }\n")
                .find("sim.drag: expected 3 numbers, got 2"),
            std::string::npos);
  std::string short_start = good;
  short_start.replace(short_start.find("[0, 0, 0]"), 9, "[0, 0]");
  EXPECT_NE(errorOf("start_length", short_start).find("start.position: expected 3 numbers"),
            std::string::npos);
  std::string hold = good;
  hold.replace(hold.find("hold: 5.0"), 9, "hold: 0.0");
  EXPECT_NE(errorOf("hold", hold).find("reference.points[0].hold: must be > 0"), std::string::npos);
  std::string type = good;
  type.replace(type.find("setpoints"), 9, "spiral");
  EXPECT_NE(errorOf("type", type).find("reference.type: unknown type"), std::string::npos);
  EXPECT_NE(errorOf("range", good + "sim: { motor_time_constant: -0.1 }\n")
                .find("sim.motor_time_constant: must be in"),
            std::string::npos);
  EXPECT_NE(errorOf("noise", good + "sim: { odometry_noise: { position: 0.1, yaw: 0.1 } }\n")
                .find("sim.odometry_noise.yaw: unknown key"),
            std::string::npos);
  EXPECT_NE(errorOf("text", good + "sim: { mass_scale: heavy }\n").find("sim.mass_scale"),
            std::string::npos);
  EXPECT_NE(errorOf("laps",
                    "name: l\nduration: 5\nreference: { type: line_laps, a: [0, 0, 1], "
                    "b: [1, 0, 1], speeds: [1.0, -2.0] }\n")
                .find("reference.speeds[1]: must be > 0"),
            std::string::npos);
  EXPECT_NE(errorOf("missing", "name: m\nduration: 5\n").find("reference: missing"),
            std::string::npos);
  EXPECT_NE(errorOf("syntax", "name: [unclosed\n").size(), 0u);
  EXPECT_THROW(loadScenario("/nonexistent/scenario.yaml"), ConfigError);
}

TEST(Scenario, WindIsLimitedTo30MetresPerSecondPerAxis) {
  const std::string good = kGood;
  EXPECT_NE(errorOf("wind_y", good + "sim: { drag: [0.1, 0.1, 0.1], wind: [0, 30.5, 0] }\n")
                .find("sim.wind[1]: must be in [-30.000000, 30.000000] (got 30.500000)"),
            std::string::npos);
  EXPECT_NE(errorOf("wind_z", good + "sim: { wind: [0, 0, -1e300] }\n").find("sim.wind[2]: "),
            std::string::npos);
  const Scenario edge =
      loadScenario(writeTemp("wind_edge", good + "sim: { wind: [30, -30, 0] }\n"));
  EXPECT_EQ(edge.sim.wind_mps, Eigen::Vector3d(30, -30, 0));
  SimSettings s;
  s.wind_mps.x() = -31.0;
  EXPECT_THROW(s.validate(), ConfigError);
}

TEST(Scenario, ExternalWrenchKeysAreReadAndLimited) {
  const std::string good = kGood;
  EXPECT_EQ(loadScenario(writeTemp("no_wrench", good)).sim.external_force_n,
            Eigen::Vector3d::Zero());
  const Scenario sc = loadScenario(writeTemp(
      "wrench", good + "sim: { external_force: [1, -2, 50], external_torque: [0.1, -5, 5] }\n"));
  EXPECT_EQ(sc.sim.external_force_n, Eigen::Vector3d(1, -2, 50));
  EXPECT_EQ(sc.sim.external_torque_nm, Eigen::Vector3d(0.1, -5, 5));
  EXPECT_NE(errorOf("force_x", good + "sim: { external_force: [50.5, 0, 0] }\n")
                .find("sim.external_force[0]: must be in [-50.000000, 50.000000] (got 50.500000)"),
            std::string::npos);
  EXPECT_NE(errorOf("torque_z", good + "sim: { external_torque: [0, 0, -5.1] }\n")
                .find("sim.external_torque[2]: must be in [-5.000000, 5.000000]"),
            std::string::npos);
  EXPECT_NE(errorOf("force_len", good + "sim: { external_force: [1, 2] }\n")
                .find("sim.external_force: expected 3 numbers, got 2"),
            std::string::npos);
  EXPECT_NE(errorOf("torque_nan", good + "sim: { external_torque: [.nan, 0, 0] }\n")
                .find("sim.external_torque"),
            std::string::npos);
  SimSettings s;
  s.external_torque_nm.y() = 6.0;
  EXPECT_THROW(s.validate(), ConfigError);
}

TEST(Scenario, OdometryDelayIsReadAndLimited) {
  const std::string good = kGood;
  EXPECT_EQ(loadScenario(writeTemp("no_delay", good)).sim.odometry_delay_s, 0.0);
  EXPECT_EQ(loadScenario(writeTemp("delay", good + "sim: { odometry_delay_s: 0.02 }\n"))
                .sim.odometry_delay_s,
            0.02);
  EXPECT_NE(errorOf("delay_big", good + "sim: { odometry_delay_s: 0.2 }\n")
                .find("sim.odometry_delay_s: must be in"),
            std::string::npos);
  EXPECT_NE(errorOf("delay_neg", good + "sim: { odometry_delay_s: -0.01 }\n")
                .find("sim.odometry_delay_s"),
            std::string::npos);
}

// States come out `delay` after they went in, stamped with their measurement time; nothing
// before the first has aged enough; a delay of 0 passes each state through at once.
TEST(OdometryDelay, StatesComeOutDelayLaterWithTheirOwnTime) {
  constexpr double kPeriod = 0.005;
  OdometryDelayLine line(0.02, kPeriod);
  double t_out = -1.0;
  Vector12 x_out;
  for (int i = 0; i < 40; ++i) {
    const double t = i * kPeriod;
    line.push(t, Vector12::Constant(t));
    const bool got = line.output(t, &t_out, &x_out);
    ASSERT_EQ(got, i >= 4) << i;
    if (got) {
      EXPECT_NEAR(t_out, t - 0.02, 1e-12) << i;
      EXPECT_EQ(x_out, Vector12::Constant(t_out));
    }
  }
  OdometryDelayLine none(0.0, kPeriod);
  none.push(1.0, Vector12::Ones());
  ASSERT_TRUE(none.output(1.0, &t_out, &x_out));
  EXPECT_EQ(t_out, 1.0);
  EXPECT_THROW(OdometryDelayLine(-0.01, kPeriod), std::invalid_argument);
  EXPECT_THROW(OdometryDelayLine(0.01, 0.0), std::invalid_argument);
}

TEST(Scenario, FilesThatAreNotRegularAreRefusedAtOnce) {
  test::ScratchDir dir;
  const std::string folder = dir / "folder.yaml", fifo = dir / "fifo.yaml";
  ASSERT_EQ(::mkdir(folder.c_str(), 0755), 0);
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  const std::string big = writeTemp("big", kGood);
  ASSERT_EQ(::truncate(big.c_str(), (16 << 20) + 1), 0);  // sparse: no disk space used
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"/dev/zero", "not a regular file (character device)"},
      {folder, "not a regular file (directory)"},
      {fifo, "not a regular file (FIFO)"},
      {big, "too large (16777217 bytes, limit 16777216)"}};
  for (const auto& [path, reason] : cases) {
    // In a child (test::inChild): a loader that read /dev/zero would fill memory, one that
    // opened the FIFO would block.
    const std::string msg = test::inChild([&] {
      try {
        loadScenario(path);
        return std::string("loaded");
      } catch (const ConfigError& e) {
        return std::string(e.what());
      }
    });
    EXPECT_EQ(msg, path + ": " + reason);
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
  std::remove(big.c_str());
}

TEST(Scenario, ShippedScenariosLoad) {
  const std::string dir = kSourceDir + "/config/scenarios/";
  const Scenario tl = loadScenario(dir + "takeoff_land.yaml");
  EXPECT_EQ(tl.name, "takeoff_land");
  EXPECT_EQ(tl.reference.type(), Reference::Type::kSetpoints);
  EXPECT_NEAR(tl.duration_s * 200.0, 20800.0, 1.0);
  EXPECT_NEAR(tl.reference.sample(1.0).position_m.z(), 1.5, 0.0);
  EXPECT_NEAR(tl.reference.sample(8.0).position_m.z(), 0.0, 0.0);
  EXPECT_NEAR(tl.reference.sample(-0.1).position_m.z(), tl.start_position_m.z(), 0.0);

  const Scenario ll = loadScenario(dir + "line_laps.yaml");
  EXPECT_EQ(ll.reference.type(), Reference::Type::kLineLaps);
  EXPECT_LE(ll.reference.naturalDuration(), ll.duration_s);
  const Scenario lj = loadScenario(dir + "lissajous.yaml");
  EXPECT_EQ(lj.reference.type(), Reference::Type::kLissajous);
  for (const Scenario* sc : {&tl, &ll, &lj}) {
    EXPECT_NO_THROW(sc->sim.validate());
    EXPECT_GT(sc->duration_s, 10.0);
    EXPECT_NO_THROW(QuadrotorPlant(vehicle(), sc->sim, 0));
  }
  // The flights no table is trained on (doc/measurements.md "Pre-trained tables").
  for (const char* name : {"mixed_setpoints", "mixed_curve"}) {
    const Scenario sc = loadScenario(kSourceDir + "/config/eval/" + name + ".yaml");
    EXPECT_EQ(sc.name, name);
    if (std::isfinite(sc.reference.naturalDuration())) {  // setpoints: every hold is flown
      EXPECT_LE(sc.reference.naturalDuration(), sc.duration_s + 1e-9) << name;
    }
    EXPECT_NO_THROW(sc.sim.validate());
  }
}

TEST(Reference, SetpointsArePiecewiseConstant) {
  const Reference r = Reference::setpoints(
      {{Eigen::Vector3d(1, 2, 3), 0.5, 2.0}, {Eigen::Vector3d(0, 0, 1), -0.5, 1.0}}, 2,
      Eigen::Vector3d(0, 0, 0), 0.1);
  EXPECT_DOUBLE_EQ(r.naturalDuration(), 6.0);
  EXPECT_EQ(r.sample(-1.0).position_m, Eigen::Vector3d(0, 0, 0));
  EXPECT_DOUBLE_EQ(r.sample(-1.0).yaw_rad, 0.1);
  EXPECT_EQ(r.sample(0.0).position_m, Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(r.sample(2.5).position_m, Eigen::Vector3d(0, 0, 1));
  EXPECT_DOUBLE_EQ(r.sample(2.5).yaw_rad, -0.5);
  EXPECT_EQ(r.sample(3.5).position_m, Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(r.sample(100.0).position_m, Eigen::Vector3d(0, 0, 1));
  EXPECT_EQ(r.sample(1.0).velocity_mps, Eigen::Vector3d::Zero());
}

TEST(Reference, LineLapsThereAndBack) {
  const Eigen::Vector3d a(-3, 0, 1.5), b(3, 0, 1.5);
  const Reference r = Reference::lineLaps(a, b, {0.6, 3.0}, 0.0, 1.0, 3.0);
  EXPECT_NEAR(r.naturalDuration(), 3.0 + 20.0 + 4.0 + 4.0, 1e-12);
  EXPECT_EQ(r.sample(1.0).position_m, a);
  ReferencePoint p = r.sample(3.0 + 5.0);  // first leg, 3 m from a
  EXPECT_NEAR((p.position_m - Eigen::Vector3d(0, 0, 1.5)).norm(), 0.0, 1e-12);
  EXPECT_NEAR((p.velocity_mps - Eigen::Vector3d(0.6, 0, 0)).norm(), 0.0, 1e-12);
  EXPECT_EQ(r.sample(3.0 + 10.5).position_m, b);  // pause at b
  EXPECT_EQ(r.sample(3.0 + 10.5).velocity_mps, Eigen::Vector3d::Zero());
  p = r.sample(3.0 + 12.0);  // way back, 1 s after the pause
  EXPECT_NEAR(p.position_m.x(), 2.4, 1e-12);
  EXPECT_NEAR(p.velocity_mps.x(), -0.6, 1e-12);
  p = r.sample(3.0 + 22.0 + 1.0);  // second lap at 3 m/s
  EXPECT_NEAR(p.position_m.x(), 0.0, 1e-12);
  EXPECT_NEAR(p.velocity_mps.x(), 3.0, 1e-12);
  EXPECT_EQ(r.sample(1000.0).position_m, a);
}

TEST(Reference, LissajousVelocityIsTheDerivative) {
  const Reference r = Reference::lissajous(Eigen::Vector3d(0, 0, 1.5), Eigen::Vector3d(1.5, 1, 0.3),
                                           Eigen::Vector3d(0.2, 0.3, 0.1),
                                           Eigen::Vector3d(0.1, 0.2, 0.3), 0.4, 2.0);
  EXPECT_EQ(r.sample(1.0).velocity_mps, Eigen::Vector3d::Zero());
  EXPECT_EQ(r.sample(1.0).position_m, r.sample(2.0).position_m);
  for (double t : {2.5, 4.0, 7.3, 11.0}) {
    const Eigen::Vector3d fd =
        test::centralDerivative([&](double s) { return r.sample(s).position_m; }, t, 1e-6);
    EXPECT_LT((fd - r.sample(t).velocity_mps).norm(), 1e-7) << t;
    EXPECT_DOUBLE_EQ(r.sample(t).yaw_rad, 0.4);
  }
}

}  // namespace
}  // namespace npe
