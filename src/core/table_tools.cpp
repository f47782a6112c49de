#include "npe_control/core/table_tools.h"

#include "npe_control/core/file_util.h"
#include "npe_control/core/table_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <queue>

namespace npe {
namespace {

bool setError(std::string* error, const std::string& msg) {
  if (error) *error = msg;
  return false;
}

template <typename T>
void put(std::string& buf, const T& v) {
  buf.append(reinterpret_cast<const char*>(&v), sizeof(T));
}

template <typename T>
T get(const std::string& buf, std::size_t at) {
  T v;
  std::memcpy(&v, buf.data() + at, sizeof(T));
  return v;
}

// The table file's header (table_file.cpp): magic (8), version (4), signature (8),
// N, ntheta, rows, count, next_id (5 x 4).
constexpr char kTableMagic[8] = {'N', 'P', 'E', 'T', 'A', 'B', 'L', 'E'};
constexpr std::size_t kTableHeaderBytes = 8 + 4 + 8 + 5 * 4;

constexpr char kQueryMagic[8] = {'N', 'P', 'E', 'Q', 'U', 'E', 'R', 'Y'};
constexpr std::size_t kQueryHeaderBytes = 8 + 4 + 8 + 4 * 4 + 8 + 8;
constexpr std::size_t kMaxQueryLogBytes = std::size_t(1) << 32;  // 4 GiB

TableInfo::Spread spreadOf(const std::vector<double>& v) {
  TableInfo::Spread s;
  if (v.empty()) return s;
  s.min = *std::min_element(v.begin(), v.end());
  s.max = *std::max_element(v.begin(), v.end());
  double sum = 0.0;
  for (double x : v) sum += x;
  s.mean = sum / v.size();
  double var = 0.0;
  for (double x : v) var += (x - s.mean) * (x - s.mean);
  s.std = std::sqrt(var / v.size());
  return s;
}

// The law's structure: its active rows, and its elastic rows as -1 - row (another law than
// one with those rows active or inactive).
std::vector<int> sortedActive(const TableElement& e) {
  std::vector<int> a = e.active;
  for (int r : e.elastic) a.push_back(-1 - r);
  std::sort(a.begin(), a.end());
  return a;
}

bool samePoint(const TableElement& a, const TableElement& b, double tol) {
  return (a.x0 - b.x0).cwiseAbs().maxCoeff() <= tol && (a.d - b.d).cwiseAbs().maxCoeff() <= tol &&
         a.refs.size() == b.refs.size() &&
         (a.refs.size() == 0 || (a.refs - b.refs).cwiseAbs().maxCoeff() <= tol);
}

}  // namespace

bool readTableHeader(const std::string& path, TableHeader* header, std::string* error) {
  // Only the header: opened without blocking (a FIFO), refused unless a regular file.
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0)
    return setError(error, path + ": cannot open table file (" + std::strerror(errno) + ")");
  struct stat st;
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    return setError(error, path + ": not a regular file");
  }
  char data[kTableHeaderBytes];
  std::size_t got = 0;
  while (got < sizeof(data)) {
    const ssize_t r = ::read(fd, data + got, sizeof(data) - got);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) break;
    got += static_cast<std::size_t>(r);
  }
  std::uint64_t trailer = 0;
  const bool long_enough = static_cast<std::size_t>(st.st_size) >= kTableHeaderBytes + 8;
  const bool trailer_read =
      long_enough && ::pread(fd, &trailer, sizeof(trailer), st.st_size - 8) == sizeof(trailer);
  ::close(fd);
  if (got < sizeof(data) || !long_enough)
    return setError(error, path + ": truncated (too short for a table file header)");
  if (!trailer_read) return setError(error, path + ": cannot read its checksum");
  if (std::memcmp(data, kTableMagic, sizeof(kTableMagic)) != 0)
    return setError(error, path + ": not an npe_control table file (bad magic)");
  TableHeader h;
  auto field = [&data](std::size_t at, auto& v) { std::memcpy(&v, data + at, sizeof(v)); };
  field(8, h.version);
  field(12, h.signature);
  field(20, h.horizon);
  field(24, h.theta_size);
  field(28, h.rows);
  field(32, h.count);
  field(36, h.next_id);
  h.file_bytes = static_cast<std::uint64_t>(st.st_size);
  h.checksum = trailer;
  *header = h;
  return true;
}

