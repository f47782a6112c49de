// npe_replay: a bag of an npe_controller flight replayed through the node's own path (the
// InputGate's checks, the Supervisor, the controller factory) at the recorded tick times,
// without a ROS master; writes the commands it would have sent beside the recorded ones.
// Contract: doc/interfaces.md "npe_replay"; the engine: node/replay.h.
#include "npe_control/core/settings.h"
#include "npe_control/core/timing.h"
#include "npe_control/node/replay.h"

#include "tool_args.h"

#include <sys/stat.h>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

namespace npe {
namespace {

struct Args {
  std::string bag, config, out;
  ReplayOptions replay;
  ReplayTopics topics;
  bool quiet = false;
};

[[noreturn]] void usage(const std::string& error) {
  if (!error.empty()) std::fprintf(stderr, "npe_replay: %s\n", error.c_str());
  std::fprintf(stderr,
               "usage: npe_replay BAG [--config FILE] [--table-in FILE] [--out DIR]\n"
               "                  [--controller npe|lmpc|pd|nmpc] [--latency-ticks N]\n"
               "                  [--odometry-topic TOPIC] [--quiet]\n");
  std::exit(error.empty() ? 0 : 2);
}

Args parseArgs(int argc, char** argv) {
  Args a;
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    auto value = [&] { return optionValue(argc, argv, i, usage); };
    if (k == "--config")
      a.config = value();
    else if (k == "--table-in")
      a.replay.table_in = value();
    else if (k == "--out")
      a.out = value();
    else if (k == "--controller")
      a.replay.controller = value();
    else if (k == "--odometry-topic")
      a.topics.odometry = value();
    else if (k == "--latency-ticks") {
      const std::string v = value();
      char* end = nullptr;
      const double d = std::strtod(v.c_str(), &end);
      if (end == v.c_str() || *end != '\0' || !(d >= 0) || d != std::floor(d) || d > 1e6)
        usage("--latency-ticks must be an integer in [0, 1e6], got '" + v + "'");
      a.replay.latency_ticks = static_cast<int>(d);
    } else if (k == "--quiet")
      a.quiet = true;
    else if (k == "--help" || k == "-h")
      usage("");
    else if (!k.empty() && k[0] == '-')
      usage("unknown argument '" + k + "'");
    else if (a.bag.empty())
      a.bag = k;
    else
      usage("one bag only (got '" + a.bag + "' and '" + k + "')");
  }
  if (a.bag.empty()) usage("a bag is required");
  if (!a.replay.controller.empty() && !isControllerName(a.replay.controller))
    usage("--controller must be npe, lmpc, pd or nmpc (got '" + a.replay.controller + "')");
  if (a.out.empty()) {
    const std::string stem = a.bag.size() > 4 && a.bag.compare(a.bag.size() - 4, 4, ".bag") == 0
                                 ? a.bag.substr(0, a.bag.size() - 4)
                                 : a.bag;
    a.out = stem + "_replay";
  }
  return a;
}

std::string num(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.9g", v);
  return buf;
}

std::string axes(const Vector4& v) {
  return "{\"F\": " + num(v(0)) + ", \"tau_x\": " + num(v(1)) + ", \"tau_y\": " + num(v(2)) +
         ", \"tau_z\": " + num(v(3)) + "}";
}

std::string quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out + "\"";
}

bool makeDirectory(const std::string& path) {
  struct stat st;
  if (stat(path.c_str(), &st) == 0) return S_ISDIR(st.st_mode);
  return mkdir(path.c_str(), 0755) == 0;
}

