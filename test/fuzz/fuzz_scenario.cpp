// libFuzzer target: arbitrary text as a scenario file (loadScenario, through a temporary
// file as in real use) and as controller settings (parseSettings, as npe.yaml text). Both
// loaders promise to refuse bad input with npe::ConfigError and a one-line reason; any
// other exception, a crash, a hang or a leak is a bug. An accepted scenario must honour
// its documented ranges and give a finite reference at every time; accepted settings must
// pass validate() again and build the MPC problem and the disturbance observer. Built and
// run by scripts/fuzz.
#include "npe_control/core/disturbance_observer.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/settings.h"
#include "npe_control/sim/scenario.h"

#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <stdexcept>
#include <string>

namespace npe {
namespace {

#define FUZZ_CHECK(cond, msg)                                               \
  do {                                                                      \
    if (!(cond)) {                                                          \
      std::fprintf(stderr, "fuzz_scenario: %s failed: %s\n", #cond, (msg)); \
      std::abort();                                                         \
    }                                                                       \
  } while (0)

std::string tempPath() {
  const bool shm = ::access("/dev/shm", W_OK) == 0;
  const char* t = std::getenv("TMPDIR");
  const std::string dir = shm ? "/dev/shm" : (t && *t ? t : "/tmp");
  return dir + "/npe_fuzz_scenario." + std::to_string(::getpid()) + ".yaml";
}

const std::string& scenarioPath() {
  static const std::string* path = [] {
    auto* made = new std::string(tempPath());
    std::atexit([] { std::remove(scenarioPath().c_str()); });  // leave no file behind
    return made;
  }();
  return *path;
}

void checkOneLine(const std::string& what) {
  FUZZ_CHECK(!what.empty(), "empty ConfigError message");
  // yaml-cpp's own messages are one line; a newline would break the log format.
  FUZZ_CHECK(what.find_first_of("\n\r") == std::string::npos, what.c_str());
}

bool finitePoint(const ReferencePoint& r) {
  return r.position_m.allFinite() && r.velocity_mps.allFinite() && std::isfinite(r.yaw_rad);
}

void fuzzScenario(const std::string& text) {
  const std::string& path = scenarioPath();
  {
    std::ofstream f(path, std::ios::binary | std::ios::trunc);
    f.write(text.data(), static_cast<std::streamsize>(text.size()));
  }
  Scenario sc;
  try {
    sc = loadScenario(path);
  } catch (const ConfigError& e) {
    checkOneLine(e.what());
    return;
  }
  FUZZ_CHECK(!sc.name.empty(), "name");
  FUZZ_CHECK(std::isfinite(sc.duration_s) && sc.duration_s > 0.0, "duration");
  FUZZ_CHECK(sc.start_position_m.allFinite() && sc.start_position_m.z() >= 0.0, "start");
  FUZZ_CHECK(std::isfinite(sc.start_yaw_rad), "start.yaw");
  try {
    sc.sim.validate();
  } catch (const ConfigError& e) {
    FUZZ_CHECK(false, e.what());
  }
  FUZZ_CHECK(!std::isnan(sc.reference.naturalDuration()), "natural duration is NaN");
  // Sample before the start, across the flight and past its end.
  const double end = std::isfinite(sc.duration_s) ? sc.duration_s : 1.0;
  for (int i = -2; i <= 42; ++i) {
    const double t = end * i / 40.0;
    const ReferencePoint r = sc.reference.sample(t);
    FUZZ_CHECK(finitePoint(r), "accepted scenario gives a non-finite reference");
    FUZZ_CHECK(r.yaw_rad > -3.1415927 && r.yaw_rad <= 3.1415927, "yaw not wrapped");
  }
}

void fuzzSettings(const std::string& text) {
  // The URDF path comes from the text. A device or /proc file would block or never end:
  // that is the harness reading the machine, not a loader bug, so such inputs are skipped.
  for (const char* bad : {"/dev", "/proc", "/sys", "fd/"})
    if (text.find(bad) != std::string::npos) return;
  static const std::string base_dir = std::string(NPE_DEFAULT_CONFIG_DIR);
  NpeSettings s;
  try {
    s = parseSettings(text, base_dir, "fuzz.yaml");
  } catch (const ConfigError& e) {
    checkOneLine(e.what());
    return;
  }
  try {
    s.validate();
  } catch (const ConfigError& e) {
    FUZZ_CHECK(false, e.what());
  }
  const MpcProblem problem(s, s.model.horizon);
  FUZZ_CHECK(problem.UHover().allFinite(), "hover input");
  try {
    const DisturbanceObserver observer(s);
    FUZZ_CHECK(observer.estimate().isZero(0.0), "observer estimate not zero at start");
  } catch (const std::invalid_argument& e) {
    FUZZ_CHECK(false, e.what());  // validate() must refuse what the observer refuses
  }
}

}  // namespace
}  // namespace npe

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  npe::fuzzScenario(text);
  npe::fuzzSettings(text);
  return 0;
}