std::string signatureHex(std::uint64_t signature) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "0x%016llx", static_cast<unsigned long long>(signature));
  return buf;
}

bool saveQueryLog(const std::string& path, const std::vector<TableQuery>& queries,
                  const MpcProblem& problem, std::string* error, std::uint64_t flown_from) {
  const int N = problem.horizon();
  const std::uint32_t nref = 12 * N;
  std::string buf;
  buf.reserve(kQueryHeaderBytes + queries.size() * (1 + kNx + nref + kNd + 1) * 8 + 8);
  buf.append(kQueryMagic, sizeof(kQueryMagic));
  put<std::uint32_t>(buf, kQueryLogVersion);
  put<std::uint64_t>(buf, tableSignature(problem));
  put<std::uint32_t>(buf, N);
  put<std::uint32_t>(buf, kNx);
  put<std::uint32_t>(buf, nref);
  put<std::uint32_t>(buf, kNd);
  put<std::uint64_t>(buf, queries.size());
  put<std::uint64_t>(buf, flown_from);
  for (const TableQuery& q : queries) {
    if (q.refs.size() != static_cast<Eigen::Index>(nref))
      return setError(error, path + ": a query's references do not have 12 N entries");
    put<double>(buf, q.t_s);
    buf.append(reinterpret_cast<const char*>(q.x0.data()), kNx * 8);
    buf.append(reinterpret_cast<const char*>(q.refs.data()), nref * 8);
    buf.append(reinterpret_cast<const char*>(q.d.data()), kNd * 8);
    put<double>(buf, static_cast<double>(q.flown_by));
  }
  put<std::uint64_t>(buf, fnv1a(buf.data(), buf.size()));
  return writeFileAtomically(path, buf, error);
}

bool loadQueryLog(const std::string& path, const MpcProblem& problem,
                  std::vector<TableQuery>& queries, std::string* error, std::uint64_t* flown_from) {
  queries.clear();
  std::string data, why;
  if (!readRegularFile(path, kMaxQueryLogBytes, &data, &why, "query log"))
    return setError(error, path + ": " + why);
  if (data.size() < kQueryHeaderBytes + 8)
    return setError(error, path + ": truncated (too short for a query log header)");
  if (std::memcmp(data.data(), kQueryMagic, sizeof(kQueryMagic)) != 0)
    return setError(error, path + ": not an npe_control query log (bad magic)");
  if (get<std::uint64_t>(data, data.size() - 8) != fnv1a(data.data(), data.size() - 8))
    return setError(error, path + ": checksum mismatch (truncated or corrupt)");
  const auto version = get<std::uint32_t>(data, 8);
  if (version != kQueryLogVersion)
    return setError(error, path + ": query log version " + std::to_string(version) +
                               ", this build reads " + std::to_string(kQueryLogVersion));
  const auto signature = get<std::uint64_t>(data, 12);
  const auto N = get<std::uint32_t>(data, 20), nx = get<std::uint32_t>(data, 24);
  const auto nref = get<std::uint32_t>(data, 28), nd = get<std::uint32_t>(data, 32);
  const auto count = get<std::uint64_t>(data, 36);
  const int horizon = problem.horizon();
  if (static_cast<int>(N) != horizon || nx != kNx || nref != 12u * N || nd != kNd)
    return setError(error, path + ": recorded for horizon " + std::to_string(N) + " (sizes " +
                               std::to_string(nx) + ", " + std::to_string(nref) + ", " +
                               std::to_string(nd) + "), the configuration has horizon " +
                               std::to_string(horizon) + " (sizes 12, " +
                               std::to_string(12 * horizon) + ", 6)");
  if (signature != tableSignature(problem))
    return setError(error, path + ": recorded with another configuration (signature " +
                               signatureHex(signature) + ", the configuration's " +
                               signatureHex(tableSignature(problem)) + ")");
  const std::size_t record = (1 + nx + nref + nd + 1) * 8;
  const std::size_t body = data.size() - kQueryHeaderBytes - 8;
  if (body % record != 0 || body / record != count)
    return setError(error, path + ": record count " + std::to_string(count) +
                               " does not match the file's size");
  std::vector<TableQuery> out(count);
  std::size_t at = kQueryHeaderBytes;
  for (TableQuery& q : out) {
    q.t_s = get<double>(data, at);
    std::memcpy(q.x0.data(), data.data() + at + 8, kNx * 8);
    q.refs.resize(nref);
    std::memcpy(q.refs.data(), data.data() + at + 8 + kNx * 8, nref * 8);
    std::memcpy(q.d.data(), data.data() + at + 8 + (kNx + nref) * 8, kNd * 8);
    const double by = get<double>(data, at + 8 + (kNx + nref + kNd) * 8);
    auto bad = [&](const char* why) {
      return setError(error, path + ": record " + std::to_string(&q - out.data()) + ": " + why);
    };
    if (!std::isfinite(q.t_s) || !q.x0.allFinite() || !q.refs.allFinite() || !q.d.allFinite() ||
        !std::isfinite(by))
      return bad("non-finite values");
    if (!(by >= 0.0 && by < 4294967296.0 && by == std::floor(by)))
      return bad("the id of the element that flew it is not an integer in [0, 2^32)");
    q.flown_by = static_cast<std::uint32_t>(by);
    at += record;
  }
  if (flown_from) *flown_from = get<std::uint64_t>(data, kQueryHeaderBytes - 8);
  queries = std::move(out);
  return true;
}

