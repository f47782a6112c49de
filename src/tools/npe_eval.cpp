// npe_eval: one closed-loop flight of a controller on the Simbody plant, faster than real
// time, deterministic for a seed (for npe, up to the measured worker latency unless
// --latency-ticks is given). Each tick goes through the node's Supervisor (observer,
// reference samples, the Controller) on always-fresh odometry. Contract:
// doc/interfaces.md "npe_eval".
#include "npe_control/core/controller.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/supervisor.h"
#include "npe_control/core/table_tools.h"
#include "npe_control/core/timing.h"
#include "npe_control/sim/flight_metrics.h"
#include "npe_control/sim/odometry_delay.h"
#include "npe_control/sim/quadrotor_plant.h"
#include "npe_control/sim/scenario.h"

#include "tool_args.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <string>

namespace npe {
namespace {

constexpr double kControlDt = 0.005;      // 200 Hz
constexpr double kDivergedErrorM = 10.0;  // position error that ends a run as diverged

struct Args {
  std::string scenario, controller, config, table_in, table_out, csv, json, record_queries;
  long seed = 0;
  int latency_ticks = -1;
  double duration = -1.0;
  bool quiet = false;
  bool compensate_delay = true;
};

[[noreturn]] void usage(const std::string& error) {
  if (!error.empty()) std::fprintf(stderr, "npe_eval: %s\n", error.c_str());
  std::fprintf(stderr,
               "usage: npe_eval --scenario FILE.yaml --controller npe|lmpc|pd|nmpc\n"
               "                [--config FILE.yaml] [--table-in FILE] [--table-out FILE]\n"
               "                [--record-queries FILE]\n"
               "                [--seed N] [--csv FILE] [--json FILE] [--quiet]\n"
               "                [--duration S] [--latency-ticks N] [--no-delay-compensation]\n");
  std::exit(error.empty() ? 0 : 2);
}

Args parseArgs(int argc, char** argv) {
  Args a;
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    auto value = [&] { return optionValue(argc, argv, i, usage); };
    auto number = [&](const std::string& v) {
      char* end = nullptr;
      const double d = std::strtod(v.c_str(), &end);
      if (end == v.c_str() || *end != '\0' || !std::isfinite(d)) usage(k + ": not a number: " + v);
      return d;
    };
    if (k == "--scenario")
      a.scenario = value();
    else if (k == "--controller")
      a.controller = value();
    else if (k == "--config")
      a.config = value();
    else if (k == "--table-in")
      a.table_in = value();
    else if (k == "--table-out")
      a.table_out = value();
    else if (k == "--record-queries")
      a.record_queries = value();
    else if (k == "--csv")
      a.csv = value();
    else if (k == "--json")
      a.json = value();
    else if (k == "--quiet")
      a.quiet = true;
    else if (k == "--no-delay-compensation")
      a.compensate_delay = false;
    else if (k == "--seed") {
      const double d = number(value());
      if (d < 0 || d != std::floor(d)) usage("--seed must be a non-negative integer");
      a.seed = static_cast<long>(d);
    } else if (k == "--latency-ticks") {
      const double d = number(value());
      if (d < 0 || d != std::floor(d)) usage("--latency-ticks must be a non-negative integer");
      a.latency_ticks = static_cast<int>(d);
    } else if (k == "--duration") {
      a.duration = number(value());
      if (!(a.duration > 0)) usage("--duration must be > 0");
    } else if (k == "--help" || k == "-h")
      usage("");
    else
      usage("unknown argument '" + k + "'");
  }
  if (a.scenario.empty()) usage("--scenario is required");
  if (!isControllerName(a.controller))
    usage("--controller must be npe, lmpc, pd or nmpc (got '" + a.controller + "')");
  if (a.controller != "npe" &&
      (!a.table_in.empty() || !a.table_out.empty() || !a.record_queries.empty()))
    usage("--table-in/--table-out/--record-queries only apply to --controller npe");
  return a;
}

std::string num(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.9g", v);
  return buf;
}

std::string timingJson(const TimingStats* t) {
  if (!t || t->count() == 0) return "null";
  const TimingSummary s = t->summary();
  std::ostringstream o;
  o << "{\"count\": " << s.count << ", \"mean\": " << num(s.mean) << ", \"std\": " << num(s.std)
    << ", \"p50\": " << num(s.p50) << ", \"p99\": " << num(s.p99) << ", \"max\": " << num(s.max)
    << "}";
  return o.str();
}

std::string quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out + "\"";
}

