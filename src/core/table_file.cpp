#include "npe_control/core/table_file.h"

#include "npe_control/core/file_util.h"

#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <sstream>

namespace npe {
namespace {

constexpr char kMagic[8] = {'N', 'P', 'E', 'T', 'A', 'B', 'L', 'E'};

class Writer {
 public:
  template <typename T>
  void put(const T& v) {
    buf_.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  template <typename T>
  void putArray(const T* d, std::size_t n) {
    if (n == 0) return;  // empty L or K: data() may be null (see Reader::getArray)
    buf_.append(reinterpret_cast<const char*>(d), n * sizeof(T));
  }
  void putInts(const std::vector<int>& v) {
    for (int i : v) put<std::int32_t>(i);
  }
  std::string& buffer() { return buf_; }

 private:
  std::string buf_;
};

class Reader {
 public:
  Reader(const std::string& data, std::size_t end) : data_(data), end_(end) {}
  template <typename T>
  bool get(T& v) {
    if (pos_ + sizeof(T) > end_) return false;
    std::memcpy(&v, data_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }
  template <typename T>
  bool getArray(T* d, std::size_t n) {
    if (n > (end_ - pos_) / sizeof(T)) return false;
    // An element with no active rows (or no free inputs) has an empty L (K) whose data() is
    // null, and memcpy(nullptr, ..., 0) is UB (UBSan).
    if (n == 0) return true;
    std::memcpy(d, data_.data() + pos_, n * sizeof(T));
    pos_ += n * sizeof(T);
    return true;
  }
  std::size_t remaining() const { return end_ - pos_; }

 private:
  const std::string& data_;
  std::size_t end_;
  std::size_t pos_ = 0;
};

bool setError(std::string* error, const std::string& msg) {
  if (error) *error = msg;
  return false;
}

constexpr std::size_t kHeaderBytes = sizeof(kMagic) + 4 + 8 + 5 * 4;
constexpr std::size_t kMaxElements = 10000;  // the top of table.max_size's range (settings.h)

// The largest file loadTable() can accept for `p`: kMaxElements elements (a file may hold
// more than this configuration's max_size, see loadTableInto) of the largest size, where
// every input has a row of K and every one of the m rows a row of L (K, dev_u, diag_h and
// the Newton rows: n (nt + 2 + kNu) floats).
std::size_t maxTableFileBytes(const MpcProblem& p) {
  const std::size_t N = p.horizon(), n = p.numInputs(), nt = lawThetaSize(p.horizon());
  const std::size_t m = p.numStateRows() + 2 * n, ne = StateRowLayout(p).entries() * N;
  const std::size_t element = 4 + 8 + 8 * (kNx + kRefPerStep * N + kNd + 2 * n) + 4 + 4 +
                              4 * static_cast<std::size_t>(p.numStateRows()) +
                              m * (4 + 4 * nt + 8 + 4) + 4 * n * (nt + 2 + kNu) +
                              4 * kLinFloatsPerStep * N + 4 * 2 * ne;
  return kHeaderBytes + kMaxElements * element + 8;
}

// The folder of `path`, with a trailing slash.
std::string dirOf(const std::string& path) {
  const auto slash = path.find_last_of('/');
  return slash == std::string::npos ? "./" : path.substr(0, slash + 1);
}

// A process killed between creating "<path>.tmp.<pid>" and the rename leaves that file
// behind. Removes the siblings "<base>.tmp.<pid>" whose process is gone (kill(pid, 0) fails
// with ESRCH); a live process's temporary file (also our own, which the save truncates) and
// any other name are kept. Best effort: errors are ignored.
void removeStaleTemporaries(const std::string& path) {
  const auto slash = path.find_last_of('/');
  const std::string prefix = (slash == std::string::npos ? path : path.substr(slash + 1)) + ".tmp.";
  const std::string dir = dirOf(path);
  DIR* d = ::opendir(dir.c_str());
  if (!d) return;
  while (const dirent* e = ::readdir(d)) {
    const std::string name = e->d_name;
    if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0) continue;
    const std::string digits = name.substr(prefix.size());
    // Only names saveElements() writes: a positive pid in decimal without leading zeros.
    if (digits.size() > 9 || digits[0] == '0' ||
        digits.find_first_not_of("0123456789") != std::string::npos)
      continue;
    const pid_t pid = static_cast<pid_t>(std::stol(digits));
    if (::kill(pid, 0) != 0 && errno == ESRCH) ::unlink((dir + name).c_str());
  }
  ::closedir(d);
}

}  // namespace

std::uint64_t tableSignature(const MpcProblem& p) {
  const NpeSettings& s = p.settings();
  std::uint64_t h = fnv1a(kMagic, sizeof(kMagic));
  auto mix = [&h](double v) { h = fnv1a(&v, sizeof(v), h); };
  mix(p.horizon());
  mix(s.model.dt_s);
  mix(s.model.rk4_substeps);
  mix(s.model.gravity_mps2);
  for (int i = 0; i < 3; ++i) mix(s.model.drag_nspm[i]);
  mix(s.vehicle.mass_kg);
  for (int i = 0; i < 9; ++i) mix(s.vehicle.inertia_kgm2.data()[i]);
  for (int i = 0; i < 12; ++i) mix(s.weights.q[i]);
  for (int i = 0; i < 4; ++i) mix(s.weights.r[i]);
  mix(s.weights.terminal_cost ? 1.0 : 0.0);
  mix(static_cast<double>(kFormulationRevision));
  mix(s.weights.reference_feedforward ? 1.0 : 0.0);
  for (int i = 0; i < 2; ++i) mix(s.weights.feedforward_accel_max_mps2[i]);
  for (int i = 0; i < 3; ++i) mix(s.bounds.velocity_max_mps[i]);
  mix(s.bounds.roll_max_rad);
  mix(s.bounds.pitch_max_rad);
  mix(s.bounds.thrust_min_weight);
  mix(s.bounds.thrust_max_weight);
  for (int i = 0; i < 3; ++i) mix(s.bounds.torque_max_nm[i]);
  // The elastic NLP's penalty is in the laws of its elements (TableElement::elastic).
  if (s.nlp.elastic) {
    mix(s.nlp.elastic_linear);
    mix(s.nlp.elastic_quadratic);
  }
  return h;
}

bool saveElements(const std::string& path, const std::vector<const TableElement*>& elements,
                  std::uint32_t next_id, const MpcProblem& p, std::string* error,
                  const std::vector<double>* importances) {
  if (importances && importances->size() != elements.size())
    return setError(error, path + ": one importance per element expected");
  const int N = p.horizon(), n = p.numInputs(), nt = thetaSize(N);
  const int m = p.numStateRows() + 2 * n, ne = StateRowLayout(p).entries();
  Writer w;
  w.buffer().append(kMagic, sizeof(kMagic));
  w.put<std::uint32_t>(kTableFileVersion);
  w.put<std::uint64_t>(tableSignature(p));
  w.put<std::uint32_t>(N);
  w.put<std::uint32_t>(nt);
  w.put<std::uint32_t>(m);
  w.put<std::uint32_t>(static_cast<std::uint32_t>(elements.size()));
  w.put<std::uint32_t>(next_id);
  for (std::size_t c = 0; c < elements.size(); ++c) {
    const TableElement* e = elements[c];
    if (e->horizon() != N || e->thetaSize() != nt || e->k.size() != n ||
        e->refs.size() != kRefPerStep * N || e->lin.size() != kLinFloatsPerStep * N ||
        e->x_nom.size() != ne * N || e->dev_x.size() != ne * N || e->dev_u.size() != n ||
        e->diag_h.size() != n || e->dev_l.size() != e->L.rows() || e->L.cols() != e->K.cols() ||
        e->newton.rows() != kNu || e->newton.cols() != n)
      return setError(error, path + ": element " + std::to_string(e->id) +
                                 " does not match the problem's sizes");
    w.put<std::uint32_t>(e->id);
    w.put<double>(importances ? (*importances)[c] : e->last_used_s);
    w.putArray(e->x0.data(), kNx);
    w.putArray(e->refs.data(), kRefPerStep * N);
    w.putArray(e->d.data(), kNd);
    w.putArray(e->U.data(), n);
    w.putArray(e->k.data(), n);
    w.put<std::uint32_t>(static_cast<std::uint32_t>(e->active.size()));
    w.putInts(e->active);
    w.put<std::uint32_t>(static_cast<std::uint32_t>(e->elastic.size()));
    w.putInts(e->elastic);
    w.putArray(e->L.data(), e->L.size());
    w.putArray(e->l.data(), e->l.size());
    w.putArray(e->dev_l.data(), e->dev_l.size());
    w.putArray(e->K.data(), e->K.size());
    w.putArray(e->dev_u.data(), n);
    w.putArray(e->lin.data(), e->lin.size());
    w.putArray(e->x_nom.data(), e->x_nom.size());
    w.putArray(e->dev_x.data(), e->dev_x.size());
    w.putArray(e->diag_h.data(), n);
    w.putArray(e->newton.data(), static_cast<std::size_t>(kNu) * n);
  }
  w.put<std::uint64_t>(fnv1a(w.buffer().data(), w.buffer().size()));

  removeStaleTemporaries(path);
  return writeFileAtomically(path, w.buffer(), error);
}

bool saveTable(const std::string& path, const ControllerTable& table, const MpcProblem& p,
               std::string* error) {
  std::vector<const TableElement*> elements;
  for (const auto& e : table.elements()) elements.push_back(e.get());
  return saveElements(path, elements, table.nextId(), p, error);
}

bool loadTable(const std::string& path, const MpcProblem& p,
               std::vector<ControllerTable::ElementPtr>& out, std::uint32_t* next_id_out,
               std::string* error, std::uint64_t* checksum) {
  out.clear();
  // Not std::ifstream, which would read /dev/zero until memory runs out and block on a FIFO;
  // readRegularFile() refuses both, and files larger than any valid table.
  std::string data, why;
  if (!readRegularFile(path, maxTableFileBytes(p), &data, &why, "table file"))
    return setError(error, path + ": " + why);
  if (data.size() < kHeaderBytes + 8)
    return setError(error, path + ": truncated (too short for a header)");
  if (std::memcmp(data.data(), kMagic, sizeof(kMagic)) != 0)
    return setError(error, path + ": not an npe_control table file (bad magic)");
  std::uint64_t stored = 0;
  std::memcpy(&stored, data.data() + data.size() - 8, 8);
  if (stored != fnv1a(data.data(), data.size() - 8))
    return setError(error, path + ": checksum mismatch (truncated or corrupt)");
  Reader r(data, data.size() - 8);
  char magic[8];
  for (char& c : magic) r.get(c);
  std::uint32_t version = 0, N = 0, nt = 0, m = 0, count = 0, next_id = 0;
  std::uint64_t signature = 0;
  r.get(version);
  if (version != kTableFileVersion)
    return setError(error, path + ": format version " + std::to_string(version) +
                               ", this build reads " + std::to_string(kTableFileVersion));
  r.get(signature);
  r.get(N);
  r.get(nt);
  r.get(m);
  r.get(count);
  r.get(next_id);
  if (signature != tableSignature(p))
    return setError(error,
                    path +
                        ": built with another configuration, vehicle or formulation (signature "
                        "mismatch); delete it or use the matching config");
  const int n = p.numInputs();
  const std::uint32_t m_expected = p.numStateRows() + 2 * n;
  if (static_cast<int>(N) != p.horizon() || static_cast<int>(nt) != thetaSize(p.horizon()) ||
      m != m_expected)
    return setError(error, path + ": sizes do not match the configuration");
  const StateRowLayout layout(p);
  const int ne = layout.entries() * static_cast<int>(N), ns = p.numStateRows();
  std::vector<ControllerTable::ElementPtr> elements;
  std::vector<char> pinned;
  for (std::uint32_t c = 0; c < count; ++c) {
    const std::string where = path + ": element " + std::to_string(c) + ": ";
    auto e = std::make_unique<TableElement>();
    e->refs.resize(kRefPerStep * N);
    e->U.resize(n);
    e->k.resize(n);
    std::uint32_t na = 0;
    bool ok = r.get(e->id) && r.get(e->last_used_s) && r.getArray(e->x0.data(), kNx) &&
              r.getArray(e->refs.data(), kRefPerStep * N) && r.getArray(e->d.data(), kNd) &&
              r.getArray(e->U.data(), n) && r.getArray(e->k.data(), n) && r.get(na);
    if (!ok || na > m) return setError(error, where + "truncated or bad active-row count");
    std::vector<char> seen(m, 0);
    e->active.resize(na);
    for (std::uint32_t i = 0; i < na; ++i) {
      std::int32_t v = -1;
      if (!r.get(v) || v < 0 || static_cast<std::uint32_t>(v) >= m || seen[v])
        return setError(error, where + "bad active row indices");
      seen[v] = 1;
      e->active[i] = v;
    }
    // Elastic rows: state rows, ascending, none active (a row is a penalty or a constraint).
    std::uint32_t nel = 0;
    if (!r.get(nel) || nel > static_cast<std::uint32_t>(ns))
      return setError(error, where + "truncated or bad elastic-row count");
    e->elastic.resize(nel);
    for (std::uint32_t i = 0; i < nel; ++i) {
      std::int32_t v = -1;
      if (!r.get(v) || v < 0 || v >= ns || seen[v] || (i > 0 && v <= e->elastic[i - 1]))
        return setError(error, where + "bad elastic row indices");
      e->elastic[i] = v;
    }
    // No input may have both bounds active (they cannot hold at once).
    for (int j = 0; j < n; ++j)
      if (seen[ns + j] && seen[ns + n + j])
        return setError(error, where + "both bounds of an input active");
    pinnedInputs(*e, ns, pinned);
    const int free_inputs = static_cast<int>(std::count(pinned.begin(), pinned.end(), 0));
    e->L.resize(na, lawThetaSize(N));
    e->l.resize(na);
    e->dev_l.resize(na);
    e->K.resize(free_inputs, lawThetaSize(N));
    e->dev_u.resize(n);
    e->lin.resize(kLinFloatsPerStep * N);
    e->x_nom.resize(ne);
    e->dev_x.resize(ne);
    e->diag_h.resize(n);
    e->newton.resize(kNu, n);
    ok = r.getArray(e->L.data(), e->L.size()) && r.getArray(e->l.data(), na) &&
         r.getArray(e->dev_l.data(), na) && r.getArray(e->K.data(), e->K.size()) &&
         r.getArray(e->dev_u.data(), n) && r.getArray(e->lin.data(), e->lin.size()) &&
         r.getArray(e->x_nom.data(), ne) && r.getArray(e->dev_x.data(), ne) &&
         r.getArray(e->diag_h.data(), n) &&
         r.getArray(e->newton.data(), static_cast<std::size_t>(kNu) * n);
    if (!ok) return setError(error, where + "truncated");
    // Deviation bounds are >= 0 (NaN fails the comparisons).
    auto nonNegative = [](const Eigen::VectorXf& v) {
      return v.size() == 0 || v.minCoeff() >= 0.0f;
    };
    if (!e->x0.allFinite() || !e->refs.allFinite() || !e->d.allFinite() || !e->U.allFinite() ||
        !e->k.allFinite() || !e->K.allFinite() || !e->L.allFinite() || !e->l.allFinite() ||
        !e->lin.allFinite() || !e->x_nom.allFinite() || !e->diag_h.allFinite() ||
        !e->newton.allFinite() || !e->dev_l.allFinite() || !e->dev_u.allFinite() ||
        !e->dev_x.allFinite() || !nonNegative(e->dev_l) || !nonNegative(e->dev_u) ||
        !nonNegative(e->dev_x) || !std::isfinite(e->last_used_s) ||
        !(e->diag_h.minCoeff() > 0.0f) || e->id == 0)
      return setError(error, where + "non-finite or invalid values");
    // saveTable() never writes a duplicate id or an id >= next_id (the table assigns ids from
    // next_id), so such a file is corrupt; accepted, the next learned element would reuse a
    // loaded element's id in the status and the markers.
    if (e->id >= next_id) return setError(error, where + "id not below the file's next id");
    for (const auto& other : elements)
      if (other->id == e->id) return setError(error, where + "duplicate element id");
    e->prepareScreening(p);
    if (!e->screeningFinite()) return setError(error, where + "non-finite or invalid values");
    elements.push_back(std::move(e));
  }
  if (r.remaining() != 0) return setError(error, path + ": trailing bytes after the elements");
  out = std::move(elements);
  if (next_id_out) *next_id_out = next_id;
  if (checksum) *checksum = stored;
  return true;
}

bool loadTableInto(const std::string& path, const MpcProblem& p, ControllerTable& table,
                   std::string* error, std::uint64_t* checksum) {
  std::vector<ControllerTable::ElementPtr> elements;
  std::uint32_t next_id = 1;
  if (!loadTable(path, p, elements, &next_id, error, checksum)) return false;
  // Insert back to front so the file's LRU order is kept; keep importances.
  // When the file holds more elements than the table has room for (table.max_size lowered
  // since the save), start at the last element that fits, so that the most recently used
  // elements are kept and the least recently used ones dropped.
  const std::size_t room = static_cast<std::size_t>(std::max(0, table.maxSize() - table.size()));
  const std::size_t keep = std::min(elements.size(), room);
  for (std::size_t i = keep; i-- > 0;) {
    const double last_used = elements[i]->last_used_s;
    TableElement* raw = elements[i].get();
    table.insert(std::move(elements[i]), last_used);
    raw->last_used_s = last_used;
  }
  table.setNextId(std::max(next_id, table.nextId()));
  return true;
}

}  // namespace npe