TableInfo tableInfo(const std::vector<ControllerTable::ElementPtr>& elements,
                    const TableHeader& header, const MpcProblem& problem) {
  TableInfo info;
  info.header = header;
  info.elements = static_cast<int>(elements.size());
  const int ns = problem.numStateRows();
  std::map<std::vector<int>, int> sets;
  std::vector<std::vector<double>> x0(kNx), d(kNd), r1(kRefPerStep);
  for (std::size_t i = 0; i < elements.size(); ++i) {
    const TableElement& e = *elements[i];
    const std::size_t b = e.bytes();
    info.bytes_min = i == 0 ? b : std::min(info.bytes_min, b);
    info.bytes_max = std::max(info.bytes_max, b);
    info.bytes_total += b;
    ++sets[sortedActive(e)];
    const std::size_t na = e.active.size();
    if (info.active_rows_histogram.size() <= na) info.active_rows_histogram.resize(na + 1, 0);
    ++info.active_rows_histogram[na];
    for (int row : e.active)
      (row < ns ? info.active_state_rows_total : info.active_input_rows_total)++;
    for (int j = 0; j < kNx; ++j) x0[j].push_back(e.x0[j]);
    for (int j = 0; j < kNd; ++j) d[j].push_back(e.d[j]);
    for (int j = 0; j < kRefPerStep && j < e.refs.size(); ++j) r1[j].push_back(e.refs[j]);
  }
  for (const auto& kv : sets) info.active_sets.push_back({kv.first, kv.second});
  std::stable_sort(info.active_sets.begin(), info.active_sets.end(),
                   [](const TableInfo::ActiveSet& a, const TableInfo::ActiveSet& b) {
                     return a.elements > b.elements;
                   });
  for (const auto& v : x0) info.x0.push_back(spreadOf(v));
  for (const auto& v : d) info.d.push_back(spreadOf(v));
  for (const auto& v : r1) info.r1.push_back(spreadOf(v));
  if (elements.size() >= 2) {
    std::vector<double> nearest;
    for (std::size_t i = 0; i < elements.size(); ++i) {
      double best = INFINITY;
      for (std::size_t j = 0; j < elements.size(); ++j)
        if (j != i) best = std::min(best, (elements[i]->x0 - elements[j]->x0).squaredNorm());
      nearest.push_back(std::sqrt(best));
    }
    std::sort(nearest.begin(), nearest.end());
    info.nearest_median = nearest[nearest.size() / 2];
    info.nearest_max = nearest.back();
  }
  return info;
}

