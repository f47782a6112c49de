// npe_table's work (doc/interfaces.md "npe_table", "Query log"): merging tables, compacting
// a table against recorded queries, the query log file. Ground truth for compaction: the
// validity tests re-run on every recorded query against the compacted table.
#include "npe_control/core/controller_table.h"
#include "npe_control/core/file_util.h"
#include "npe_control/core/local_law.h"
#include "npe_control/core/nlp.h"
#include "npe_control/core/table_file.h"
#include "npe_control/core/table_tools.h"
#include "npe_control/core/validity.h"

#include <gtest/gtest.h>

#include "../common/elements.h"
#include "../common/test_util.h"

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <vector>

namespace npe {
namespace {

using test::kConfig;
using ElementPtr = ControllerTable::ElementPtr;

const std::string kTable = NPE_TABLE_BIN;

struct ToolRun {
  int exit_code = -1;
  std::string out, err;
};

// npe_table with `args`; stdout and stderr apart.
ToolRun tool(const std::string& args, const test::ScratchDir& dir) {
  ToolRun r;
  const std::string err = dir / "stderr.txt";
  const std::string cmd = kTable + " " + args + " 2>" + err;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  while (std::fgets(buf, sizeof(buf), p)) r.out += buf;
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.err = test::readFile(err);
  std::remove(err.c_str());
  return r;
}

bool exists(const std::string& path) { return ::access(path.c_str(), F_OK) == 0; }

Vector12 at(double x, double z, double vz = 0.0) {
  Vector12 s = Vector12::Zero();
  s[kPx] = x;
  s[kPz] = z;
  s[kVz] = vz;
  return s;
}

class TableToolsTest : public ::testing::Test {
 protected:
  TableToolsTest()
      : settings_(loadSettings(kConfig)),
        problem_(settings_, settings_.model.horizon),
        nlp_(problem_),
        builder_(problem_),
        checker_(problem_) {}

  ElementPtr makeElement(const Vector12& x0, const Eigen::Vector3d& target) {
    return test::makeElement(nlp_, builder_, problem_, x0, problem_.constantReference(target, 0.0));
  }

  void saveAll(const std::string& path, std::vector<ElementPtr>& elements,
               const MpcProblem& problem) {
    std::vector<const TableElement*> raw;
    for (std::size_t i = 0; i < elements.size(); ++i) {
      elements[i]->id = static_cast<std::uint32_t>(i + 1);
      raw.push_back(elements[i].get());
    }
    std::string error;
    ASSERT_TRUE(
        saveElements(path, raw, static_cast<std::uint32_t>(raw.size() + 1), problem, &error))
        << error;
  }

  std::vector<ElementPtr> loadAll(const std::string& path) {
    std::vector<ElementPtr> out;
    std::string error;
    EXPECT_TRUE(loadTable(path, problem_, out, nullptr, &error)) << error;
    return out;
  }

  // Queries about hover at 1 m: small random offsets of the state and the reference.
  std::vector<TableQuery> hoverQueries(int n, unsigned seed, double sigma) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> n01(0.0, 1.0);
    std::vector<TableQuery> out;
    for (int i = 0; i < n; ++i) {
      TableQuery q;
      q.t_s = 0.005 * i;
      q.x0 = at(0, 1.0);
      for (int j = 0; j < kNx; ++j) q.x0[j] += sigma * n01(rng);
      q.refs = problem_.constantReference({0, 0, 1.0 + sigma * n01(rng)}, 0.0);
      out.push_back(q);
    }
    return out;
  }

  bool servedBy(const std::vector<ElementPtr>& elements, const TableQuery& q) {
    for (const auto& e : elements) {
      KktReport report;
      if (checker_.check(*e, q.x0, q.refs, q.d, report)) return true;
    }
    return false;
  }

