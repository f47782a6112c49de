/// @file test_util.h
/// Helpers shared by the unit tests: the shipped configuration, simple states, files.
#pragma once

#include "npe_control/core/model.h"
#include "npe_control/core/settings.h"

#include <gtest/gtest.h>

#include <dirent.h>
#include <poll.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <functional>
#include <iterator>
#include <string>
#include <vector>

namespace npe {
namespace test {

/// The shipped config/npe.yaml of this source tree (NPE_SOURCE_DIR is a compile definition).
const std::string kConfig = std::string(NPE_SOURCE_DIR) + "/config/npe.yaml";

/// The shipped settings, loaded once.
inline const NpeSettings& shipped() {
  static const NpeSettings s = loadSettings(kConfig);
  return s;
}

/// At rest and level at position p with the given yaw.
inline Vector12 hoverState(const Eigen::Vector3d& p, double yaw) {
  Vector12 x = Vector12::Zero();
  x.segment<3>(kPx) = p;
  x[kYaw] = yaw;
  return x;
}

/// The whole file as bytes ("" if it cannot be read).
inline std::string readFile(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

/// Replaces the file with `bytes`.
inline void writeFile(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f << bytes;
}

/// A fresh folder under the gtest temporary directory, removed with its files (and empty
/// subfolders) when destroyed.
class ScratchDir {
 public:
  ScratchDir() {
    std::string templ = ::testing::TempDir() + "npe_scratch.XXXXXX";
    if (::mkdtemp(&templ[0]) == nullptr) std::abort();
    path_ = templ;
  }
  ~ScratchDir() {
    if (DIR* d = ::opendir(path_.c_str())) {
      std::vector<std::string> names;
      while (const dirent* e = ::readdir(d)) names.push_back(e->d_name);
      ::closedir(d);
      for (const std::string& name : names) {
        if (name == "." || name == "..") continue;
        const std::string f = path_ + "/" + name;
        if (::unlink(f.c_str()) != 0) ::rmdir(f.c_str());
      }
    }
    ::rmdir(path_.c_str());
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  /// The folder's path (no trailing slash).
  const std::string& path() const { return path_; }
  /// `name` inside the folder.
  std::string operator/(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

/// Runs `run` in a forked child and returns the string it returned (or "exception: <what>"),
/// or "timed out" if it has not finished within `timeout_s` (the child is then killed): a
/// loader that blocks on a FIFO or reads /dev/zero fails the test instead of hanging it.
/// Outside sanitizer builds the child's address space is capped at 2 GiB, so that a reader
/// filling memory fails in the child rather than exhausting the machine.
inline std::string inChild(const std::function<std::string()>& run, double timeout_s = 5.0) {
  int fds[2];
  if (::pipe(fds) != 0) return "pipe failed";
  const pid_t child = ::fork();
  if (child < 0) {
    ::close(fds[0]);
    ::close(fds[1]);
    return "fork failed";
  }
  if (child == 0) {
    ::close(fds[0]);
#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
    const rlimit cap{rlim_t{2} << 30, rlim_t{2} << 30};  // sanitizers reserve far more
    ::setrlimit(RLIMIT_AS, &cap);
#endif
    std::string out;
    try {
      out = run();
    } catch (const std::exception& e) {
      out = std::string("exception: ") + e.what();
    } catch (...) {
      out = "unknown exception";
    }
    for (std::size_t done = 0; done < out.size();) {
      const ssize_t w = ::write(fds[1], out.data() + done, out.size() - done);
      if (w <= 0) break;
      done += static_cast<std::size_t>(w);
    }
    ::_exit(0);  // no gtest or static teardown in the child
  }
  ::close(fds[1]);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  std::string out;
  bool timed_out = false;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
                          deadline - std::chrono::steady_clock::now())
                          .count();
    pollfd p{fds[0], POLLIN, 0};
    const int r = left > 0 ? ::poll(&p, 1, static_cast<int>(left)) : 0;
    if (r < 0 && errno == EINTR) continue;
    if (r == 0) timed_out = true;
    if (r <= 0) break;
    char buf[4096];
    const ssize_t n = ::read(fds[0], buf, sizeof(buf));
    if (n <= 0) break;  // end of file: the child is done
    out.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fds[0]);
  if (timed_out) ::kill(child, SIGKILL);
  int status = 0;
  ::waitpid(child, &status, 0);
  if (timed_out) return "timed out";
  if (!WIFEXITED(status)) return "child killed by signal " + std::to_string(WTERMSIG(status));
  return out;
}

}  // namespace test
}  // namespace npe
