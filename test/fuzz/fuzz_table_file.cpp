// libFuzzer target: arbitrary bytes as a table file (table_file.h). The loader must never
// crash, hang or leak, and must never accept garbage silently: whenever it accepts a file,
// the elements must be internally consistent, usable by the table's query, and saving them
// again must give back exactly the bytes that were read (so nothing in the file was
// ignored). Built and run by scripts/fuzz.
//
// The file carries a checksum over everything, so random mutations almost always stop at
// the checksum test. Each input is therefore loaded twice: as it is (that exercises the
// header, magic and checksum tests), and with its trailing checksum recomputed (that lets
// mutations reach the element parser). The fixed-up copy is loaded for the shipped config
// (horizon N) and for the same config with horizon 1, whose elements are small enough for
// the fuzzer to mutate their structure within its length limit.
#include "npe_control/core/controller_table.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/table_file.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <memory>
#include <set>
#include <string>
#include <vector>

namespace npe {
namespace {

// Reports a broken invariant the way libFuzzer expects (a crash with a reason).
#define FUZZ_CHECK(cond, msg)                                                 \
  do {                                                                        \
    if (!(cond)) {                                                            \
      std::fprintf(stderr, "fuzz_table_file: %s failed: %s\n", #cond, (msg)); \
      std::abort();                                                           \
    }                                                                         \
  } while (0)

// The file format's checksum (FNV-1a 64 over all bytes before it), to fix up inputs.
std::uint64_t fnv1a(const unsigned char* p, std::size_t n) {
  std::uint64_t h = 1469598103934665603ull;
  for (std::size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}

// tmpfs where available: saveElements() fsyncs, which would dominate the run time on disk.
std::string tempDir() {
  if (::access("/dev/shm", W_OK) == 0) return "/dev/shm/";
  const char* t = std::getenv("TMPDIR");
  return std::string(t && *t ? t : "/tmp") + "/";
}

struct Context {
  NpeSettings settings = loadSettings(defaultConfigPath());
  MpcProblem full{settings, settings.model.horizon};
  MpcProblem short_horizon{settings, 1};
  std::string in_path = tempDir() + "npe_fuzz_table_in." + std::to_string(::getpid());
  std::string out_path = tempDir() + "npe_fuzz_table_out." + std::to_string(::getpid());
};

Context& context() {
  static Context* c = [] {
    auto* made = new Context();  // never destroyed: no exit-time ordering issues
    std::atexit([] {             // but leave no files behind in /dev/shm
      std::remove(context().in_path.c_str());
      std::remove(context().out_path.c_str());
    });
    return made;
  }();
  return *c;
}

void writeFile(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  FUZZ_CHECK(f.good(), "cannot write the temporary input file");
}

std::string readFile(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

void checkElement(const TableElement& e, const MpcProblem& p) {
  const int N = p.horizon(), n = p.numInputs(), nt = thetaSize(N);
  const int m = p.numStateRows() + 2 * n, ne = StateRowLayout(p).entries() * N;
  FUZZ_CHECK(e.id != 0, "id 0 is reserved for the intermediate controller");
  FUZZ_CHECK(std::isfinite(e.last_used_s), "importance");
  FUZZ_CHECK(e.x0.allFinite(), "x0");
  FUZZ_CHECK(e.refs.size() == kRefPerStep * N && e.refs.allFinite(), "refs");
  FUZZ_CHECK(e.U.size() == n && e.U.allFinite(), "U");
  FUZZ_CHECK(e.k.size() == n && e.k.allFinite(), "k");
  FUZZ_CHECK(e.diag_h.size() == n && e.diag_h.allFinite() && e.diag_h.minCoeff() > 0.0f, "diag_h");
  FUZZ_CHECK(e.horizon() == N && e.thetaSize() == nt, "sizes");
  const int na = static_cast<int>(e.active.size());
  std::vector<char> seen(m, 0);
  for (int r : e.active) {
    FUZZ_CHECK(r >= 0 && r < m && !seen[r], "active row index");
    seen[r] = 1;
  }
  std::vector<char> pinned;
  pinnedInputs(e, p.numStateRows(), pinned);
  const int free_inputs = static_cast<int>(std::count(pinned.begin(), pinned.end(), 0));
  FUZZ_CHECK(e.K.rows() == free_inputs && e.K.cols() == lawThetaSize(N) && e.K.allFinite(), "K");
  FUZZ_CHECK(e.L.rows() == na && e.L.cols() == lawThetaSize(N) && e.L.allFinite(), "L");
  FUZZ_CHECK(e.l.size() == na && e.l.allFinite(), "l");
  FUZZ_CHECK(e.lin.size() == kLinFloatsPerStep * N && e.lin.allFinite(), "lin");
  FUZZ_CHECK(e.x_nom.size() == ne && e.x_nom.allFinite(), "x_nom");
  FUZZ_CHECK(e.newton.rows() == kNu && e.newton.cols() == n && e.newton.allFinite(), "newton");
  FUZZ_CHECK(e.dev_l.size() == na && e.dev_u.size() == n && e.dev_x.size() == ne, "dev sizes");
  FUZZ_CHECK((na == 0 || e.dev_l.minCoeff() >= 0.0f) && e.dev_u.minCoeff() >= 0.0f &&
                 e.dev_x.minCoeff() >= 0.0f,
             "deviation bounds");
  FUZZ_CHECK(e.screeningPrepared(), "screening not prepared");
}

// One load of `bytes` for problem `p`, and every check of an accepted file.
void loadAndCheck(const std::string& bytes, const MpcProblem& p) {
  Context& c = context();
  writeFile(c.in_path, bytes);
  std::vector<ControllerTable::ElementPtr> elements;
  std::uint32_t next_id = 0;
  std::string error;
  const bool ok = loadTable(c.in_path, p, elements, &next_id, &error);
  if (!ok) {
    FUZZ_CHECK(elements.empty(), "a refused file must leave no elements");
    FUZZ_CHECK(!error.empty() && error.find('\n') == std::string::npos,
               "a refusal needs a one-line reason");
    return;
  }
  std::set<std::uint32_t> ids;
  for (const auto& e : elements) {
    FUZZ_CHECK(e != nullptr, "null element");
    checkElement(*e, p);
    FUZZ_CHECK(ids.insert(e->id).second, "duplicate element id");
    FUZZ_CHECK(e->id < next_id, "next_id must exceed every id (else new ids collide)");
  }

  // Nothing ignored: the accepted elements saved again are the very same bytes.
  std::vector<const TableElement*> raw;
  for (const auto& e : elements) raw.push_back(e.get());
  FUZZ_CHECK(saveElements(c.out_path, raw, next_id, p, &error), error.c_str());
  FUZZ_CHECK(readFile(c.out_path) == bytes, "accepted file does not round-trip bit for bit");

  // Usable: load into a small table (exercises the LRU cut) and query at an element's own
  // nominal point; the query must not crash and must give a finite command.
  ControllerTable table(p, 2);
  FUZZ_CHECK(loadTableInto(c.in_path, p, table, &error), error.c_str());
  FUZZ_CHECK(table.size() == std::min<int>(2, static_cast<int>(elements.size())), "table size");
  for (int i = 0; i < table.size(); ++i)
    FUZZ_CHECK(table.elements()[i]->id == elements[i]->id,
               "loadTableInto must keep the most recently used elements, in order");
  if (!elements.empty()) {
    const QueryResult q =
        table.query(elements[0]->x0, elements[0]->nominalRefs(), Vector6::Zero(), 1.0);
    FUZZ_CHECK(!q.found || q.u.allFinite(), "non-finite command from a loaded element");
  }
}

}  // namespace
}  // namespace npe

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  npe::Context& c = npe::context();
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  npe::loadAndCheck(bytes, c.full);
  if (size >= 8) {
    std::string fixed = bytes;
    const std::uint64_t sum =
        npe::fnv1a(reinterpret_cast<const unsigned char*>(fixed.data()), size - 8);
    std::memcpy(&fixed[size - 8], &sum, 8);
    npe::loadAndCheck(fixed, c.full);
    npe::loadAndCheck(fixed, c.short_horizon);
  }
  return 0;
}
