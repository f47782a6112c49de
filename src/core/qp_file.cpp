#include "npe_control/core/qp_file.h"

#include "npe_control/core/file_util.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <sstream>
#include <stdexcept>
#include <vector>

namespace npe {

namespace {

// Lines without comments and blanks, each remembered with its 1-based line number so
// that every error can point at the line a person has to look at.
struct Line {
  int number;
  std::string text;
};

class Reader {
 public:
  Reader(const std::string& text, const std::string& origin) : origin_(origin) {
    std::istringstream in(text);
    std::string s;
    int number = 0;
    while (std::getline(in, s)) {
      ++number;
      if (!s.empty() && s.back() == '\r') s.pop_back();
      const auto first = s.find_first_not_of(" \t");
      if (first == std::string::npos || s[first] == '#') continue;
      lines_.push_back({number, s});
    }
  }

  [[noreturn]] void fail(const std::string& what) const {
    const int number =
        pos_ < lines_.size() ? lines_[pos_].number : (lines_.empty() ? 0 : lines_.back().number);
    throw std::runtime_error(origin_ + ":" + std::to_string(number) + ": " + what);
  }

  // Next line, split into words.
  std::vector<std::string> words(const std::string& expecting) {
    if (pos_ >= lines_.size()) fail("unexpected end of file, expected " + expecting);
    std::istringstream in(lines_[pos_].text);
    std::vector<std::string> out;
    std::string w;
    while (in >> w) out.push_back(w);
    return out;
  }

  void next() { ++pos_; }

  double number(const std::string& word, const std::string& what) const {
    errno = 0;
    char* end = nullptr;
    const double v = std::strtod(word.c_str(), &end);
    if (end == word.c_str() || *end != '\0' || errno == ERANGE || !std::isfinite(v)) {
      fail("bad number '" + word + "' in " + what);
    }
    return v;
  }

  int count(const std::string& key) {
    const auto w = words("'" + key + " N'");
    if (w.size() != 2 || w[0] != key) fail("expected '" + key + " N'");
    const double v = number(w[1], key);
    if (v < 0 || v != std::floor(v) || v > 1e6) fail("bad " + key + " '" + w[1] + "'");
    next();
    return static_cast<int>(v);
  }

  void keyword(const std::string& key) {
    const auto w = words("'" + key + "'");
    if (w.size() != 1 || w[0] != key) fail("expected '" + key + "'");
    next();
  }

  // One line of exactly out.size() numbers. A zero-length vector's line is blank and was
  // dropped with the comments, so nothing is read for it.
  void row(Eigen::Ref<Eigen::RowVectorXd, 0, Eigen::InnerStride<>> out, const std::string& what) {
    if (out.size() == 0) return;
    const auto w = words(what);
    if (static_cast<Eigen::Index>(w.size()) != out.size()) {
      fail(what + " has " + std::to_string(w.size()) + " numbers, expected " +
           std::to_string(out.size()));
    }
    for (Eigen::Index j = 0; j < out.size(); ++j) out[j] = number(w[j], what);
    next();
  }

  bool done() const { return pos_ >= lines_.size(); }

 private:
  std::string origin_;
  std::vector<Line> lines_;
  std::size_t pos_ = 0;
};

}  // namespace

QpProblem parseQpText(const std::string& text, const std::string& origin) {
  Reader r(text, origin);
  QpProblem p;
  p.n = r.count("n");
  p.m = r.count("m");
  if (p.n == 0) r.fail("n must be > 0");
  p.P.resize(p.n, p.n);
  p.q.resize(p.n);
  p.G.resize(p.m, p.n);
  p.h.resize(p.m);
  p.x_ref.resize(p.n);
  p.lambda_ref.resize(p.m);
  r.keyword("P");
  for (int i = 0; i < p.n; ++i) r.row(p.P.row(i), "row " + std::to_string(i) + " of P");
  r.keyword("q");
  r.row(p.q.transpose(), "q");
  r.keyword("G");
  for (int i = 0; i < p.m; ++i) r.row(p.G.row(i), "row " + std::to_string(i) + " of G");
  r.keyword("h");
  r.row(p.h.transpose(), "h");
  r.keyword("x_ref");
  r.row(p.x_ref.transpose(), "x_ref");
  r.keyword("lambda_ref");
  r.row(p.lambda_ref.transpose(), "lambda_ref");
  const auto w = r.words("'objective_ref VALUE'");
  if (w.size() != 2 || w[0] != "objective_ref") r.fail("expected 'objective_ref VALUE'");
  p.objective_ref = r.number(w[1], "objective_ref");
  r.next();
  if (!r.done()) r.fail("unexpected content after objective_ref");
  std::string name = origin;
  const auto slash = name.find_last_of('/');
  if (slash != std::string::npos) name = name.substr(slash + 1);
  const auto dot = name.rfind(".qp");
  if (dot != std::string::npos && dot + 3 == name.size()) name = name.substr(0, dot);
  p.name = name;
  return p;
}

QpProblem readQpFile(const std::string& path) {
  // Not std::ifstream, which would read devices and FIFOs (see file_util.h).
  // The largest test-set file is 62 kB; 64 MiB leaves room for much bigger problems.
  constexpr std::size_t kMaxQpFileBytes = 64u << 20;
  std::string text, why;
  if (!readRegularFile(path, kMaxQpFileBytes, &text, &why))
    throw std::runtime_error(path + ":0: " + why);
  return parseQpText(text, path);
}

}  // namespace npe
