// npe_table: offline work on table files, no ROS master. info (what a table holds), merge
// (the union of tables learned on several flights), compact (pruning against the queries
// of recorded flights, npe_eval --record-queries). Contract: doc/interfaces.md "npe_table".
#include "npe_control/core/controller_table.h"
#include "npe_control/core/mpc_problem.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/table_file.h"
#include "npe_control/core/table_tools.h"

#include "tool_args.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

namespace npe {
namespace {

const char* const kUsage =
    "usage: npe_table info FILE [--json] [--sets N] [--config FILE.yaml]\n"
    "       npe_table merge A B ... --out C [--tol T] [--keep-served] [--config FILE.yaml]\n"
    "       npe_table compact FILE --flights Q1 [Q2 ...] --out C [--by cover|use]\n"
    "                         [--sample K] [--config FILE.yaml]\n"
    "       npe_table --help\n"
    "\n"
    "info     element count, file version, checksum, signature, element sizes, active-set\n"
    "         statistics, nominal-point spread (--json: as one JSON object; --sets N: list\n"
    "         the N most shared active sets, default 10).\n"
    "merge    union of the tables (signatures must match): an element with the same active\n"
    "         set as a kept one and a nominal point within --tol (default 1e-6) in every\n"
    "         entry, or whose nominal point a kept element with the same active set is valid\n"
    "         at (not with --keep-served), is dropped; ids are renumbered 1, 2, ...\n"
    "compact  --by cover (default): keeps a greedy set cover of the recorded queries\n"
    "         (npe_eval --record-queries): every query some element was valid at keeps one\n"
    "         valid element (--sample K: the cover of every K-th query, then the elements\n"
    "         the others still need). --by use: keeps the elements that flew some tick of\n"
    "         the flights, which must have started from FILE (npe_eval --table-in FILE).\n"
    "--config the configuration the tables were built with (default config/npe.yaml).\n"
    "Files are written atomically. Exit status: 0 ok, 1 refused input, 2 usage.\n";

[[noreturn]] void usage(const std::string& error) {
  if (error.empty()) {
    std::fputs(kUsage, stdout);
    std::exit(0);
  }
  std::fprintf(stderr, "npe_table: %s (npe_table --help)\n", error.c_str());
  std::exit(2);
}

[[noreturn]] void fail(const std::string& error) {
  std::string msg = error;
  for (char& c : msg)
    if (c == '\n') c = ' ';
  std::fprintf(stderr, "npe_table: %s\n", msg.c_str());
  std::exit(1);
}

struct Args {
  std::string command, config, out;
  std::vector<std::string> files, flights;
  bool json = false, keep_served = false, by_use = false, sampled = false;
  int sets = 10, sample = 1;
  double tol = 1e-6;
};

double number(const std::string& flag, const std::string& v) {
  char* end = nullptr;
  const double d = std::strtod(v.c_str(), &end);
  if (end == v.c_str() || *end != '\0' || !std::isfinite(d))
    usage(flag + ": not a number: '" + v + "'");
  return d;
}

Args parseArgs(int argc, char** argv) {
  Args a;
  if (argc < 2) usage("no command (info, merge or compact)");
  for (int i = 1; i < argc; ++i)
    if (std::strcmp(argv[i], "--help") == 0 || std::strcmp(argv[i], "-h") == 0) usage("");
  a.command = argv[1];
  if (a.command != "info" && a.command != "merge" && a.command != "compact")
    usage("unknown command '" + a.command + "' (info, merge or compact)");
  for (int i = 2; i < argc; ++i) {
    const std::string k = argv[i];
    auto value = [&] { return optionValue(argc, argv, i, usage); };
    if (k == "--config")
      a.config = value();
    else if (k == "--out")
      a.out = value();
    else if (k == "--json" && a.command == "info")
      a.json = true;
    else if (k == "--sets" && a.command == "info") {
      const double d = number(k, value());
      if (d < 0 || d != std::floor(d)) usage("--sets must be a non-negative integer");
      a.sets = static_cast<int>(d);
    } else if (k == "--tol" && a.command == "merge") {
      a.tol = number(k, value());
      if (!(a.tol >= 0)) usage("--tol must be >= 0");
    } else if (k == "--sample" && a.command == "compact") {
      const double d = number(k, value());
      if (d < 1 || d != std::floor(d)) usage("--sample must be an integer >= 1");
      a.sample = static_cast<int>(d);
      a.sampled = true;
    } else if (k == "--by" && a.command == "compact") {
      const std::string by = value();
      if (by != "cover" && by != "use") usage("--by must be cover or use, not '" + by + "'");
      a.by_use = by == "use";
    } else if (k == "--keep-served" && a.command == "merge")
      a.keep_served = true;
    else if (k == "--flights" && a.command == "compact") {
      while (i + 1 < argc && std::strncmp(argv[i + 1], "--", 2) != 0)
        a.flights.push_back(argv[++i]);
      if (a.flights.empty()) usage("--flights needs at least one query log");
    } else if (k.size() > 1 && k[0] == '-')
      usage("unknown option '" + k + "' for " + a.command);
    else
      a.files.push_back(k);
  }
  if (a.command == "info") {
    if (a.files.size() != 1) usage("info takes one table file");
    if (!a.out.empty()) usage("info writes no file (--out)");
  } else if (a.command == "merge") {
    if (a.files.empty()) usage("merge needs at least one table file");
    if (a.out.empty()) usage("merge needs --out FILE");
  } else {
    if (a.files.size() != 1) usage("compact takes one table file");
    if (a.flights.empty()) usage("compact needs --flights Q1 [Q2 ...]");
    if (a.out.empty()) usage("compact needs --out FILE");
    if (a.by_use && a.sampled) usage("--sample applies to --by cover only");
  }
  return a;
}

// The header of `path`, refused unless it is a table of this build's version.
TableHeader versionedHeader(const std::string& path) {
  TableHeader h;
  std::string error;
  if (!readTableHeader(path, &h, &error)) fail(error);
  if (h.version != kTableFileVersion)
    fail(path + ": format version " + std::to_string(h.version) + ", this build reads " +
         std::to_string(kTableFileVersion));
  return h;
}

// Refuses `path` (header h) unless its signature is the configuration's.
void checkSignature(const std::string& path, const TableHeader& h, const MpcProblem& problem,
                    const std::string& config) {
  const std::uint64_t want = tableSignature(problem);
  if (h.signature != want)
    fail(path + ": signature " + signatureHex(h.signature) + " does not match " + config + "'s " +
         signatureHex(want) +
         " (built with another configuration, vehicle or formulation; pass --config)");
}

// The header of `path`, refused unless it is a table of this build's version whose
// signature is the configuration's.
TableHeader checkedHeader(const std::string& path, const MpcProblem& problem,
                          const std::string& config) {
  const TableHeader h = versionedHeader(path);
  checkSignature(path, h, problem, config);
  return h;
}

std::vector<ControllerTable::ElementPtr> load(const std::string& path, const MpcProblem& problem,
                                              std::uint32_t* next_id = nullptr) {
  std::vector<ControllerTable::ElementPtr> elements;
  std::string error;
  if (!loadTable(path, problem, elements, next_id, &error)) fail(error);
  return elements;
}

void save(const std::string& path, const std::vector<ControllerTable::ElementPtr>& elements,
          std::uint32_t next_id, const MpcProblem& problem) {
  std::vector<const TableElement*> raw;
  for (const auto& e : elements) raw.push_back(e.get());
  std::string error;
  if (!saveElements(path, raw, next_id, problem, &error)) fail(error);
}

std::string num(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.6g", v);
  return buf;
}

std::string rowsString(const std::vector<int>& rows, const char* sep) {
  std::ostringstream o;
  for (std::size_t i = 0; i < rows.size(); ++i) o << (i ? sep : "") << rows[i];
  return o.str();
}

const char* const kStateNames[kNx] = {"px",   "py",    "pz",  "vx", "vy", "vz",
                                      "roll", "pitch", "yaw", "wx", "wy", "wz"};
const char* const kDistNames[kNd] = {"fx", "fy", "fz", "tx", "ty", "tz"};
const char* const kRefNames[kRefPerStep] = {"px", "py", "pz", "vx", "vy", "vz", "yaw"};

// The settings the signature covers (tableSignature()), of the configuration it matches.
std::string settingsText(const NpeSettings& s, int horizon, bool json) {
  std::ostringstream o;
  auto vec = [&](const double* v, int n) {
    std::ostringstream w;
    w << "[";
    for (int i = 0; i < n; ++i) w << (i ? ", " : "") << num(v[i]);
    w << "]";
    return w.str();
  };
  const std::vector<std::pair<std::string, std::string>> items = {
      {"horizon", std::to_string(horizon)},
      {"dt_s", num(s.model.dt_s)},
      {"rk4_substeps", num(s.model.rk4_substeps)},
      {"gravity_mps2", num(s.model.gravity_mps2)},
      {"drag_nspm", vec(s.model.drag_nspm.data(), 3)},
      {"mass_kg", num(s.vehicle.mass_kg)},
      {"inertia_diag_kgm2", "[" + num(s.vehicle.inertia_kgm2(0, 0)) + ", " +
                                num(s.vehicle.inertia_kgm2(1, 1)) + ", " +
                                num(s.vehicle.inertia_kgm2(2, 2)) + "]"},
      {"q", vec(s.weights.q.data(), 12)},
      {"r", vec(s.weights.r.data(), 4)},
      {"terminal_cost", s.weights.terminal_cost ? "true" : "false"},
      {"formulation_revision", std::to_string(kFormulationRevision)},
      {"reference_feedforward", s.weights.reference_feedforward ? "true" : "false"},
      {"feedforward_accel_max_mps2", vec(s.weights.feedforward_accel_max_mps2.data(), 2)},
      {"velocity_max_mps", vec(s.bounds.velocity_max_mps.data(), 3)},
      {"roll_max_rad", num(s.bounds.roll_max_rad)},
      {"pitch_max_rad", num(s.bounds.pitch_max_rad)},
      {"thrust_min_weight", num(s.bounds.thrust_min_weight)},
      {"thrust_max_weight", num(s.bounds.thrust_max_weight)},
      {"torque_max_nm", vec(s.bounds.torque_max_nm.data(), 3)}};
  for (std::size_t i = 0; i < items.size(); ++i) {
    if (json)
      o << (i ? ", " : "") << "\"" << items[i].first << "\": " << items[i].second;
    else
      o << "  " << items[i].first << ": " << items[i].second << "\n";
  }
  return o.str();
}

std::string spreadJson(const std::vector<TableInfo::Spread>& s, const char* const* names) {
  std::ostringstream o;
  o << "{";
  for (std::size_t i = 0; i < s.size(); ++i)
    o << (i ? ", " : "") << "\"" << names[i] << "\": {\"min\": " << num(s[i].min)
      << ", \"max\": " << num(s[i].max) << ", \"mean\": " << num(s[i].mean)
      << ", \"std\": " << num(s[i].std) << "}";
  return o.str() + "}";
}

std::string spreadText(const std::vector<TableInfo::Spread>& s, const char* const* names) {
  std::ostringstream o;
  for (std::size_t i = 0; i < s.size(); ++i) {
    char buf[160];
    std::snprintf(buf, sizeof(buf), "    %-6s min %10.4g  max %10.4g  mean %10.4g  std %10.4g\n",
                  names[i], s[i].min, s[i].max, s[i].mean, s[i].std);
    o << buf;
  }
  return o.str();
}

int info(const Args& a, const NpeSettings& settings, const MpcProblem& problem) {
  const std::string& path = a.files[0];
  const TableHeader h = checkedHeader(path, problem, a.config);
  const auto elements = load(path, problem);
  const TableInfo t = tableInfo(elements, h, problem);
  const int ns = problem.numStateRows(), n = problem.numInputs();
  const int shown = std::min<int>(a.sets, static_cast<int>(t.active_sets.size()));
  if (a.json) {
    std::ostringstream o;
    std::string quoted;
    for (char c : path) {
      if (c == '"' || c == '\\') quoted += '\\';
      quoted += c;
    }
    o << "{\"file\": \"" << quoted << "\", \"version\": " << h.version << ", \"signature\": \""
      << signatureHex(h.signature) << "\", \"settings\": {"
      << settingsText(settings, problem.horizon(), true) << "}, \"horizon\": " << h.horizon
      << ", \"theta_size\": " << h.theta_size << ", \"rows\": " << h.rows
      << ", \"state_rows\": " << ns << ", \"input_rows\": " << 2 * n
      << ", \"elements\": " << t.elements << ", \"next_id\": " << h.next_id
      << ", \"file_bytes\": " << h.file_bytes << ", \"checksum\": \"" << signatureHex(h.checksum)
      << "\",\n \"element_bytes\": {\"min\": " << t.bytes_min << ", \"max\": " << t.bytes_max
      << ", \"mean\": " << num(t.elements ? double(t.bytes_total) / t.elements : 0.0)
      << ", \"total\": " << t.bytes_total
      << "},\n \"active_sets\": {\"distinct\": " << t.active_sets.size()
      << ", \"active_state_rows\": " << t.active_state_rows_total
      << ", \"active_input_rows\": " << t.active_input_rows_total << ", \"shared\": [";
    for (std::size_t i = 0; i < t.active_sets.size(); ++i)
      o << (i ? ", " : "") << "{\"elements\": " << t.active_sets[i].elements << ", \"rows\": ["
        << rowsString(t.active_sets[i].rows, ", ") << "]}";
    o << "],\n  \"rows_histogram\": [" << rowsString(t.active_rows_histogram, ", ")
      << "]},\n \"nominal_spread\": {\"x0\": " << spreadJson(t.x0, kStateNames)
      << ",\n  \"d\": " << spreadJson(t.d, kDistNames)
      << ",\n  \"r1\": " << spreadJson(t.r1, kRefNames)
      << ",\n  \"nearest_x0\": {\"median\": " << num(t.nearest_median)
      << ", \"max\": " << num(t.nearest_max) << "}}}\n";
    std::fputs(o.str().c_str(), stdout);
    return 0;
  }
  std::printf("file: %s\n", path.c_str());
  std::printf("version: %u\n", h.version);
  // A query log names the table its flight started from by this (compact --by use).
  std::printf("checksum: %s\n", signatureHex(h.checksum).c_str());
  std::printf("signature: %s, that of %s, whose signed settings are:\n%s",
              signatureHex(h.signature).c_str(), a.config.c_str(),
              settingsText(settings, problem.horizon(), false).c_str());
  std::printf("sizes: horizon %u, theta %u, rows %u (%d state, %d input)\n", h.horizon,
              h.theta_size, h.rows, ns, 2 * n);
  std::printf("elements: %d (next id %u)\n", t.elements, h.next_id);
  if (t.elements > 0)
    std::printf(
        "element bytes (in memory): min %zu, mean %.0f, max %zu, total %zu; file %llu bytes "
        "(%.0f per element)\n",
        t.bytes_min, double(t.bytes_total) / t.elements, t.bytes_max, t.bytes_total,
        static_cast<unsigned long long>(h.file_bytes), double(h.file_bytes - 48) / t.elements);
  std::printf("active sets: %zu distinct (%d active state rows, %d active input rows in all)\n",
              t.active_sets.size(), t.active_state_rows_total, t.active_input_rows_total);
  for (int i = 0; i < shown; ++i) {
    const auto& s = t.active_sets[i];
    std::printf("  %5d elements: %zu rows {%s}\n", s.elements, s.rows.size(),
                rowsString(s.rows, " ").c_str());
  }
  if (shown < static_cast<int>(t.active_sets.size()))
    std::printf("  ... %zu more (--sets N)\n", t.active_sets.size() - shown);
  std::printf("active rows per element (histogram):\n");
  for (std::size_t k = 0; k < t.active_rows_histogram.size(); ++k)
    if (t.active_rows_histogram[k] > 0)
      std::printf("  %3zu rows: %d\n", k, t.active_rows_histogram[k]);
  if (t.elements > 0) {
    std::printf("nominal points:\n  x0*:\n%s", spreadText(t.x0, kStateNames).c_str());
    std::printf("  d*:\n%s", spreadText(t.d, kDistNames).c_str());
    std::printf("  r1*:\n%s", spreadText(t.r1, kRefNames).c_str());
    std::printf("  nearest other x0*: median %.4g, max %.4g\n", t.nearest_median, t.nearest_max);
  }
  return 0;
}

int merge(const Args& a, const MpcProblem& problem) {
  // Every header first: nothing is written unless every file matches.
  std::vector<TableHeader> headers;
  for (const std::string& path : a.files) {
    const TableHeader h = versionedHeader(path);
    if (!headers.empty() && h.signature != headers[0].signature)
      fail(path + ": signature " + signatureHex(h.signature) + " differs from " + a.files[0] +
           "'s " + signatureHex(headers[0].signature) +
           " (built with another configuration, vehicle or formulation)");
    headers.push_back(h);
  }
  for (std::size_t i = 0; i < a.files.size(); ++i)
    checkSignature(a.files[i], headers[i], problem, a.config);
  std::vector<std::vector<ControllerTable::ElementPtr>> sources;
  for (const std::string& path : a.files) sources.push_back(load(path, problem));
  ControllerTable scratch(problem, 1);
  MergeOptions options;
  options.same_point_tol = a.tol;
  options.drop_served = !a.keep_served;
  MergeStats stats;
  const auto merged = mergeElements(sources, scratch, options, &stats);
  save(a.out, merged, static_cast<std::uint32_t>(merged.size() + 1), problem);
  std::printf(
      "merge: %zu tables, %d elements read, %d dropped (%d same point, %d served by a kept "
      "element with the same active set), %d written to %s\n",
      a.files.size(), stats.input, stats.same_point + stats.served, stats.same_point, stats.served,
      stats.output, a.out.c_str());
  return 0;
}

int compact(const Args& a, const MpcProblem& problem) {
  const std::string& path = a.files[0];
  const TableHeader header = checkedHeader(path, problem, a.config);
  std::uint32_t next_id = 1;
  auto elements = load(path, problem, &next_id);
  std::vector<TableQuery> queries;
  for (const std::string& q : a.flights) {
    std::vector<TableQuery> one;
    std::string error;
    std::uint64_t flown_from = 0;
    if (!loadQueryLog(q, problem, one, &error, &flown_from)) fail(error);
    // The element ids of a log are those of the table its flight started from.
    if (a.by_use && flown_from != header.checksum)
      fail(q + ": not flown from " + path + " (it started from " +
           (flown_from == 0 ? std::string("an empty table")
                            : "the table with checksum " + signatureHex(flown_from)) +
           ", " + path + "'s is " + signatureHex(header.checksum) +
           "): --by use needs flights flown with npe_eval --table-in " + path);
    for (auto& x : one) queries.push_back(std::move(x));
  }
  CompactStats stats;
  if (a.by_use) {
    keepUsedElements(elements, queries, &stats);
    save(a.out, elements, next_id, problem);
    std::printf(
        "compact: %ld queries from %zu flights, %ld flown by the table's elements; elements: "
        "%d before, %d after (%.1f %% fewer: those that flew no tick), written to %s\n",
        stats.queries, a.flights.size(), stats.served, stats.input, stats.output,
        stats.input ? 100.0 * (stats.input - stats.output) / stats.input : 0.0, a.out.c_str());
    return 0;
  }
  ControllerTable scratch(problem, 1);
  compactElements(elements, queries, scratch, &stats, a.sample);
  if (stats.lost > 0)
    fail(path + ": " + std::to_string(stats.lost) +
         " served queries have no valid kept element when re-checked (nothing written)");
  save(a.out, elements, next_id, problem);
  std::printf(
      "compact: %ld queries from %zu flights, %ld served by the table (%ld validity checks); "
      "elements: %d before, %d serve some query, %d after (%.1f %% fewer; checked: every "
      "served query served, %ld checks), written to %s\n",
      stats.queries, a.flights.size(), stats.served, stats.checks, stats.input, stats.serving,
      stats.output, stats.input ? 100.0 * (stats.input - stats.output) / stats.input : 0.0,
      stats.verify_checks, a.out.c_str());
  return 0;
}

int run(Args& a) {
  if (a.config.empty()) a.config = defaultConfigPath();
  const NpeSettings settings = loadSettings(a.config);
  const MpcProblem problem(settings, settings.model.horizon);
  if (a.command == "info") return info(a, settings, problem);
  if (a.command == "merge") return merge(a, problem);
  return compact(a, problem);
}

}  // namespace
}  // namespace npe

int main(int argc, char** argv) {
  npe::Args args = npe::parseArgs(argc, argv);
  try {
    return npe::run(args);
  } catch (const std::exception& e) {
    npe::fail(e.what());  // setup errors (configuration, URDF): one line
  }
}