// doc/interfaces.md "npe_replay": CSV columns (new ones only ever appended).
bool writeCsv(const std::string& path, const ReplayResult& r) {
  std::ofstream f(path);
  if (!f) return false;
  f << "t,mode,controller_id,F,tau_x,tau_y,tau_z,recorded_mode,recorded_id,recorded_F,"
       "recorded_tau_x,recorded_tau_y,recorded_tau_z,query_ms,intermediate_ms,control_step_ms,"
       "job_posted,element_added,table_size,odometry_matched,px,py,pz,ref_px,ref_py,ref_pz,"
       "stamp,d_fx,d_fy,d_fz,d_tx,d_ty,d_tz,recorded_d_fx,recorded_d_fy,recorded_d_fz,"
       "recorded_d_tx,recorded_d_ty,recorded_d_tz\n";
  f.precision(9);
  for (const ReplayedTick& t : r.ticks) {
    const RecordedTick& k = t.recorded;
    f << t.t_s << ',' << static_cast<int>(t.mode) << ',' << t.id;
    for (int i = 0; i < 4; ++i) f << ',' << t.u(i);
    if (k.has_status)
      f << ',' << k.mode << ',' << k.id;
    else
      f << ",nan,nan";
    for (int i = 0; i < 4; ++i) {
      if (k.has_command)
        f << ',' << k.u(i);
      else
        f << ",nan";
    }
    f << ',' << t.query_ms << ',' << t.intermediate_ms << ',' << t.control_step_ms << ','
      << t.job_posted << ',' << t.element_added << ',' << t.table_size << ',' << t.odometry_matched;
    for (int i = 0; i < 3; ++i) f << ',' << t.position(i);
    for (int i = 0; i < 3; ++i) f << ',' << t.reference(i);
    f.precision(19);  // a ROS time to the nanosecond
    f << ',' << k.stamp_s;
    f.precision(9);
    for (int i = 0; i < kNd; ++i) f << ',' << t.d(i);
    for (int i = 0; i < kNd; ++i) {
      if (k.has_status)
        f << ',' << k.d(i);
      else
        f << ",nan";
    }
    f << '\n';
  }
  return static_cast<bool>(f);
}

std::string timingJson(const TimingStats& t) {
  if (t.count() == 0) return "null";
  const TimingSummary s = t.summary();
  return "{\"count\": " + std::to_string(s.count) + ", \"mean\": " + num(s.mean) +
         ", \"p99\": " + num(s.p99) + ", \"max\": " + num(s.max) + "}";
}