  NpeSettings settings_;
  MpcProblem problem_;
  NlpSolver nlp_;
  ElementBuilder builder_;
  ValidityChecker checker_;
  test::ScratchDir dir_;
};

TEST_F(TableToolsTest, MergeIsTheUnionWithoutDuplicatesRenumbered) {
  std::vector<ElementPtr> a, b;
  a.push_back(makeElement(at(0, 1.0), {0, 0, 1.0}));  // hover at 1 m
  a.push_back(makeElement(at(0, 0), {0, 0, 1.5}));    // takeoff
  b.push_back(makeElement(at(0, 1.0), {0, 0, 1.0}));  // the same hover again: a duplicate
  b.push_back(makeElement(at(0, 1.5), {0, 0, 0}));    // landing
  const std::string fa = dir_ / "a.bin", fb = dir_ / "b.bin", out = dir_ / "merged.bin";
  saveAll(fa, a, problem_);
  saveAll(fb, b, problem_);

  const ToolRun r = tool("merge " + fa + " " + fb + " --out " + out + " --config " + kConfig, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("4 elements read"), std::string::npos) << r.out;
  const auto merged = loadAll(out);
  ASSERT_EQ(merged.size(), 3u);  // the union less the duplicate
  for (std::size_t i = 0; i < merged.size(); ++i) EXPECT_EQ(merged[i]->id, i + 1);
  // Table a's elements first, then b's landing element.
  EXPECT_EQ(merged[0]->x0, a[0]->x0);
  EXPECT_EQ(merged[1]->x0, a[1]->x0);
  EXPECT_EQ(merged[2]->x0, b[1]->x0);
  // The output loads into a table (next id above every id).
  ControllerTable t(problem_, 10);
  std::string error;
  ASSERT_TRUE(loadTableInto(out, problem_, t, &error)) << error;
  EXPECT_EQ(t.size(), 3);
  EXPECT_EQ(t.nextId(), 4u);

  // info reads it.
  const ToolRun i = tool("info " + out + " --config " + kConfig, dir_);
  ASSERT_EQ(i.exit_code, 0) << i.err;
  EXPECT_NE(i.out.find("elements: 3"), std::string::npos) << i.out;
  EXPECT_NE(i.out.find("version: " + std::to_string(kTableFileVersion)), std::string::npos)
      << i.out;
  EXPECT_NE(i.out.find(signatureHex(tableSignature(problem_))), std::string::npos) << i.out;
  // The checksum a query log names the table by: the file's FNV-1a trailer.
  const std::string bytes = test::readFile(out);
  const std::string sum = signatureHex(fnv1a(bytes.data(), bytes.size() - 8));
  EXPECT_NE(i.out.find("checksum: " + sum), std::string::npos) << i.out;
  const ToolRun j = tool("info " + out + " --json --config " + kConfig, dir_);
  ASSERT_EQ(j.exit_code, 0) << j.err;
  EXPECT_NE(j.out.find("\"elements\": 3"), std::string::npos) << j.out;
  EXPECT_NE(j.out.find("\"checksum\": \"" + sum + "\""), std::string::npos) << j.out;
}

TEST_F(TableToolsTest, MergeDropsAnElementANeighbourWithItsActiveSetServes) {
  std::vector<std::vector<ElementPtr>> sources(2);
  sources[0].push_back(makeElement(at(0, 1.0), {0, 0, 1.0}));
  Vector12 near = at(0, 1.0);
  near[kPx] += 1e-3;
  near[kVz] += 1e-3;
  sources[1].push_back(makeElement(near, {0, 0, 1.0}));
  sources[1].push_back(makeElement(at(0, 1.5), {0, 0, 0}));
  auto active = [](const TableElement& e) {
    std::vector<int> a = e.active;
    std::sort(a.begin(), a.end());
    return a;
  };
  ASSERT_EQ(active(*sources[0][0]), active(*sources[1][0]));
  KktReport report;
  ASSERT_TRUE(
      checker_.check(*sources[0][0], near, sources[1][0]->nominalRefs(), Vector6::Zero(), report));
  ControllerTable scratch(problem_, 1);
  MergeStats stats;
  const auto merged = mergeElements(sources, scratch, MergeOptions(), &stats);
  EXPECT_EQ(stats.input, 3);
  EXPECT_EQ(stats.same_point, 0);
  EXPECT_EQ(stats.served, 1);
  EXPECT_EQ(stats.output, 2);
  ASSERT_EQ(merged.size(), 2u);
  EXPECT_EQ(merged[1]->x0, at(0, 1.5));
  // Without the served test both stay.
  sources.clear();
  sources.resize(2);
  sources[0].push_back(makeElement(at(0, 1.0), {0, 0, 1.0}));
  sources[1].push_back(makeElement(near, {0, 0, 1.0}));
  MergeOptions keep;
  keep.drop_served = false;
  EXPECT_EQ(mergeElements(sources, scratch, keep, &stats).size(), 2u);
}

TEST_F(TableToolsTest, MergeRefusesASignatureMismatchAndWritesNothing) {
  std::vector<ElementPtr> a, b;
  a.push_back(makeElement(at(0, 1.0), {0, 0, 1.0}));
  NpeSettings other = settings_;
  other.weights.q[0] = 20.0;
  const MpcProblem other_problem(other, other.model.horizon);
  ElementBuilder other_builder(other_problem);
  {
    const Eigen::VectorXd refs = other_problem.constantReference({0, 0, 1.0}, 0.0);
    NlpSolver nlp(other_problem);
    ASSERT_EQ(nlp.solve(at(0, 1.0), refs, other_problem.UHover()), NlpStatus::kSolved);
    auto e = std::make_unique<TableElement>();
    BuildInfo info;
    ASSERT_TRUE(other_builder.build(at(0, 1.0), refs, Vector6::Zero(), nlp.solution(), *e, info));
    b.push_back(std::move(e));
  }
  const std::string fa = dir_ / "a.bin", fb = dir_ / "other.bin", out = dir_ / "merged.bin";
  saveAll(fa, a, problem_);
  saveAll(fb, b, other_problem);
  const ToolRun r = tool("merge " + fa + " " + fb + " --out " + out + " --config " + kConfig, dir_);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find(fb), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("signature"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(exists(out));
  // Every failure: one line, nonzero.
  const ToolRun missing = tool("merge " + fa + " /nonexistent.bin --out " + out, dir_);
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.err.find("/nonexistent.bin"), std::string::npos) << missing.err;
  EXPECT_FALSE(exists(out));
  const ToolRun no_out = tool("merge " + fa, dir_);
  EXPECT_EQ(no_out.exit_code, 2);
  EXPECT_NE(no_out.err.find("--out"), std::string::npos) << no_out.err;
  const ToolRun help = tool("--help", dir_);
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.out.find("compact"), std::string::npos);
}