std::vector<ControllerTable::ElementPtr> mergeElements(
    std::vector<std::vector<ControllerTable::ElementPtr>>& sources, ControllerTable& table,
    const MergeOptions& options, MergeStats* stats) {
  MergeStats s;
  std::vector<ControllerTable::ElementPtr> kept;
  std::map<std::vector<int>, std::vector<const TableElement*>> by_set;
  for (auto& source : sources) {
    for (auto& e : source) {
      ++s.input;
      std::vector<const TableElement*>& same = by_set[sortedActive(*e)];
      bool drop = false;
      for (const TableElement* k : same)
        if (samePoint(*k, *e, options.same_point_tol)) {
          drop = true;
          ++s.same_point;
          break;
        }
      if (!drop && options.drop_served) {
        const Eigen::VectorXd refs = e->nominalRefs();
        for (const TableElement* k : same)
          if (table.validAt(*k, e->x0, refs, e->d)) {
            drop = true;
            ++s.served;
            break;
          }
      }
      if (drop) {
        e.reset();
        continue;
      }
      same.push_back(e.get());
      kept.push_back(std::move(e));
    }
    source.clear();
  }
  for (std::size_t i = 0; i < kept.size(); ++i) kept[i]->id = static_cast<std::uint32_t>(i + 1);
  s.output = static_cast<int>(kept.size());
  if (stats) *stats = s;
  return kept;
}

std::vector<std::vector<int>> validSets(const std::vector<ControllerTable::ElementPtr>& elements,
                                        const std::vector<TableQuery>& queries,
                                        ControllerTable& table, long* checks) {
  std::vector<std::vector<int>> sets(queries.size());
  long n = 0;
  for (std::size_t q = 0; q < queries.size(); ++q) {
    const TableQuery& query = queries[q];
    for (std::size_t i = 0; i < elements.size(); ++i) {
      ++n;
      if (table.validAt(*elements[i], query.x0, query.refs, query.d))
        sets[q].push_back(static_cast<int>(i));
    }
  }
  if (checks) *checks = n;
  return sets;
}

std::vector<int> greedyCover(const std::vector<std::vector<int>>& valid_sets, int num_elements) {
  // Queries each element serves.
  std::vector<std::vector<int>> serves(num_elements);
  for (std::size_t q = 0; q < valid_sets.size(); ++q)
    for (int i : valid_sets[q]) serves[i].push_back(static_cast<int>(q));
  std::vector<char> covered(valid_sets.size(), 0);
  std::vector<int> gain(num_elements);
  // Lazy greedy: a max-heap of (gain, -index); a popped entry whose gain is stale is pushed
  // back with its current gain (gains only decrease).
  std::priority_queue<std::pair<int, int>> heap;
  for (int i = 0; i < num_elements; ++i) {
    gain[i] = static_cast<int>(serves[i].size());
    if (gain[i] > 0) heap.push({gain[i], -i});
  }
  std::vector<int> chosen;
  while (!heap.empty()) {
    const auto top = heap.top();
    heap.pop();
    const int i = -top.second;
    int current = 0;
    for (int q : serves[i]) current += !covered[q];
    if (current == 0) continue;
    if (current < top.first) {
      heap.push({current, -i});
      continue;
    }
    chosen.push_back(i);
    for (int q : serves[i]) covered[q] = 1;
  }
  std::sort(chosen.begin(), chosen.end());
  return chosen;
}