int run(const Args& args) {
  const NpeSettings settings =
      loadSettings(args.config.empty() ? defaultConfigPath() : args.config);
  const RecordedFlight flight = readFlight(args.bag, args.topics);
  if (!args.quiet)
    std::fprintf(stderr,
                 "npe_replay: %s: %zu odometry, %zu reference messages, %zu ticks (from %s)%s\n",
                 args.bag.c_str(), flight.odometry.size(), flight.references.size(),
                 flight.ticks.size(), flight.tick_source.c_str(),
                 flight.status_ignored > 0 ? "; npe/status of another definition ignored" : "");
  bool reference_moves = false;
  for (const RecordedTick& k : flight.ticks)
    reference_moves |= k.has_status && (k.reference - flight.ticks.front().reference).norm() > 1e-6;
  if (flight.references.empty() && reference_moves)
    std::fprintf(stderr,
                 "npe_replay: warning: the bag has no %s or %s messages but the recorded ticks "
                 "flew a moving reference (npe/status): record them to replay this flight\n",
                 args.topics.reference.c_str(), args.topics.setpoint.c_str());
  if (flight.starts_mid_flight)
    std::fprintf(stderr,
                 "npe_replay: warning: the bag starts after the controller had flown (its first "
                 "npe/status is tick %ld): its table and disturbance estimate then are not in the "
                 "bag; the replay starts from %s and a zero estimate\n",
                 flight.ticks.front().number,
                 args.replay.table_in.empty() ? "an empty table" : "--table-in");
  const ReplayResult result = replayFlight(flight, settings, args.replay);
  const ReplayComparison c = compareReplay(result);

  if (!makeDirectory(args.out)) {
    std::fprintf(stderr, "npe_replay: %s: cannot create the folder\n", args.out.c_str());
    return 3;
  }
  const std::string csv = args.out + "/replay.csv", json = args.out + "/summary.json";
  if (!writeCsv(csv, result)) {
    std::fprintf(stderr, "npe_replay: %s: cannot write\n", csv.c_str());
    return 3;
  }
  TimingStats step;
  for (const ReplayedTick& t : result.ticks)
    if (t.mode == ControlMode::kControl) step.record(t.control_step_ms);
  long flying = 0;  // recorded ticks in control mode (npe/status), else replayed ones
  for (const ReplayedTick& t : result.ticks)
    flying += (t.recorded.has_status ? t.recorded.mode == static_cast<int>(ControlMode::kControl)
                                     : t.mode == ControlMode::kControl)
                  ? 1
                  : 0;
  int lat_max = 0;
  for (int l : flight.job_latency_ticks) lat_max = std::max(lat_max, l);

  std::ostringstream j;
  j << "{\"bag\": " << quote(args.bag) << ", \"controller\": " << quote(result.controller)
    << ", \"ticks\": " << result.ticks.size() << ", \"tick_source\": " << quote(flight.tick_source)
    << ", \"starts_mid_flight\": " << (flight.starts_mid_flight ? "true" : "false")
    << ",\n \"recorded_flying_ticks\": " << flying
    << ", \"odometry_matched_ticks\": " << result.odometry_matched
    << ", \"odometry_made_ticks\": " << result.odometry_made
    << ", \"rate_hz\": " << num(result.rate_hz)
    << ", \"reference_matched_ticks\": " << result.reference_matched << ", \"latency_ticks\": "
    << (result.latency_ticks < 0 ? std::string("\"recorded\"")
                                 : std::to_string(result.latency_ticks))
    << ", \"median_latency_ticks\": " << result.median_latency_ticks
    << ", \"jobs_at_recorded_latency\": " << result.jobs_at_recorded_latency
    << ", \"jobs_at_median_latency\": " << result.jobs_at_median_latency
    << ", \"recorded_jobs\": " << flight.job_latency_ticks.size()
    << ", \"recorded_latency_ticks_max\": " << lat_max << ",\n \"compared_ticks\": " << c.ticks
    << ", \"identical_ticks\": " << c.identical
    << ", \"same_id_ticks\": " << (c.same_id < 0 ? std::string("null") : std::to_string(c.same_id))
    << ",\n \"rms_difference\": " << axes(c.rms_difference)
    << ",\n \"max_difference\": " << axes(c.max_difference)
    << ",\n \"rms_difference_same_id\": " << axes(c.rms_same_id)
    << ",\n \"rms_difference_other_id\": " << axes(c.rms_other_id)
    << ",\n \"rms_recorded\": " << axes(c.rms_recorded)
    << ",\n \"table\": {\"size_start\": " << result.table_size_start
    << ", \"size_end\": " << result.table_size_end
    << ", \"elements_added\": " << result.elements_added
    << ", \"nlp_solves\": " << result.nlp_solves
    << "},\n \"timing_ms\": {\"control_step\": " << timingJson(step)
    << "},\n \"csv\": " << quote(csv) << "}\n";
  std::ofstream f(json);
  if (!(f << j.str())) {
    std::fprintf(stderr, "npe_replay: %s: cannot write\n", json.c_str());
    return 3;
  }
  std::fputs(j.str().c_str(), stdout);
  return 0;
}

}  // namespace
}  // namespace npe

int main(int argc, char** argv) {
  const npe::Args args = npe::parseArgs(argc, argv);
  try {
    return npe::run(args);
  } catch (const std::exception& e) {
    // Bad bag, settings, table: one line, exit 2.
    std::string msg = e.what();
    for (char& c : msg)
      if (c == '\n') c = ' ';
    std::fprintf(stderr, "npe_replay: %s\n", msg.c_str());
    return 2;
  }
}