TEST_F(TableToolsTest, CompactKeepsEveryServedQueryServedAndShrinks) {
  // Redundant hover elements about 1 m (each serves about the same queries), a takeoff and a
  // landing element that serve none of the hover queries.
  std::vector<ElementPtr> elements;
  for (int i = 0; i < 4; ++i) {
    Vector12 x0 = at(0.002 * i, 1.0 - 0.002 * i);
    elements.push_back(makeElement(x0, {0, 0, 1.0}));
  }
  elements.push_back(makeElement(at(0, 0), {0, 0, 1.5}));
  elements.push_back(makeElement(at(0, 1.5), {0, 0, 0}));
  const std::string table = dir_ / "table.bin", log = dir_ / "flight.q", out = dir_ / "c.bin";
  saveAll(table, elements, problem_);
  std::vector<TableQuery> queries = hoverQueries(60, 7, 0.01);
  // Some queries nothing serves.
  for (TableQuery q : hoverQueries(5, 8, 0.01)) {
    q.x0[kRoll] = 0.6;
    q.x0[kVx] = 3.0;
    queries.push_back(q);
  }
  std::string error;
  ASSERT_TRUE(saveQueryLog(log, queries, problem_, &error)) << error;

  const ToolRun r = tool(
      "compact " + table + " --flights " + log + " --out " + out + " --config " + kConfig, dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("6 before"), std::string::npos) << r.out;
  const auto before = loadAll(table), after = loadAll(out);
  EXPECT_LT(after.size(), 4u);  // the hover elements are redundant; the others serve nothing
  EXPECT_GE(after.size(), 1u);
  int served = 0;
  for (const TableQuery& q : queries) {
    const bool was = servedBy(before, q);
    served += was;
    if (was) {
      EXPECT_TRUE(servedBy(after, q)) << "query at t = " << q.t_s;
    }
  }
  EXPECT_GT(served, 30);  // the test means something
  // Ids kept.
  for (const auto& e : after) EXPECT_LE(e->id, 4u);
  // The library's own re-check agrees.
  std::vector<ElementPtr> elements2 = loadAll(table);
  ControllerTable scratch(problem_, 1);
  CompactStats stats;
  compactElements(elements2, queries, scratch, &stats);
  EXPECT_EQ(stats.lost, 0);
  EXPECT_EQ(stats.served, served);
  EXPECT_EQ(stats.output, static_cast<int>(after.size()));
  EXPECT_EQ(stats.input, 6);
  // Sampled (every 4th query's valid set): every served query is still served.
  std::vector<ElementPtr> sampled = loadAll(table);
  compactElements(sampled, queries, scratch, &stats, 4);
  EXPECT_EQ(stats.lost, 0);
  EXPECT_EQ(stats.served, served);
  EXPECT_LT(sampled.size(), 4u);
  for (const TableQuery& q : queries)
    if (servedBy(before, q)) {
      EXPECT_TRUE(servedBy(sampled, q)) << "query at t = " << q.t_s;
    }
}