void compactElements(std::vector<ControllerTable::ElementPtr>& elements,
                     const std::vector<TableQuery>& queries, ControllerTable& table,
                     CompactStats* stats, int sample) {
  CompactStats s;
  s.queries = static_cast<long>(queries.size());
  s.input = static_cast<int>(elements.size());
  sample = std::max(sample, 1);
  const int n = static_cast<int>(elements.size());
  // The valid sets of every sample-th query (all with sample 1), and their greedy cover.
  std::vector<TableQuery> sampled;
  for (std::size_t q = 0; q < queries.size(); q += sample) sampled.push_back(queries[q]);
  const std::vector<std::vector<int>> sets = validSets(elements, sampled, table, &s.checks);
  std::vector<char> serving(n, 0), kept(n, 0);
  std::vector<int> coverage(n, 0);
  for (const auto& set : sets)
    for (int i : set) {
      serving[i] = 1;
      ++coverage[i];
    }
  for (int i : greedyCover(sets, n)) kept[i] = 1;
  // Every query: a kept element valid there (from the one that served the previous query:
  // consecutive ticks share one)? If none, and some other element is valid there, keep the
  // one of those that serves the most sampled queries. With sample 1 the cover already
  // serves every served query, and this re-runs the validity tests as ground truth.
  std::vector<int> order;  // kept elements, by index
  for (int i = 0; i < n; ++i)
    if (kept[i]) order.push_back(i);
  std::size_t last = 0;
  for (std::size_t q = 0; q < queries.size(); ++q) {
    const bool is_sampled = q % sample == 0;
    const std::vector<int>* set = is_sampled ? &sets[q / sample] : nullptr;
    if (set && set->empty()) continue;  // served by no element
    const TableQuery& query = queries[q];
    bool found = false;
    for (std::size_t k = 0; k < order.size() && !found; ++k) {
      const std::size_t j = (last + k) % order.size();
      ++s.verify_checks;
      if (table.validAt(*elements[order[j]], query.x0, query.refs, query.d)) {
        found = true;
        last = j;
      }
    }
    if (found) {
      ++s.served;
      continue;
    }
    if (set) {  // the cover serves it: the tests disagree with themselves
      ++s.served;
      ++s.lost;
      continue;
    }
    int best = -1;
    for (int i = 0; i < n; ++i) {
      if (kept[i]) continue;
      ++s.checks;
      if (table.validAt(*elements[i], query.x0, query.refs, query.d)) {
        serving[i] = 1;
        if (best < 0 || coverage[i] > coverage[best]) best = i;
      }
    }
    if (best < 0) continue;
    ++s.served;
    kept[best] = 1;
    order.insert(std::lower_bound(order.begin(), order.end(), best), best);
    last = static_cast<std::size_t>(std::lower_bound(order.begin(), order.end(), best) -
                                    order.begin());
  }
  s.serving = static_cast<int>(std::count(serving.begin(), serving.end(), 1));
  std::vector<ControllerTable::ElementPtr> out;
  for (int i = 0; i < n; ++i)
    if (kept[i]) out.push_back(std::move(elements[i]));
  elements = std::move(out);
  s.output = static_cast<int>(elements.size());
  if (stats) *stats = s;
}

void keepUsedElements(std::vector<ControllerTable::ElementPtr>& elements,
                      const std::vector<TableQuery>& queries, CompactStats* stats) {
  CompactStats s;
  s.queries = static_cast<long>(queries.size());
  s.input = static_cast<int>(elements.size());
  std::map<std::uint32_t, int> index;  // element id -> position
  for (std::size_t i = 0; i < elements.size(); ++i) index[elements[i]->id] = static_cast<int>(i);
  std::vector<char> used(elements.size(), 0);
  for (const TableQuery& q : queries) {
    if (q.flown_by == 0) continue;
    const auto it = index.find(q.flown_by);
    if (it == index.end()) continue;  // learnt during the flight, not in the table
    used[it->second] = 1;
    ++s.served;
  }
  std::vector<ControllerTable::ElementPtr> out;
  for (std::size_t i = 0; i < elements.size(); ++i)
    if (used[i]) out.push_back(std::move(elements[i]));
  elements = std::move(out);
  s.output = s.serving = static_cast<int>(elements.size());
  if (stats) *stats = s;
}

}  // namespace npe
