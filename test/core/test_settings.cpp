#include "npe_control/core/file_util.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/qp_file.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/yaml_util.h"

#include <sys/stat.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include "../common/test_util.h"

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

namespace npe {
namespace {

const std::string kConfigDir = std::string(NPE_SOURCE_DIR) + "/config";

using test::readFile;

// Expects parseSettings(yaml) to throw a ConfigError whose message contains `needle`.
void expectConfigError(const std::string& yaml, const std::string& needle) {
  try {
    parseSettings(yaml, kConfigDir, "test.yaml");
    FAIL() << "no error for: " << yaml;
  } catch (const ConfigError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(needle), std::string::npos) << "message '" << msg << "' lacks " << needle;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << "message is not one line: " << msg;
    EXPECT_EQ(msg.rfind("test.yaml", 0), 0u) << "message does not start with the file: " << msg;
  }
}

TEST(Settings, ShippedConfigLoadsWithDocumentedValues) {
  const NpeSettings s = loadSettings(kConfigDir + "/npe.yaml");
  EXPECT_EQ(s.model.horizon, 10);
  EXPECT_DOUBLE_EQ(s.model.dt_s, 0.02);
  EXPECT_DOUBLE_EQ(s.weights.q[0], 10.0);
  EXPECT_DOUBLE_EQ(s.weights.r[0], 0.1);
  EXPECT_DOUBLE_EQ(s.bounds.velocity_max_mps[2], 1.0);
  EXPECT_EQ(s.intermediate.horizon, 10);
  // Vehicle from the URDF: RotorS hummingbird values.
  EXPECT_DOUBLE_EQ(s.vehicle.mass_kg, 0.68);
  EXPECT_DOUBLE_EQ(s.vehicle.inertia_kgm2(0, 0), 0.007);
  EXPECT_DOUBLE_EQ(s.vehicle.inertia_kgm2(2, 2), 0.012);
  EXPECT_DOUBLE_EQ(s.vehicle.rotor_position_m[1].y(), 0.17);
  EXPECT_EQ(s.vehicle.rotor_spin[0], 1);
  EXPECT_EQ(s.vehicle.rotor_spin[1], -1);
  EXPECT_DOUBLE_EQ(s.vehicle.rotor_max_thrust_n, 6.0);
}

TEST(Settings, EmptyDocumentGivesDefaults) {
  const NpeSettings s = parseSettings("{}", kConfigDir, "test.yaml");
  EXPECT_EQ(s.model.horizon, ModelSettings().horizon);
  EXPECT_EQ(s.table.max_size, TableSettings().max_size);
  EXPECT_FALSE(s.table.backfill_misses);
  EXPECT_FALSE(s.table.solve_ahead);
  EXPECT_TRUE(s.table.neighbour_regions);
  EXPECT_EQ(s.table.successor_links, 2);
  EXPECT_DOUBLE_EQ(s.validity.near_eps, 0.2);
  const NpeSettings shipped = loadSettings(kConfigDir + "/npe.yaml");
  EXPECT_EQ(shipped.table.backfill_misses, s.table.backfill_misses);
  EXPECT_EQ(shipped.table.solve_ahead, s.table.solve_ahead);
  EXPECT_EQ(shipped.table.neighbour_regions, s.table.neighbour_regions);
  EXPECT_EQ(shipped.table.successor_links, s.table.successor_links);
  EXPECT_EQ(shipped.validity.near_eps, s.validity.near_eps);
  const NpeSettings set = parseSettings(
      "table: {backfill_misses: true, solve_ahead: true, neighbour_regions: false, "
      "successor_links: 0}\n"
      "validity: {near_eps: 0}",
      kConfigDir, "test.yaml");
  EXPECT_FALSE(set.table.neighbour_regions);
  EXPECT_EQ(set.table.successor_links, 0);
  expectConfigError("table: {successor_links: 5}", "table.successor_links");
  EXPECT_TRUE(set.table.backfill_misses);
  EXPECT_TRUE(set.table.solve_ahead);
  EXPECT_EQ(set.validity.near_eps, 0.0);
  EXPECT_THROW(parseSettings("validity: {near_eps: 1.5}", kConfigDir, "test.yaml"), std::exception);
  // The NLP's SQP.
  const NpeSettings nlp = parseSettings(
      "nlp: {sqp_max_iterations: 0, sqp_step_ratio: 0.5, slsqp_on_infeasible_start: true}",
      kConfigDir, "t.yaml");
  EXPECT_EQ(nlp.nlp.sqp_max_iterations, 0);
  EXPECT_EQ(nlp.nlp.sqp_step_ratio, 0.5);
  EXPECT_TRUE(nlp.nlp.slsqp_on_infeasible_start);
  EXPECT_EQ(shipped.nlp.sqp_max_iterations, s.nlp.sqp_max_iterations);
  EXPECT_FALSE(shipped.nlp.slsqp_on_infeasible_start);
  expectConfigError("nlp: {sqp_max_iterations: 101}", "nlp.sqp_max_iterations");
  expectConfigError("nlp: {sqp_step_ratio: 0}", "nlp.sqp_step_ratio: must be > 0");
  // The hold refinement's rest gate: the shipped values are the defaults; both must be > 0.
  EXPECT_EQ(shipped.validity.refine_max_speed_mps, s.validity.refine_max_speed_mps);
  EXPECT_EQ(shipped.validity.refine_max_rate_radps, s.validity.refine_max_rate_radps);
  const NpeSettings gate = parseSettings(
      "validity: {refine_max_speed_mps: 0.5, refine_max_rate_radps: 1.5}", kConfigDir, "t.yaml");
  EXPECT_EQ(gate.validity.refine_max_speed_mps, 0.5);
  EXPECT_EQ(gate.validity.refine_max_rate_radps, 1.5);
  expectConfigError("validity: {refine_max_speed_mps: 0}",
                    "validity.refine_max_speed_mps: must be > 0");
  expectConfigError("validity: {refine_max_rate_radps: -1}",
                    "validity.refine_max_rate_radps: must be > 0");
}

TEST(Settings, UnknownKeysAreRefusedByName) {
  expectConfigError("modle: {horizon: 10}", "modle");
  expectConfigError("model: {horizont: 10}", "model.horizont");
  expectConfigError("validity: {epsilon: 0.1}", "validity.epsilon");
}

// Every weight at the ends of its range still gives a problem (the terminal cost's Riccati
// iteration converges: fuzz_scenario found q = 1e308 overflowing it), with the horizon and
// step at their ends too.
TEST(Settings, WeightsAtTheEndsOfTheirRangesBuildAProblem) {
  for (const char* q : {"0", "1e6"})
    for (const char* r : {"1e-6", "1e6"})
      for (const char* model : {"{}", "{horizon: 50, dt_s: 0.2, rk4_substeps: 20}",
                                "{horizon: 1, dt_s: 0.0001}\nintermediate: {horizon: 1}"}) {
        const std::string text = std::string("model: ") + model + "\nweights: {q: [" + q +
                                 ", 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, " + q + "], r: [" + r + ", 10, " +
                                 r + ", 10]}\n";
        const NpeSettings s = parseSettings(text, kConfigDir, "test.yaml");
        EXPECT_NO_THROW(MpcProblem(s, s.model.horizon)) << text;
        for (const char* all : {"0", "1e6"}) {
          NpeSettings t = s;
          t.weights.q.setConstant(std::atof(all));
          t.weights.r.setConstant(std::atof(r));
          EXPECT_NO_THROW(MpcProblem(t, t.model.horizon)) << text << " q all " << all;
        }
      }
}

TEST(Settings, BadValuesAreRefusedByName) {
  expectConfigError("model: {horizon: 0}", "model.horizon");
  expectConfigError("model: {horizon: 2.5}", "model.horizon");
  expectConfigError("model: {dt_s: -0.01}", "model.dt_s");
  expectConfigError("model: {dt_s: .nan}", "model.dt_s");
  expectConfigError("model: {dt_s: fast}", "model.dt_s");
  expectConfigError("weights: {q: [1, 2, 3]}", "weights.q");
  expectConfigError("weights: {r: [0.1, 10, 10, 0]}", "weights.r[3]");
  expectConfigError("weights: {q: [0, 0, 0, 0, 0, 1e308, 0, 0, 0, 0, 0, 0]}", "weights.q[5]");
  expectConfigError("weights: {r: [1e-7, 10, 10, 10]}", "weights.r[0]");
  expectConfigError("bounds: {thrust_min_weight: 2.5, thrust_max_weight: 2.0}",
                    "bounds.thrust_max_weight");
  expectConfigError("bounds: {thrust_max_weight: 5.0}", "bounds.thrust_max_weight");
  expectConfigError("validity: {eps: 0}", "validity.eps");
  expectConfigError("intermediate: {horizon: 11}", "intermediate.horizon");
  expectConfigError("table: {max_size: 0}", "table.max_size");
  expectConfigError("table: {backfill_misses: 2}", "table.backfill_misses");
  expectConfigError("table: {solve_ahead: yes please}", "table.solve_ahead");
  expectConfigError("table: {neighbour_regions: 3}", "table.neighbour_regions");
  expectConfigError("model: [1, 2]", "model");
  expectConfigError("model: {horizon: 10", "YAML syntax");
}

TEST(Settings, ObserverDefaultsLoad) {
  const ObserverSettings defaults;
  EXPECT_TRUE(defaults.enabled);
  EXPECT_DOUBLE_EQ(defaults.force_bandwidth_radps, 2.5);
  EXPECT_DOUBLE_EQ(defaults.torque_bandwidth_radps, 5.0);
  EXPECT_EQ(defaults.force_max_n, Eigen::Vector3d(3.0, 3.0, 5.0));
  EXPECT_EQ(defaults.torque_max_nm, Eigen::Vector3d(0.1, 0.1, 0.05));
  EXPECT_DOUBLE_EQ(defaults.max_gap_s, 0.05);
  EXPECT_DOUBLE_EQ(defaults.thrust_effectiveness_bandwidth_radps, 0.5);
  EXPECT_EQ(defaults.thrust_effectiveness_range, Eigen::Vector2d(0.5, 1.5));
  // The shipped file documents the defaults, and an absent section gives them too.
  for (const NpeSettings& s :
       {loadSettings(kConfigDir + "/npe.yaml"), parseSettings("{}", kConfigDir, "test.yaml")}) {
    EXPECT_EQ(s.observer.enabled, defaults.enabled);
    EXPECT_EQ(s.observer.force_bandwidth_radps, defaults.force_bandwidth_radps);
    EXPECT_EQ(s.observer.torque_bandwidth_radps, defaults.torque_bandwidth_radps);
    EXPECT_EQ(s.observer.force_max_n, defaults.force_max_n);
    EXPECT_EQ(s.observer.torque_max_nm, defaults.torque_max_nm);
    EXPECT_EQ(s.observer.max_gap_s, defaults.max_gap_s);
    EXPECT_EQ(s.observer.thrust_effectiveness_bandwidth_radps,
              defaults.thrust_effectiveness_bandwidth_radps);
    EXPECT_EQ(s.observer.thrust_effectiveness_range, defaults.thrust_effectiveness_range);
  }
  const NpeSettings s = parseSettings(
      "observer: {enabled: false, force_bandwidth_radps: 50, torque_bandwidth_radps: 0.5, "
      "force_max_n: [1, 2, 3], torque_max_nm: [0.2, 0.3, 0.4], max_gap_s: 1.0, "
      "thrust_effectiveness_bandwidth_radps: 0, thrust_effectiveness_range: [1, 2]}",
      kConfigDir, "test.yaml");
  EXPECT_FALSE(s.observer.enabled);
  EXPECT_EQ(s.observer.force_bandwidth_radps, 50.0);  // the ends of the ranges are allowed
  EXPECT_EQ(s.observer.torque_bandwidth_radps, 0.5);
  EXPECT_EQ(s.observer.force_max_n, Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(s.observer.torque_max_nm, Eigen::Vector3d(0.2, 0.3, 0.4));
  EXPECT_EQ(s.observer.max_gap_s, 1.0);
  EXPECT_EQ(s.observer.thrust_effectiveness_bandwidth_radps, 0.0);
  EXPECT_EQ(s.observer.thrust_effectiveness_range, Eigen::Vector2d(1, 2));
}

TEST(Settings, ObserverValuesOutOfRangeAreRefusedByName) {
  for (const char* key : {"force_bandwidth_radps", "torque_bandwidth_radps"}) {
    const std::string k = key;
    expectConfigError("observer: {" + k + ": 0}", "observer." + k + ": must be > 0");
    expectConfigError("observer: {" + k + ": -2}", "observer." + k + ": must be > 0");
    expectConfigError("observer: {" + k + ": 50.5}", "observer." + k + ": must be in");
    expectConfigError("observer: {" + k + ": .nan}", "observer." + k);
    expectConfigError("observer: {" + k + ": fast}", "observer." + k);
  }
  for (const char* key : {"force_max_n", "torque_max_nm"}) {
    const std::string k = key;
    expectConfigError("observer: {" + k + ": [1, 0, 1]}", "observer." + k + "[1]: must be > 0");
    expectConfigError("observer: {" + k + ": [1, 1, -1]}", "observer." + k + "[2]: must be > 0");
    expectConfigError("observer: {" + k + ": [1, 1]}", "observer." + k);
    expectConfigError("observer: {" + k + ": [1, .inf, 1]}", "observer." + k);
  }
  expectConfigError("observer: {max_gap_s: 0}", "observer.max_gap_s: must be > 0");
  expectConfigError("observer: {max_gap_s: 1.5}", "observer.max_gap_s: must be in");
  expectConfigError("observer: {enabled: maybe}", "observer.enabled");
  const std::string te = "observer.thrust_effectiveness_";
  expectConfigError("observer: {thrust_effectiveness_bandwidth_radps: -0.1}",
                    te + "bandwidth_radps: must be in");
  expectConfigError("observer: {thrust_effectiveness_bandwidth_radps: 6}",
                    te + "bandwidth_radps: must be in");
  expectConfigError("observer: {thrust_effectiveness_range: [0, 1.5]}",
                    te + "range[0]: must be > 0");
  expectConfigError("observer: {thrust_effectiveness_range: [1.1, 1.5]}",
                    te + "range[0]: must be in");
  expectConfigError("observer: {thrust_effectiveness_range: [0.5, 0.9]}",
                    te + "range[1]: must be in");
  expectConfigError("observer: {thrust_effectiveness_range: [0.5, 2.5]}",
                    te + "range[1]: must be in");
  expectConfigError("observer: {thrust_effectiveness_range: [0.5]}", te + "range");
  expectConfigError("observer: [1, 2]", "observer");
}

TEST(Settings, CostTargetKeysAreReadAndCheckedByName) {
  const NpeSettings s = parseSettings(
      "weights: {reference_feedforward: false, feedforward_accel_max_mps2: [2.5, 1.5]}\n"
      "intermediate: {thrust_tilt_compensation: false}",
      kConfigDir, "test.yaml");
  EXPECT_FALSE(s.weights.reference_feedforward);
  EXPECT_EQ(s.weights.feedforward_accel_max_mps2, Eigen::Vector2d(2.5, 1.5));
  EXPECT_FALSE(s.intermediate.thrust_tilt_compensation);
  const NpeSettings defaults;
  EXPECT_TRUE(defaults.weights.reference_feedforward);
  EXPECT_TRUE(defaults.intermediate.thrust_tilt_compensation);
  const std::string k = "weights.feedforward_accel_max_mps2";
  expectConfigError("weights: {feedforward_accel_max_mps2: [0, 1]}", k + "[0]: must be > 0");
  expectConfigError("weights: {feedforward_accel_max_mps2: [1, -1]}", k + "[1]: must be > 0");
  expectConfigError("weights: {feedforward_accel_max_mps2: [1]}", k);
  expectConfigError("weights: {reference_feedforward: sometimes}", "weights.reference_feedforward");
  expectConfigError("intermediate: {thrust_tilt_compensation: 2}",
                    "intermediate.thrust_tilt_compensation");
}

TEST(Settings, DragAndNewtonStepKeysAreReadAndCheckedByName) {
  const NpeSettings s =
      parseSettings("model: {drag_nspm: [0.2, 0.3, 0.0]}\nvalidity: {newton_step: false}",
                    kConfigDir, "test.yaml");
  EXPECT_EQ(s.model.drag_nspm, Eigen::Vector3d(0.2, 0.3, 0.0));
  EXPECT_FALSE(s.validity.newton_step);
  const NpeSettings shipped = loadSettings(kConfigDir + "/npe.yaml");
  EXPECT_EQ(shipped.model.drag_nspm, Eigen::Vector3d::Constant(0.1));
  EXPECT_TRUE(shipped.validity.newton_step);
  EXPECT_EQ(shipped.weights.feedforward_accel_max_mps2, Eigen::Vector2d(6.0, 3.0));
  expectConfigError("model: {drag_nspm: [0.1, -0.1, 0.1]}", "model.drag_nspm[1]");
  expectConfigError("model: {drag_nspm: [0.1, 0.1]}", "model.drag_nspm");
  expectConfigError("validity: {newton_step: maybe}", "validity.newton_step");
}

TEST(Settings, ObserverUnknownKeyIsRefused) {
  expectConfigError("observer: {bandwidth_radps: 2.5}", "observer.bandwidth_radps");
  expectConfigError("observer: {enabled: true, force_max: [1, 1, 1]}", "observer.force_max");
}

TEST(Settings, MissingOrBadUrdfIsAClearError) {
  expectConfigError("model: {urdf: does_not_exist.urdf}", "cannot open URDF");
  const std::string urdf = readFile(kConfigDir + "/quadrotor.urdf");
  ASSERT_FALSE(urdf.empty());
  auto with = [&](const std::string& from, const std::string& to) {
    std::string u = urdf;
    const auto pos = u.find(from);
    EXPECT_NE(pos, std::string::npos) << from;
    u.replace(pos, from.size(), to);
    return u;
  };
  auto expectVehicleError = [](const std::string& xml, const std::string& needle) {
    try {
      parseVehicleUrdf(xml, "q.urdf");
      FAIL() << "no error, expected " << needle;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  EXPECT_NO_THROW(parseVehicleUrdf(urdf, "q.urdf"));
  expectVehicleError(with("<mass value=\"0.68\"/>", "<mass value=\"0.0\"/>"), "mass must be > 0");
  expectVehicleError(with("<mass value=\"0.68\"/>", "<mass value=\"-1\"/>"), "mass must be > 0");
  expectVehicleError(with("izz=\"0.012\"", "izz=\"-0.012\""), "positive definite");
  {
    // Rename rotor_2 (link and the joint's child) so that link rotor_2 is missing.
    std::string u = with("<link name=\"rotor_2\">", "<link name=\"rotor_9\">");
    const auto pos = u.find("<child link=\"rotor_2\"/>");
    ASSERT_NE(pos, std::string::npos);
    u.replace(pos, 24, "<child link=\"rotor_9\"/>");
    expectVehicleError(u, "missing link 'rotor_2'");
  }
  expectVehicleError("<robot", "not a valid URDF");
}

TEST(Settings, AllocationMatrixMapsRotorThrustsToWrench) {
  const NpeSettings s = loadSettings(kConfigDir + "/npe.yaml");
  const Eigen::Matrix4d m = allocationMatrix(s.vehicle);
  // Equal thrusts: pure collective thrust, no moment.
  const Eigen::Vector4d w = m * Eigen::Vector4d::Constant(1.5);
  EXPECT_NEAR(w[0], 6.0, 1e-12);
  EXPECT_NEAR(w.tail<3>().norm(), 0.0, 1e-12);
  // Left rotor (+y) alone: positive roll moment 0.17 f; clockwise spin: +kappa f about z.
  const Eigen::Vector4d left = m * Eigen::Vector4d(0, 1, 0, 0);
  EXPECT_NEAR(left[1], 0.17, 1e-12);
  EXPECT_NEAR(left[2], 0.0, 1e-12);
  EXPECT_NEAR(left[3], 0.016, 1e-12);
  // Front rotor (+x): negative pitch moment.
  EXPECT_NEAR((m * Eigen::Vector4d(1, 0, 0, 0))[2], -0.17, 1e-12);
}

// ---------------------------------------------------------------------------------------
// Reading files (file_util.h): only regular files of bounded size
// ---------------------------------------------------------------------------------------

// A scratch folder holding a subfolder and a FIFO, each with a .yaml name, and the three
// paths that are not regular files with the type the reason must name.
class FileReadingTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_EQ(::mkdir(folder_.c_str(), 0755), 0);
    ASSERT_EQ(::mkfifo(fifo_.c_str(), 0644), 0);
  }

  test::ScratchDir dir_;
  const std::string folder_ = dir_ / "folder.yaml";
  const std::string fifo_ = dir_ / "fifo.yaml";
  const std::vector<std::pair<std::string, std::string>> not_regular_ = {
      {"/dev/zero", "character device"}, {folder_, "directory"}, {fifo_, "FIFO"}};
};

// What loadSettings(path) throws, from a child process (see test::inChild).
std::string settingsError(const std::string& path) {
  return test::inChild([&] {
    try {
      loadSettings(path);
      return std::string("loaded");
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
  });
}

TEST_F(FileReadingTest, SettingsFileMustBeARegularFile) {
  for (const auto& [path, type] : not_regular_) {
    const std::string msg = settingsError(path);
    EXPECT_EQ(msg, path + ": not a regular file (" + type + ")");
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
  const std::string missing = dir_ / "missing.yaml";
  EXPECT_EQ(settingsError(missing), missing + ": cannot open file (No such file or directory)");
}

TEST_F(FileReadingTest, UrdfPathMustBeARegularFile) {
  for (const auto& [path, type] : not_regular_) {
    const std::string yaml = dir_ / "settings.yaml";
    test::writeFile(yaml, "model: {urdf: " + path + "}\n");
    const std::string msg = settingsError(yaml);
    EXPECT_EQ(msg, yaml + ": model.urdf: " + path + ": not a regular file (" + type + ")");
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
}

TEST_F(FileReadingTest, YamlLoaderOfScenariosRefusesFilesThatAreNotRegular) {
  for (const auto& [path, type] : not_regular_) {
    const std::string msg = test::inChild([&] {
      try {
        yaml::loadFile(path);
        return std::string("loaded");
      } catch (const ConfigError& e) {
        return std::string(e.what());
      }
    });
    EXPECT_EQ(msg, path + ": not a regular file (" + type + ")");
  }
}

TEST_F(FileReadingTest, QpFileMustBeARegularFile) {
  for (const auto& [path, type] : not_regular_) {
    const std::string msg = test::inChild([&] {
      try {
        readQpFile(path);
        return std::string("loaded");
      } catch (const std::runtime_error& e) {
        return std::string(e.what());
      }
    });
    EXPECT_EQ(msg, path + ":0: not a regular file (" + type + ")");
  }
}

TEST_F(FileReadingTest, OversizeFilesAreRefusedBeforeReading) {
  // Sparse files: the size is what stat() reports, no disk space is used.
  const std::string big = dir_ / "big.yaml";
  test::writeFile(big, "{}\n");
  ASSERT_EQ(::truncate(big.c_str(), (16 << 20) + 1), 0);
  EXPECT_EQ(settingsError(big), big + ": too large (16777217 bytes, limit 16777216)");
  // A file of exactly the limit is read whole.
  ASSERT_EQ(::truncate(big.c_str(), 16 << 20), 0);
  std::string text, why;
  EXPECT_TRUE(readRegularFile(big, 16 << 20, &text, &why)) << why;
  EXPECT_EQ(text.size(), 16u << 20);
  EXPECT_EQ(text.substr(0, 3), "{}\n");

  const std::string urdf = dir_ / "big.urdf";
  test::writeFile(urdf, "");
  ASSERT_EQ(::truncate(urdf.c_str(), 1ll << 36), 0);  // 64 GiB
  const std::string yaml = dir_ / "settings.yaml";
  test::writeFile(yaml, "model: {urdf: big.urdf}\n");
  EXPECT_EQ(settingsError(yaml),
            yaml + ": model.urdf: " + urdf + ": too large (68719476736 bytes, limit 16777216)");
}

TEST_F(FileReadingTest, RegularFilesStillLoad) {
  // The shipped settings read through the same path, and a symlink to a file is followed.
  const std::string link = dir_ / "link.yaml";
  test::writeFile(dir_ / "quadrotor.urdf", readFile(kConfigDir + "/quadrotor.urdf"));
  test::writeFile(dir_ / "real.yaml", readFile(kConfigDir + "/npe.yaml"));
  ASSERT_EQ(::symlink((dir_ / "real.yaml").c_str(), link.c_str()), 0);
  EXPECT_EQ(settingsError(link), "loaded");
  EXPECT_EQ(readQpFile(std::string(NPE_QP_TESTSET_DIR) + "/LIPMWALK0.qp").name, "LIPMWALK0");
}

}  // namespace
}  // namespace npe