// --by use: the elements that flew a recorded tick, in their order with their ids, and only
// from logs of flights that started from this very file (their ids are its elements').
TEST_F(TableToolsTest, CompactByUseKeepsTheElementsThatFlewFromThisTableOnly) {
  std::vector<ElementPtr> elements;
  for (int i = 0; i < 5; ++i) elements.push_back(makeElement(at(0.3 * i, 1.0), {0, 0, 1.0}));
  const std::string table = dir_ / "table.bin", log = dir_ / "flight.q", out = dir_ / "c.bin";
  saveAll(table, elements, problem_);  // ids 1..5
  TableHeader header;
  std::string error;
  ASSERT_TRUE(readTableHeader(table, &header, &error)) << error;
  const std::string bytes = test::readFile(table);
  std::uint64_t trailer = 0;
  std::memcpy(&trailer, bytes.data() + bytes.size() - 8, 8);
  EXPECT_EQ(header.checksum, trailer);
  EXPECT_EQ(header.checksum, fnv1a(bytes.data(), bytes.size() - 8));

  // Ticks flown by 4, 2, the intermediate (0) and an element learnt in flight (9).
  std::vector<TableQuery> queries = hoverQueries(8, 5, 0.01);
  const std::uint32_t flown[8] = {4, 4, 0, 2, 9, 9, 4, 0};
  for (int i = 0; i < 8; ++i) queries[i].flown_by = flown[i];
  ASSERT_TRUE(saveQueryLog(log, queries, problem_, &error, header.checksum)) << error;
  ToolRun r = tool(
      "compact " + table + " --flights " + log + " --out " + out + " --by use --config " + kConfig,
      dir_);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("8 queries from 1 flights, 4 flown by the table's elements"),
            std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("5 before, 2 after"), std::string::npos) << r.out;
  const auto after = loadAll(out);
  ASSERT_EQ(after.size(), 2u);
  EXPECT_EQ(after[0]->id, 2u);  // the file's order kept
  EXPECT_EQ(after[1]->id, 4u);
  const auto before = loadAll(table);
  EXPECT_EQ(after[0]->x0, before[1]->x0);
  EXPECT_EQ(after[1]->x0, before[3]->x0);

  // The library call agrees.
  std::vector<ElementPtr> again = loadAll(table);
  CompactStats stats;
  keepUsedElements(again, queries, &stats);
  EXPECT_EQ(stats.served, 4);
  EXPECT_EQ(stats.input, 5);
  EXPECT_EQ(stats.output, 2);

  // A log of a flight from an empty table, or from another table: refused, nothing written.
  std::remove(out.c_str());
  for (const std::uint64_t from : {std::uint64_t{0}, header.checksum ^ 1u}) {
    ASSERT_TRUE(saveQueryLog(log, queries, problem_, &error, from)) << error;
    r = tool("compact " + table + " --flights " + log + " --out " + out + " --by use --config " +
                 kConfig,
             dir_);
    EXPECT_EQ(r.exit_code, 1);
    EXPECT_NE(r.err.find("not flown from " + table), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_FALSE(exists(out));
  }
  EXPECT_NE(r.err.find("--table-in"), std::string::npos) << r.err;
  // --by cover (the default) takes any log of the configuration; --sample is cover's only.
  r = tool("compact " + table + " --flights " + log + " --out " + out + " --config " + kConfig,
           dir_);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  r = tool("compact " + table + " --flights " + log + " --out " + out +
               " --by use --sample 2 --config " + kConfig,
           dir_);
  EXPECT_EQ(r.exit_code, 2);
  r = tool("compact " + table + " --flights " + log + " --out " + out + " --by usage", dir_);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--by must be cover or use"), std::string::npos) << r.err;
}

TEST_F(TableToolsTest, GreedyCoverCoversEveryCoverableQuery) {
  // Element 2 covers what 0 and 1 cover together; 3 covers query 4 alone; query 5: nobody.
  const std::vector<std::vector<int>> sets = {{0, 2}, {0, 2}, {1, 2}, {2}, {3}, {}};
  EXPECT_EQ(greedyCover(sets, 5), (std::vector<int>{2, 3}));
  EXPECT_TRUE(greedyCover({{}, {}}, 3).empty());
}

