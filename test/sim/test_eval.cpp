// npe_eval end to end: the tool as users and scripts call it (doc/interfaces.md "npe_eval"),
// on the shipped scenarios and the Simbody plant.
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

namespace {

const std::string kSource = NPE_SOURCE_DIR;
const std::string kEval = NPE_EVAL_BIN;
const std::string kTable = NPE_TABLE_BIN;

struct ToolRun {
  int exit_code = -1;
  std::string out;  // stdout and stderr
};

// A shell command's stdout (with its own redirections) and exit code.
ToolRun shell(const std::string& cmd) {
  ToolRun r;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  while (std::fgets(buf, sizeof(buf), p)) r.out += buf;
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

ToolRun run(const std::string& args) { return shell(kEval + " " + args + " 2>&1"); }

// The number after "key": in a JSON text (first occurrence); NaN if absent or null.
double jsonNumber(const std::string& json, const std::string& key) {
  const std::regex re("\"" + key + "\": (-?[0-9.eE+-]+)");
  std::smatch m;
  if (!std::regex_search(json, m, re)) return std::nan("");
  return std::stod(m[1]);
}

std::string readFile(const std::string& path) {
  std::ifstream f(path);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

std::string scenario(const std::string& name) {
  return kSource + "/config/scenarios/" + name + ".yaml";
}

TEST(Eval, NpeLearnsOnTakeoffLandAndReusesTheTable) {
  const std::string tmp = ::testing::TempDir();
  const std::string table = tmp + "eval_table.bin", csv = tmp + "eval.csv", json = tmp + "e.json";
  ToolRun r =
      run("--scenario " + scenario("takeoff_land") + " --controller npe --quiet --table-out " +
          table + " --csv " + csv + " --json " + json + " --latency-ticks 1");
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const std::string j = readFile(json);
  EXPECT_NE(j.find("\"diverged\": false"), std::string::npos) << j;
  EXPECT_EQ(jsonNumber(j, "ticks"), 20800);
  // Every element comes from an NLP or from a neighbouring region of an element's local QP.
  const double nlp = jsonNumber(j, "nlp_solves"), regions = jsonNumber(j, "region_elements");
  EXPECT_GE(nlp, 1);
  EXPECT_GT(nlp + regions, 5);
  EXPECT_LE(nlp, 80);
  EXPECT_EQ(jsonNumber(j, "size_final"), jsonNumber(j, "elements_added"));
  EXPECT_LT(jsonNumber(j, "rms_position_m"), 0.5);
  EXPECT_LT(jsonNumber(j, "velocity"), 0.1);  // motor lag: small violations only

  // Intermediate ticks per repetition (13 s each) fall: the table takes over.
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);  // header
  std::vector<int> per_rep(8, 0);
  while (std::getline(in, line)) {
    std::vector<std::string> cols;
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) cols.push_back(c);
    ASSERT_EQ(cols.size(), 35u);
    const int rep = std::min(7, static_cast<int>(std::stod(cols[0]) / 13.0));
    if (std::stoi(cols[24]) == 0) ++per_rep[rep];
  }
  EXPECT_GT(per_rep[0], 0);
  int later = 0;
  for (int i = 2; i < 8; ++i) later += per_rep[i];
  EXPECT_LE(later, per_rep[0] / 2) << "intermediate ticks of repetitions 3-8";

  // Started from the saved table: no intermediate tick, no NLP (the paper's Fig. 5).
  r = run("--scenario " + scenario("takeoff_land") + " --controller npe --quiet --table-in " +
          table + " --json " + json);
  ASSERT_EQ(r.exit_code, 0) << r.out;
  const std::string j2 = readFile(json);
  EXPECT_EQ(jsonNumber(j2, "intermediate_ticks"), 0);
  EXPECT_EQ(jsonNumber(j2, "nlp_solves"), 0);
  std::remove(table.c_str());
  std::remove(csv.c_str());
  std::remove(json.c_str());
}

TEST(Eval, BaselinesFlyTakeoffLandWithoutDiverging) {
  for (const std::string controller : {"lmpc", "pd", "nmpc"}) {
    SCOPED_TRACE(controller);
    // The ideal NMPC solves an NLP every tick: two repetitions keep the test short.
    const std::string duration = controller == "nmpc" ? " --duration 26" : "";
    const ToolRun r = run("--scenario " + scenario("takeoff_land") + " --controller " + controller +
                          " --quiet" + duration);
    ASSERT_EQ(r.exit_code, 0) << r.out;
    EXPECT_NE(r.out.find("\"diverged\": false"), std::string::npos) << r.out;
    EXPECT_LT(jsonNumber(r.out, "rms_position_m"), 0.6) << r.out;
    EXPECT_NE(r.out.find("\"intermediate_fraction\": null"), std::string::npos);
  }
}

// The shipped config with its observer switched off (same URDF), for the comparison below.
std::string configWithoutObserver() {
  std::string text = readFile(kSource + "/config/npe.yaml");
  const std::string on = "  enabled: true", urdf = "urdf: quadrotor.urdf";
  const auto pos = text.find(on, text.find("observer:"));
  text.replace(pos, on.size(), "  enabled: false");
  text.replace(text.find(urdf), urdf.size(), "urdf: " + kSource + "/config/quadrotor.urdf");
  const std::string path = ::testing::TempDir() + "npe_no_observer.yaml";
  std::ofstream(path) << text;
  return path;
}

// Offset-free tracking: +30 % mass, +20 % inertia, 2 m/s wind and drag. With the observer
// every hold ends within 1 cm (steady_state: mean |p - r| over the last 2 s of each hold);
// without it the same flight sits about 20 cm off.
TEST(Eval, TheObserverMakesTheMismatchFlightOffsetFree) {
  const std::string no_observer = configWithoutObserver();
  for (const std::string controller : {"npe", "lmpc"}) {
    SCOPED_TRACE(controller);
    const std::string args = "--scenario " + scenario("heavy_mismatch") + " --controller " +
                             controller + " --quiet --latency-ticks 2";
    ToolRun r = run(args);
    ASSERT_EQ(r.exit_code, 0) << r.out;
    EXPECT_NE(r.out.find("\"diverged\": false"), std::string::npos) << r.out;
    EXPECT_EQ(jsonNumber(r.out, "holds"), 4);
    EXPECT_LE(jsonNumber(r.out, "max_m"), 0.01) << r.out;
    r = run(args + " --config " + no_observer);
    ASSERT_EQ(r.exit_code, 0) << r.out;
    EXPECT_GE(jsonNumber(r.out, "max_m"), 0.1) << r.out;
  }
  std::remove(no_observer.c_str());
}

// Holds at yaw far from 0: NPE's steady-state error within 0.5 cm of the ideal NMPC's (the
// first two holds of yaw_turns: 1.5 rad, then 3.0 rad), and both within 0.2 mm: with the
// terminal cost turned by the reference's yaw a hold is the same problem at every heading
// (0.01 / 0.08 mm; unturned, Pf's x-pitch coupling left 0.55 / 0.46 mm here and 4.0 / 3.6 mm
// at the whole flight's worst hold).
TEST(Eval, NpeHoldsYawTurnsAsTheIdealNmpcDoes) {
  const std::string args = "--scenario " + scenario("yaw_turns") + " --quiet --duration 12.5";
  const ToolRun npe = run(args + " --controller npe --latency-ticks 2");
  const ToolRun nmpc = run(args + " --controller nmpc");
  ASSERT_EQ(npe.exit_code, 0) << npe.out;
  ASSERT_EQ(nmpc.exit_code, 0) << nmpc.out;
  EXPECT_EQ(jsonNumber(npe.out, "holds"), 2);
  EXPECT_LE(jsonNumber(npe.out, "max_m"), jsonNumber(nmpc.out, "max_m") + 0.005)
      << npe.out << nmpc.out;
  EXPECT_LE(jsonNumber(npe.out, "max_m"), 2e-4) << npe.out;
  EXPECT_LE(jsonNumber(nmpc.out, "max_m"), 2e-4) << nmpc.out;
}

// Odometry 20 ms late (sim.odometry_delay_s): predicted to the tick, NPE flies figure8_fast
// within 1.1 x its rms without the delay; without the prediction clearly worse.
TEST(Eval, LateOdometryIsCompensated) {
  std::string text = readFile(scenario("figure8_fast"));
  text.replace(text.find("sim:"), 4, "sim:\n  odometry_delay_s: 0.02");
  const std::string late = ::testing::TempDir() + "npe_figure8_late.yaml";
  std::ofstream(late) << text;
  const std::string args = " --controller npe --quiet --latency-ticks 2 --duration 20";
  const ToolRun on_time = run("--scenario " + scenario("figure8_fast") + args);
  const ToolRun compensated = run("--scenario " + late + args);
  const ToolRun uncompensated = run("--scenario " + late + args + " --no-delay-compensation");
  for (const ToolRun* r : {&on_time, &compensated, &uncompensated}) ASSERT_EQ(r->exit_code, 0);
  const double rms0 = jsonNumber(on_time.out, "rms_position_m");
  const double rms1 = jsonNumber(compensated.out, "rms_position_m");
  const double rms2 = jsonNumber(uncompensated.out, "rms_position_m");
  std::printf(
      "[ measured ] figure8_fast 20 s, rms: on time %.4f, 20 ms late %.4f "
      "(compensated) / %.4f (not) m\n",
      rms0, rms1, rms2);
  EXPECT_LE(rms1, 1.1 * rms0);
  EXPECT_GE(rms2, 1.3 * rms1);
  std::remove(late.c_str());
}

// --record-queries: one record per tick the controller ran (doc/interfaces.md "Query log"):
// a 52-byte header naming horizon 10, the sizes and the table flown from, 1120 bytes per
// record ending in the id of the element that flew the tick (the CSV's controller_id), a
// checksum.
TEST(Eval, RecordQueriesWritesOneQueryPerTick) {
  const std::string tmp = ::testing::TempDir();
  const std::string log = tmp + "eval_queries.bin", json = tmp + "eval_queries.json",
                    csv = tmp + "eval_queries.csv", table = tmp + "eval_queries.table";
  // Learning (from no table), then from the table it saved.
  for (const bool from_table : {false, true}) {
    SCOPED_TRACE(from_table ? "from the saved table" : "learning");
    ToolRun r = run("--scenario " + scenario("takeoff_land") +
                    " --controller npe --quiet --duration 3 --latency-ticks 1 --record-queries " +
                    log + " --json " + json + " --csv " + csv +
                    (from_table ? " --table-in " : " --table-out ") + table);
    ASSERT_EQ(r.exit_code, 0) << r.out;
    const std::string bytes = readFile(log);
    ASSERT_GE(bytes.size(), 60u);
    EXPECT_EQ(bytes.substr(0, 8), "NPEQUERY");
    std::uint32_t version = 0, horizon = 0, nref = 0;
    std::uint64_t count = 0, flown_from = 0;
    std::memcpy(&version, bytes.data() + 8, 4);
    std::memcpy(&horizon, bytes.data() + 20, 4);
    std::memcpy(&nref, bytes.data() + 28, 4);
    std::memcpy(&count, bytes.data() + 36, 8);
    std::memcpy(&flown_from, bytes.data() + 44, 8);
    EXPECT_EQ(version, 2u);
    EXPECT_EQ(horizon, 10u);
    EXPECT_EQ(nref, 120u);
    ASSERT_EQ(bytes.size(), 52 + count * 1120 + 8);
    EXPECT_GE(count, 590u);  // 600 ticks, the controller runs once odometry has arrived
    EXPECT_LE(count, 600u);
    const std::string t = readFile(table);
    std::uint64_t trailer = 0;
    ASSERT_GE(t.size(), 8u);
    std::memcpy(&trailer, t.data() + t.size() - 8, 8);
    EXPECT_EQ(flown_from, from_table ? trailer : 0u);
    // The controller ids of the CSV's last `count` rows (the ticks the controller ran).
    std::vector<int> ids;
    std::ifstream in(csv);
    std::string line;
    std::getline(in, line);  // header
    while (std::getline(in, line)) {
      std::stringstream ss(line);
      std::string c;
      for (int col = 0; col <= 24 && std::getline(ss, c, ','); ++col)
        if (col == 24) ids.push_back(std::stoi(c));
    }
    ASSERT_GE(ids.size(), count);
    int flown_by_elements = 0;
    for (std::uint64_t i = 0; i < count; ++i) {
      double by = -1.0;
      std::memcpy(&by, bytes.data() + 52 + (i + 1) * 1120 - 8, 8);
      ASSERT_EQ(by, ids[ids.size() - count + i]) << "record " << i;
      flown_by_elements += by > 0;
    }
    EXPECT_GT(flown_by_elements, 100);  // the test means something
  }
  // Only NPE queries a table.
  ToolRun r =
      run("--scenario " + scenario("takeoff_land") + " --controller pd --record-queries " + log);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.out.find("--record-queries"), std::string::npos) << r.out;
  for (const std::string& f : {log, json, csv, table}) std::remove(f.c_str());
}