// The controller with every query it makes to its table recorded (--record-queries): the
// state, references and disturbance estimate of each step(), which NPE's scheduler queries
// its table with, and the element that flew the step (0: the intermediate controller).
class RecordingController final : public Controller {
 public:
  RecordingController(std::unique_ptr<Controller> inner, std::vector<TableQuery>* log)
      : inner_(std::move(inner)), log_(log) {
    scheduler_ = inner_->scheduler();
  }
  const char* name() const override { return inner_->name(); }
  void step(const Vector12& x0, const Eigen::Ref<const Eigen::VectorXd>& refs, double t_s,
            const Vector6& d, ControlReport& out) override {
    TableQuery q;
    q.t_s = t_s;
    q.x0 = x0;
    q.refs = refs;
    q.d = d;
    inner_->step(x0, refs, t_s, d, out);
    q.flown_by = out.controller_id > 0 ? static_cast<std::uint32_t>(out.controller_id) : 0u;
    log_->push_back(std::move(q));
  }
  bool plannedInputs(Eigen::Ref<Eigen::VectorXd> U) const override {
    return inner_->plannedInputs(U);
  }

 private:
  std::unique_ptr<Controller> inner_;
  std::vector<TableQuery>* log_;
};

int run(const Args& args) {
  const Scenario scenario = loadScenario(args.scenario);
  const NpeSettings settings =
      loadSettings(args.config.empty() ? defaultConfigPath() : args.config);
  const double duration = args.duration > 0 ? args.duration : scenario.duration_s;
  const MpcProblem problem(settings, settings.model.horizon);

  // The controller under test, behind the observer and the reference sampling of the node.
  SchedulerOptions opt;
  opt.mode = WorkerMode::kDeterministic;
  opt.control_dt_s = kControlDt;
  opt.deliver_after_ticks = args.latency_ticks;
  SupervisorSettings supervision;
  supervision.compensate_odometry_delay = args.compensate_delay;
  std::vector<TableQuery> queries;
  std::unique_ptr<Controller> controller = makeController(args.controller, settings, opt);
  if (!args.record_queries.empty()) {
    queries.reserve(static_cast<std::size_t>(
        std::llround((args.duration > 0 ? args.duration : scenario.duration_s) / kControlDt) + 1));
    controller = std::make_unique<RecordingController>(std::move(controller), &queries);
  }
  Supervisor supervisor(std::move(controller), settings, supervision);
  NpeScheduler* npe = supervisor.controller().scheduler();
  std::uint64_t flown_from = 0;  // the query log names the table the flight started from
  if (npe && !args.table_in.empty()) {
    std::string error;
    if (!npe->loadTable(args.table_in, &error, &flown_from)) {
      std::fprintf(stderr, "npe_eval: %s\n", error.c_str());
      return 2;
    }
  }
  TimingStats control_step, nlp_times;

  QuadrotorPlant plant(settings.vehicle, scenario.sim, static_cast<std::uint64_t>(args.seed));
  OdometryDelayLine delay_line(scenario.sim.odometry_delay_s, kControlDt);
  plant.resetToStart(scenario);

  std::ofstream csv;
  if (!args.csv.empty()) {
    csv.open(args.csv);
    if (!csv) {
      std::fprintf(stderr, "npe_eval: %s: cannot write CSV\n", args.csv.c_str());
      return 2;
    }
    csv << "t,px,py,pz,vx,vy,vz,roll,pitch,yaw,wx,wy,wz,ref_px,ref_py,ref_pz,ref_vx,ref_vy,"
           "ref_vz,ref_yaw,F,tau_x,tau_y,tau_z,controller_id,query_ms,intermediate_ms,"
           "control_step_ms,d_fx,d_fy,d_fz,d_tx,d_ty,d_tz,thrust_effectiveness\n";
    csv.precision(9);
  }

  SteadyStateMeter steady(4.0, 2.0,
                          0.25);  // a hold ends 0.25 s early: the horizon sees the next step
  const DisturbanceObserver& observer = supervisor.observer();

  const long ticks = static_cast<long>(std::llround(duration / kControlDt));
  double err2 = 0.0, verr2 = 0.0, max_err = 0.0, max_roll = 0.0, max_pitch = 0.0;
  double viol_v = 0.0, viol_att = 0.0, viol_u = 0.0;
  bool diverged = false;
  long done = 0;
  std::map<int, long> usage;
  const auto wall_start = std::chrono::steady_clock::now();
  int progress_step = 1;
  for (long i = 0; i < ticks; ++i) {
    const double t = i * kControlDt;
    // Measured every tick, received sim.odometry_delay_s later (none before the first).
    OdometryInput odometry;
    delay_line.push(t, plant.odometry());
    double measured_s = 0.0;
    odometry.have_good = delay_line.output(t, &measured_s, &odometry.x);
    odometry.received_s = t;
    odometry.delay_s = t - measured_s;
    const TickResult& tick = supervisor.tick(t, t, odometry, &scenario.reference);
    const ControlReport& r = tick.control;
    const Vector4 u = tick.u;
    const Vector6& d = tick.d;
    if (npe)
      ++usage[r.controller_id];
    else
      control_step.record(r.control_step_ms);
    if (r.nlp_solved) nlp_times.record(r.nlp_ms);
    plant.step(u, kControlDt);
    ++done;

    // Metrics on the true state against the reference at the new time.
    const Vector12 x = plant.state();
    const ReferencePoint ref = scenario.reference.sample(t + kControlDt);
    if (!x.allFinite() || plant.failed()) {
      diverged = true;
      break;
    }
    const double e = (x.segment<3>(kPx) - ref.position_m).norm();
    steady.add(t + kControlDt, ref.position_m, ref.yaw_rad, x.segment<3>(kPx));
    err2 += e * e;
    verr2 += (x.segment<3>(kVx) - ref.velocity_mps).squaredNorm();
    max_err = std::max(max_err, e);
    max_roll = std::max(max_roll, std::fabs(x[kRoll]));
    max_pitch = std::max(max_pitch, std::fabs(x[kPitch]));
    for (int a = 0; a < 3; ++a)
      viol_v = std::max(viol_v, std::fabs(x[kVx + a]) - settings.bounds.velocity_max_mps[a]);
    viol_att = std::max({viol_att, std::fabs(x[kRoll]) - settings.bounds.roll_max_rad,
                         std::fabs(x[kPitch]) - settings.bounds.pitch_max_rad});
    const Vector4 applied = plant.appliedWrench();
    for (int a = 0; a < 4; ++a)
      viol_u = std::max({viol_u, applied[a] - problem.uMax()[a], problem.uMin()[a] - applied[a]});
    if (csv.is_open()) {
      csv << t + kControlDt;
      for (int j = 0; j < 12; ++j) csv << ',' << x[j];
      csv << ',' << ref.position_m.x() << ',' << ref.position_m.y() << ',' << ref.position_m.z()
          << ',' << ref.velocity_mps.x() << ',' << ref.velocity_mps.y() << ','
          << ref.velocity_mps.z() << ',' << ref.yaw_rad;
      for (int j = 0; j < 4; ++j) csv << ',' << u[j];
      // controller_id: 0 for the baselines (doc/interfaces.md "CSV columns").
      csv << ',' << std::max(r.controller_id, 0) << ',' << r.query_ms << ',' << r.intermediate_ms
          << ',' << r.control_step_ms;
      for (int j = 0; j < kNd; ++j) csv << ',' << d[j];
      csv << ',' << tick.thrust_effectiveness << '\n';
    }
    if (e > kDivergedErrorM) {
      diverged = true;
      break;
    }
    if (!args.quiet && t + kControlDt >= duration * progress_step / 10.0) {
      ++progress_step;
      std::fprintf(stderr, "npe_eval: %s t = %.1f / %.1f s", args.controller.c_str(),
                   t + kControlDt, duration);
      if (npe)
        std::fprintf(stderr, ", table %d, NLP solves %ld, intermediate %.1f %%",
                     npe->table().size(), npe->counters().nlp_solves,
                     100.0 * npe->counters().intermediate_ticks / npe->counters().ticks);
      std::fprintf(stderr, "\n");
    }
  }
  const double wall_s = elapsedMs(wall_start) * 1e-3;
  steady.finish();
  const double n = std::max<long>(done, 1);

  if (npe && !args.table_out.empty()) {
    std::string error;
    if (!npe->saveTable(args.table_out, &error)) {
      std::fprintf(stderr, "npe_eval: %s\n", error.c_str());
      return 3;
    }
  }

  if (!args.record_queries.empty()) {
    std::string error;
    if (!saveQueryLog(args.record_queries, queries, problem, &error, flown_from)) {
      std::fprintf(stderr, "npe_eval: %s\n", error.c_str());
      return 3;
    }
  }

  std::ostringstream j;
  j << "{\"scenario\": " << quote(scenario.name) << ", \"controller\": " << quote(args.controller)
    << ", \"seed\": " << args.seed << ", \"sim_time_s\": " << num(done * kControlDt)
    << ", \"ticks\": " << done << ", \"diverged\": " << (diverged ? "true" : "false")
    << ", \"wall_time_s\": " << num(wall_s)
    << ", \"realtime_factor\": " << num(done * kControlDt / std::max(wall_s, 1e-9)) << ",\n"
    << " \"tracking\": {\"rms_position_m\": " << num(std::sqrt(err2 / n))
    << ", \"max_position_m\": " << num(max_err)
    << ", \"rms_velocity_mps\": " << num(std::sqrt(verr2 / n)) << "},\n"
    << " \"steady_state\": {\"holds\": " << steady.holds().size()
    << ", \"max_m\": " << num(steady.maxError()) << ", \"mean_m\": " << num(steady.meanError())
    << "},\n \"observer\": {\"enabled\": " << (observer.enabled() ? "true" : "false")
    << ", \"force_n\": [" << num(observer.force().x()) << ", " << num(observer.force().y()) << ", "
    << num(observer.force().z()) << "], \"torque_nm\": [" << num(observer.torque().x()) << ", "
    << num(observer.torque().y()) << ", " << num(observer.torque().z())
    << "], \"thrust_effectiveness\": " << num(observer.thrustEffectiveness())
    << ", \"rejections\": " << observer.rejectionsTotal() << "},\n"
    << " \"attitude\": {\"max_roll_rad\": " << num(max_roll)
    << ", \"max_pitch_rad\": " << num(max_pitch) << "},\n"
    << " \"constraints\": {\"max_violation\": {\"velocity\": " << num(std::max(0.0, viol_v))
    << ", \"attitude\": " << num(std::max(0.0, viol_att))
    << ", \"input\": " << num(std::max(0.0, viol_u)) << "}},\n";
  const SchedulerTimings* st = npe ? &npe->timings() : nullptr;
  j << " \"timing_ms\": {\"query\": " << timingJson(st ? &st->query : nullptr)
    << ",\n   \"intermediate\": " << timingJson(st ? &st->intermediate : nullptr)
    << ",\n   \"nlp\": " << timingJson(st ? &st->nlp : &nlp_times)
    << ",\n   \"local_qp\": " << timingJson(st ? &st->local_qp : nullptr)
    << ",\n   \"add_element\": " << timingJson(st ? &st->add_element : nullptr)
    << ",\n   \"control_step\": " << timingJson(st ? &st->control_step : &control_step) << "},\n";
  if (npe) {
    const SchedulerCounters& c = npe->counters();
    j << " \"table\": {\"size_final\": " << npe->table().size()
      << ", \"nlp_solves\": " << c.nlp_solves << ", \"elements_added\": " << c.elements_added
      << ", \"evictions\": " << c.evictions << ", \"table_ticks\": " << c.table_ticks
      << ", \"intermediate_ticks\": " << c.intermediate_ticks
      << ", \"intermediate_fraction\": " << num(static_cast<double>(c.intermediate_ticks) / n)
      << ", \"local_intermediate_ticks\": " << c.local_ticks << ", \"near_ticks\": " << c.near_ticks
      << ", \"successor_ticks\": " << c.successor_ticks << ", \"nlp_failures\": " << c.nlp_failures
      << ", \"build_failures\": " << c.build_failures << ", \"refinements\": " << c.refinements
      << ", \"backfills\": " << c.backfills << ", \"region_elements\": " << c.region_elements
      << ", \"region_attempts\": " << c.region_attempts
      << ", \"examined_per_tick\": " << num(static_cast<double>(c.examined) / c.ticks)
      << ", \"linear_checks_per_tick\": " << num(static_cast<double>(c.linear_checks) / c.ticks)
      << ", \"nonlinear_checks_per_tick\": "
      << num(static_cast<double>(c.nonlinear_checks) / c.ticks)
      << ", \"max_nonlinear_checks\": " << c.max_nonlinear_checks << "},\n \"usage_s\": {";
    bool first = true;
    for (const auto& kv : usage) {
      j << (first ? "" : ", ") << "\"" << kv.first << "\": " << num(kv.second * kControlDt);
      first = false;
    }
    j << "}}\n";
  } else {
    j << " \"table\": {\"size_final\": null, \"nlp_solves\": "
      << (args.controller == "nmpc" ? std::to_string(nlp_times.count()) : std::string("null"))
      << ", \"elements_added\": null, \"evictions\": null, \"table_ticks\": null, "
         "\"intermediate_ticks\": null, \"intermediate_fraction\": null, "
         "\"local_intermediate_ticks\": null, \"near_ticks\": null, "
         "\"successor_ticks\": null, \"nlp_failures\": null, "
         "\"build_failures\": null, \"refinements\": null, \"backfills\": null, "
         "\"region_elements\": null, \"region_attempts\": null, "
         "\"examined_per_tick\": null, \"linear_checks_per_tick\": null, "
         "\"nonlinear_checks_per_tick\": null, \"max_nonlinear_checks\": null},\n"
      << " \"usage_s\": null}\n";
  }
  if (!args.json.empty()) {
    std::ofstream f(args.json);
    if (!f) {
      std::fprintf(stderr, "npe_eval: %s: cannot write JSON\n", args.json.c_str());
      return 3;
    }
    f << j.str();
  } else {
    std::fputs(j.str().c_str(), stdout);
  }
  return 0;
}

}  // namespace
}  // namespace npe

int main(int argc, char** argv) {
  const npe::Args args = npe::parseArgs(argc, argv);
  try {
    return npe::run(args);
  } catch (const std::exception& e) {
    // Setup errors (scenario, config, URDF): one line, non-zero.
    std::string msg = e.what();
    for (char& c : msg)
      if (c == '\n') c = ' ';
    std::fprintf(stderr, "npe_eval: %s\n", msg.c_str());
    return 2;
  }
}