TEST_F(TableToolsTest, QueryLogRoundTripAndRefusals) {
  std::vector<TableQuery> queries = hoverQueries(20, 3, 0.05);
  for (std::size_t i = 0; i < queries.size(); ++i)
    queries[i].flown_by = i % 3 == 0 ? 0u : static_cast<std::uint32_t>(4000000000u + i);
  const std::string log = dir_ / "q.bin";
  std::string error;
  const std::uint64_t from = 0x0123456789abcdefull;
  ASSERT_TRUE(saveQueryLog(log, queries, problem_, &error, from)) << error;
  std::vector<TableQuery> back;
  std::uint64_t from_back = 0;
  ASSERT_TRUE(loadQueryLog(log, problem_, back, &error, &from_back)) << error;
  EXPECT_EQ(from_back, from);
  ASSERT_EQ(back.size(), queries.size());
  for (std::size_t i = 0; i < queries.size(); ++i) {
    EXPECT_EQ(back[i].t_s, queries[i].t_s);
    EXPECT_EQ(back[i].x0, queries[i].x0);
    EXPECT_EQ(back[i].refs, queries[i].refs);
    EXPECT_EQ(back[i].d, queries[i].d);
    EXPECT_EQ(back[i].flown_by, queries[i].flown_by);
  }
  const std::string good = test::readFile(log);
  const std::size_t record = (1 + 12 + 12 * problem_.horizon() + 6 + 1) * 8;
  EXPECT_EQ(good.size(), 52 + 20 * record + 8);
  auto refusal = [&](const std::string& bytes) {
    test::writeFile(log, bytes);
    std::vector<TableQuery> q(1);
    std::string why;
    EXPECT_FALSE(loadQueryLog(log, problem_, q, &why));
    EXPECT_TRUE(q.empty());
    EXPECT_EQ(why.find('\n'), std::string::npos);
    EXPECT_NE(why.find(log), std::string::npos) << why;
    return why;
  };
  std::string flipped = good;
  flipped[good.size() / 2] ^= 0x01;
  EXPECT_NE(refusal(flipped).find("checksum"), std::string::npos);
  EXPECT_NE(refusal(good.substr(0, good.size() - 100)).find("checksum"), std::string::npos);
  EXPECT_NE(refusal(good.substr(0, 30)).find("truncated"), std::string::npos);
  std::string magic = good;
  magic[0] = 'X';
  EXPECT_NE(refusal(magic).find("magic"), std::string::npos);
  // A record whose element id is not an integer in [0, 2^32), with a good checksum.
  for (const double by : {1.5, -1.0, 4294967296.0, std::nan("")}) {
    std::string bad = good.substr(0, good.size() - 8);
    std::memcpy(&bad[52 + 2 * record + record - 8], &by, 8);
    const std::uint64_t sum = fnv1a(bad.data(), bad.size());
    bad.append(reinterpret_cast<const char*>(&sum), 8);
    const std::string why = refusal(bad);
    EXPECT_NE(why.find("record 2"), std::string::npos) << why;
  }
  // Another version (the layout before the element ids), with a good checksum.
  std::string old_version = good.substr(0, good.size() - 8);
  const std::uint32_t v1 = 1;
  std::memcpy(&old_version[8], &v1, 4);
  const std::uint64_t sum = fnv1a(old_version.data(), old_version.size());
  old_version.append(reinterpret_cast<const char*>(&sum), 8);
  EXPECT_NE(refusal(old_version).find("version 1"), std::string::npos);
  // Recorded with another horizon, or another configuration.
  const MpcProblem short_problem(settings_, 5);
  std::vector<TableQuery> short_queries(3);
  for (auto& q : short_queries) q.refs = short_problem.constantReference({0, 0, 1}, 0.0);
  ASSERT_TRUE(saveQueryLog(log, short_queries, short_problem, &error)) << error;
  EXPECT_NE(refusal(test::readFile(log)).find("horizon 5"), std::string::npos);
  NpeSettings other = settings_;
  other.bounds.roll_max_rad *= 0.5;
  const MpcProblem other_problem(other, other.model.horizon);
  ASSERT_TRUE(saveQueryLog(log, queries, other_problem, &error)) << error;
  EXPECT_NE(refusal(test::readFile(log)).find("signature"), std::string::npos);
  // compact refuses it in one line, writing nothing.
  std::vector<ElementPtr> elements;
  elements.push_back(makeElement(at(0, 1.0), {0, 0, 1.0}));
  const std::string table = dir_ / "t.bin", out = dir_ / "c.bin";
  saveAll(table, elements, problem_);
  const ToolRun r = tool(
      "compact " + table + " --flights " + log + " --out " + out + " --config " + kConfig, dir_);
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("signature"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(exists(out));
}

}  // namespace
}  // namespace npe