// scripts/pretrain_table.py --rounds 2 --compact: learn, merge, learn again from the merged
// table, merge, fly from that, keep the elements those flights used. The second round needs
// fewer NLPs and intermediate ticks than the first; flown again from the compacted table,
// the flight misses no element it used: its intermediate ticks stay those from the merged
// table (to 0.1 % of the ticks: the exact-element search of a hold spends a budget per
// tick, which fewer elements spend elsewhere).
TEST(Eval, PretrainCompactsToTheElementsTheFlightsUse) {
  const std::string dir = ::testing::TempDir() + "eval_pretrain";
  const std::string cmd = "python3 " + kSource + "/scripts/pretrain_table.py yaw_turns --out " +
                          dir + " --rounds 2 --compact --evaluate --latency-ticks 2 --jobs 1 " +
                          "--eval " + kEval + " --table-tool " + kTable + " 2>&1";
  const ToolRun r = shell(cmd);
  const std::string& out = r.out;
  ASSERT_EQ(r.exit_code, 0) << out;
  const std::regex line(
      "compact: [0-9]+ queries from 1 flights, ([0-9]+) flown by the table's "
      "elements; elements: ([0-9]+) before, ([0-9]+) after");
  std::smatch m;
  ASSERT_TRUE(std::regex_search(out, m, line)) << out;
  const int flown = std::stoi(m[1]), before = std::stoi(m[2]), after = std::stoi(m[3]);
  EXPECT_GT(flown, 1000) << out;
  EXPECT_GT(after, 0);
  EXPECT_LT(after, before) << out;  // the learning flight's elements its repeat never used
  const std::string learning = readFile(dir + "/yaw_turns.json");
  const std::string round2 = readFile(dir + "/yaw_turns.round2.json");
  EXPECT_LT(jsonNumber(round2, "nlp_solves"), jsonNumber(learning, "nlp_solves"));
  EXPECT_LT(jsonNumber(round2, "intermediate_ticks"), jsonNumber(learning, "intermediate_ticks"));
  EXPECT_GT(jsonNumber(round2, "size_final"), jsonNumber(learning, "size_final"));
  const std::string merged = readFile(dir + "/yaw_turns.merged.json");
  const std::string compacted = readFile(dir + "/yaw_turns.compacted.json");
  const double ticks = jsonNumber(merged, "ticks");
  EXPECT_EQ(jsonNumber(compacted, "ticks"), ticks);
  EXPECT_LE(jsonNumber(compacted, "intermediate_ticks"),
            jsonNumber(merged, "intermediate_ticks") + 0.001 * ticks)
      << out;
  EXPECT_LE(jsonNumber(compacted, "rms_position_m"), 1.01 * jsonNumber(merged, "rms_position_m"));
  std::system(("rm -rf " + dir).c_str());
}

TEST(Eval, BadInputExitsNonZeroNamingTheProblem) {
  const std::string bad = ::testing::TempDir() + "bad_scenario.yaml";
  {
    std::ofstream f(bad);
    f << readFile(scenario("takeoff_land")) << "\nwindy: true\n";
  }
  ToolRun r = run("--scenario " + bad + " --controller npe");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.out.find("windy"), std::string::npos) << r.out;
  r = run("--scenario " + scenario("takeoff_land") + " --controller mpc");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.out.find("--controller"), std::string::npos) << r.out;
  r = run("--scenario /nonexistent.yaml --controller pd");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.out.find("/nonexistent.yaml"), std::string::npos) << r.out;
  r = run("--scenario " + scenario("takeoff_land") + " --controller npe --table-in " + bad);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.out.find("magic"), std::string::npos) << r.out;
  std::remove(bad.c_str());
}

}  // namespace
