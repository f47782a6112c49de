// Table files under crashes and bad folders (table_file.h): a process killed with SIGKILL
// at any moment of saveTable() leaves either the old or a new complete file at the path,
// never a partial one; leftover temporary files are not the table; a save that cannot be
// done fails with a one-line reason and leaves the old file as it was.
//
// What is tested is the rename step of the atomic write, which protects against a killed
// process. The fsyncs protect against power loss, which a test cannot produce.
#include "npe_control/core/controller_table.h"
#include "npe_control/core/local_law.h"
#include "npe_control/core/nlp.h"
#include "npe_control/core/settings.h"
#include "npe_control/core/table_file.h"

#include <dirent.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include "../common/test_util.h"

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace npe {
namespace {

using test::kConfig;
const auto readAll = test::readFile;
const auto writeAll = test::writeFile;

// Names in `dir` that start with `prefix` (the table's temporary files).
std::vector<std::string> filesStartingWith(const std::string& dir, const std::string& prefix) {
  std::vector<std::string> out;
  if (DIR* d = ::opendir(dir.c_str())) {
    while (const dirent* e = ::readdir(d)) {
      const std::string name = e->d_name;
      if (name.compare(0, prefix.size(), prefix) == 0) out.push_back(name);
    }
    ::closedir(d);
  }
  return out;
}

class TableCrashTest : public ::testing::Test {
 protected:
  TableCrashTest()
      : settings_(loadSettings(kConfig)), problem_(settings_, settings_.model.horizon) {
    // One real element from an NLP solution; the tables below hold copies of it with
    // distinct ids (the loader refuses duplicate ids), which is all a file test needs.
    NlpSolver nlp(problem_);
    ElementBuilder builder(problem_);
    Vector12 x0 = Vector12::Zero();
    const Eigen::VectorXd refs = problem_.constantReference({0, 0, 1.5}, 0.0);
    EXPECT_EQ(nlp.solve(x0, refs, problem_.UHover()), NlpStatus::kSolved);
    BuildInfo info;
    EXPECT_TRUE(builder.build(x0, refs, Vector6::Zero(), nlp.solution(), element_, info))
        << toString(info.status);
  }

  void SetUp() override {
    // A fresh folder per test: the stray-file checks must see only this test's files.
    const std::string base = ::testing::TempDir() + "npe_table_crash.XXXXXX";
    std::vector<char> buf(base.begin(), base.end());
    buf.push_back('\0');
    const char* made = ::mkdtemp(buf.data());
    ASSERT_NE(made, nullptr);
    dir_ = made;
    path_ = dir_ + "/table.bin";
  }

  void TearDown() override {
    ::chmod(dir_.c_str(), 0755);
    for (const std::string& f : filesStartingWith(dir_, ""))
      if (f != "." && f != "..") std::remove((dir_ + "/" + f).c_str());
    ::rmdir(dir_.c_str());
  }

  // `count` copies of the element, ids first_id, first_id + 1, ...
  std::vector<std::unique_ptr<TableElement>> copies(int count, std::uint32_t first_id) const {
    std::vector<std::unique_ptr<TableElement>> out;
    for (int i = 0; i < count; ++i) {
      out.push_back(std::make_unique<TableElement>(element_));
      out.back()->id = first_id + static_cast<std::uint32_t>(i);
      out.back()->last_used_s = 100.0 - i;
    }
    return out;
  }

  static std::vector<const TableElement*> pointers(
      const std::vector<std::unique_ptr<TableElement>>& v) {
    std::vector<const TableElement*> out;
    for (const auto& e : v) out.push_back(e.get());
    return out;
  }

  // Saves `count` copies to `path` and returns the file's bytes ("" on failure).
  std::string saveCopies(const std::string& path, int count, std::uint32_t first_id) {
    const auto v = copies(count, first_id);
    std::string error;
    EXPECT_TRUE(saveElements(path, pointers(v), first_id + count, problem_, &error)) << error;
    return readAll(path);
  }

  bool loads(const std::string& path, std::string* error) {
    std::vector<ControllerTable::ElementPtr> elements;
    std::uint32_t next_id = 0;
    return loadTable(path, problem_, elements, &next_id, error);
  }

  NpeSettings settings_;
  MpcProblem problem_;
  TableElement element_;
  std::string dir_, path_;
};

TEST_F(TableCrashTest, KilledDuringSaveLeavesOldOrNewCompleteFile) {
  // Three versions, each recognisable by its bytes: the old file (1 element) and the two
  // bigger tables the child alternates between (a save takes a few ms at these sizes).
  const std::string old_bytes = saveCopies(path_, 1, 1);
  const std::string scratch = dir_ + "/versions.bin";
  const std::string new_a = saveCopies(scratch, 12, 10);
  const std::string new_b = saveCopies(scratch, 20, 100);
  std::remove(scratch.c_str());
  ASSERT_FALSE(old_bytes.empty());
  ASSERT_GT(new_a.size(), old_bytes.size());

  // How long one save of the big table takes here, to spread the kills over it.
  const auto big = copies(20, 100);
  const auto t0 = std::chrono::steady_clock::now();
  std::string error;
  ASSERT_TRUE(saveElements(dir_ + "/timing.bin", pointers(big), 120, problem_, &error)) << error;
  const double save_us =
      std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
  std::remove((dir_ + "/timing.bin").c_str());
  const auto small = copies(12, 10);

  constexpr int kTrials = 150;
  std::mt19937 rng(20240606);  // seeded: a failure can be replayed
  std::uniform_real_distribution<double> delay_us(0.0, 3.0 * save_us + 200.0);
  int saw_old = 0, saw_new = 0, killed_mid_save = 0;
  for (int trial = 0; trial < kTrials; ++trial) {
    writeAll(path_, old_bytes);
    const pid_t child = ::fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      // Child: save again and again until killed. _exit: no gtest or static teardown.
      for (int i = 0;; ++i) {
        const auto& v = i % 2 ? big : small;
        if (!saveElements(path_, pointers(v), i % 2 ? 120 : 22, problem_, nullptr)) ::_exit(3);
      }
    }
    std::this_thread::sleep_for(std::chrono::duration<double, std::micro>(delay_us(rng)));
    ::kill(child, SIGKILL);
    int status = 0;
    ASSERT_EQ(::waitpid(child, &status, 0), child);
    ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL)
        << "trial " << trial << ": the child stopped by itself (save failed?)";

    // The path holds one complete version, and it loads.
    const std::string now = readAll(path_);
    ASSERT_TRUE(now == old_bytes || now == new_a || now == new_b)
        << "trial " << trial << ": partial or foreign file of " << now.size() << " bytes";
    ASSERT_TRUE(loads(path_, &error)) << "trial " << trial << ": " << error;
    (now == old_bytes ? saw_old : saw_new)++;

    // A temporary file left by the killed child is not the table: loading the path never
    // reads it, a partial one is refused by the checksum, and a later save works.
    const std::vector<std::string> stray = filesStartingWith(dir_, "table.bin.tmp.");
    for (const std::string& name : stray) {
      const std::string tmp = dir_ + "/" + name;
      const std::string bytes = readAll(tmp);
      if (bytes != new_a && bytes != new_b) {
        EXPECT_FALSE(loads(tmp, &error)) << name << " is partial but loads";
      }
      std::remove(tmp.c_str());
    }
    if (!stray.empty()) ++killed_mid_save;
  }
  ASSERT_TRUE(saveElements(path_, pointers(small), 22, problem_, &error)) << error;
  EXPECT_EQ(readAll(path_), new_a);
  EXPECT_TRUE(filesStartingWith(dir_, "table.bin.tmp.").empty());
  std::printf(
      "[          ] %d kills: %d left the old file, %d a new one; %d mid-save "
      "(temporary file left); one save ~%.0f us\n",
      kTrials, saw_old, saw_new, killed_mid_save, save_us);
  // The kills must really have hit saves in progress, or the test proved nothing. How many
  // do depends on the build (ASan: 12 of 150 here, Release: more), so the bar is a handful.
  EXPECT_GE(killed_mid_save, 5);
}

TEST_F(TableCrashTest, SaveIntoMissingFolderFailsWithOneLineReason) {
  const auto v = copies(1, 1);
  std::string error;
  const std::string missing = dir_ + "/no_such_folder/table.bin";
  EXPECT_FALSE(saveElements(missing, pointers(v), 2, problem_, &error));
  EXPECT_NE(error.find("cannot create"), std::string::npos) << error;
  EXPECT_NE(error.find("No such file or directory"), std::string::npos) << error;
  EXPECT_EQ(error.find('\n'), std::string::npos) << error;
  EXPECT_TRUE(filesStartingWith(dir_, "no_such_folder").empty());
}

TEST_F(TableCrashTest, SaveOntoAFolderFailsAndLeavesNoTemporaryFile) {
  // rename() cannot replace a directory: the temporary file must be removed again.
  const std::string folder = dir_ + "/table.bin";
  ASSERT_EQ(::mkdir(folder.c_str(), 0755), 0);
  const auto v = copies(1, 1);
  std::string error;
  EXPECT_FALSE(saveElements(folder, pointers(v), 2, problem_, &error));
  EXPECT_NE(error.find("rename failed"), std::string::npos) << error;
  EXPECT_EQ(error.find('\n'), std::string::npos) << error;
  EXPECT_TRUE(filesStartingWith(dir_, "table.bin.tmp.").empty());
  ::rmdir(folder.c_str());
}

TEST_F(TableCrashTest, SaveIntoReadOnlyFolderFailsAndKeepsTheOldFile) {
  const std::string old_bytes = saveCopies(path_, 1, 1);
  ASSERT_EQ(::chmod(dir_.c_str(), 0555), 0);
  // Root ignores directory permissions, so the save runs in a child that drops to
  // "nobody" first when the test runs as root; the reason comes back through a pipe.
  int fds[2];
  ASSERT_EQ(::pipe(fds), 0);
  const auto v = copies(5, 10);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    ::close(fds[0]);
    if (::geteuid() == 0 && (::setgid(65534) != 0 || ::setuid(65534) != 0)) ::_exit(2);
    std::string why;
    const bool ok = saveElements(path_, pointers(v), 15, problem_, &why);
    if (::write(fds[1], why.data(), why.size()) < 0) ::_exit(4);
    ::_exit(ok ? 1 : 0);
  }
  ::close(fds[1]);
  std::string why;
  char buf[512];
  for (ssize_t r; (r = ::read(fds[0], buf, sizeof(buf))) > 0;) why.append(buf, r);
  ::close(fds[0]);
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status));
  if (WEXITSTATUS(status) == 2) GTEST_SKIP() << "cannot drop root privileges here";
  EXPECT_EQ(WEXITSTATUS(status), 0) << "the save into a read-only folder succeeded";
  EXPECT_NE(why.find("Permission denied"), std::string::npos) << why;
  EXPECT_EQ(why.find('\n'), std::string::npos) << why;
  EXPECT_EQ(readAll(path_), old_bytes);
  std::string error;
  EXPECT_TRUE(loads(path_, &error)) << error;
  EXPECT_TRUE(filesStartingWith(dir_, "table.bin.tmp.").empty());
}

TEST_F(TableCrashTest, LoadRefusesDevicesFoldersFifosAndOversizeFiles) {
  const std::string folder = dir_ + "/folder.bin", fifo = dir_ + "/fifo.bin";
  ASSERT_EQ(::mkdir(folder.c_str(), 0755), 0);
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  // In a child (test::inChild): a loader that read /dev/zero would fill memory, one that
  // opened the FIFO would block.
  auto refusal = [this](const std::string& path) {
    return test::inChild([&] {
      std::string error;
      return loads(path, &error) ? std::string("loaded") : error;
    });
  };
  const std::vector<std::pair<std::string, std::string>> not_regular = {
      {"/dev/zero", "character device"}, {folder, "directory"}, {fifo, "FIFO"}};
  for (const auto& [path, type] : not_regular) {
    const std::string error = refusal(path);
    EXPECT_EQ(error, path + ": not a regular file (" + type + ")");
    EXPECT_EQ(error.find('\n'), std::string::npos) << error;
  }
  // A sparse file of 64 GiB, far above any table of the shipped configuration: refused
  // from its size, not read.
  saveCopies(path_, 1, 1);
  ASSERT_EQ(::truncate(path_.c_str(), 1ll << 36), 0);
  const std::string error = refusal(path_);
  EXPECT_EQ(error.rfind(path_ + ": too large (68719476736 bytes, limit ", 0), 0u) << error;
  EXPECT_EQ(error.find('\n'), std::string::npos) << error;
  std::remove(path_.c_str());
  EXPECT_EQ(refusal(path_), path_ + ": cannot open table file (No such file or directory)");
}

TEST_F(TableCrashTest, SaveRemovesTemporariesOfDeadProcessesOnly) {
  // A pid that is certainly dead: a child that has exited and been reaped.
  const pid_t dead = ::fork();
  ASSERT_GE(dead, 0);
  if (dead == 0) ::_exit(0);
  ASSERT_EQ(::waitpid(dead, nullptr, 0), dead);
  ASSERT_TRUE(::kill(dead, 0) != 0 && errno == ESRCH);
  const std::string d = std::to_string(dead);
  const std::string me = std::to_string(::getpid()), parent = std::to_string(::getppid());

  // Each save runs in a child, so that the test's own pid is a live process's temporary
  // file like any other; once with an absolute path, once relative to the folder.
  for (const bool relative : {false, true}) {
    SCOPED_TRACE(relative ? "relative path" : "absolute path");
    const std::string stale = "table.bin.tmp." + d;
    const std::vector<std::string> kept = {
        "table.bin.tmp." + me,      "table.bin.tmp." + parent, "table.bin.tmp.abc",
        "table.bin.tmp." + d + "x", "table.bin.tmp.",          "other.tmp.123",
        "other.tmp." + d,           "xtable.bin.tmp." + d,     "table.bin.tmp.0" + d};
    writeAll(dir_ + "/" + stale, "stale");
    for (const auto& name : kept) writeAll(dir_ + "/" + name, "keep");

    const auto v = copies(3, 1);
    const pid_t saver = ::fork();
    ASSERT_GE(saver, 0);
    if (saver == 0) {
      if (relative && ::chdir(dir_.c_str()) != 0) ::_exit(2);
      const bool ok =
          saveElements(relative ? "table.bin" : path_, pointers(v), 4, problem_, nullptr);
      ::_exit(ok ? 0 : 1);
    }
    int status = 0;
    ASSERT_EQ(::waitpid(saver, &status, 0), saver);
    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "the save failed";

    std::string error;
    EXPECT_TRUE(loads(path_, &error)) << error;
    EXPECT_NE(::access((dir_ + "/" + stale).c_str(), F_OK), 0) << stale << " was not removed";
    for (const auto& name : kept) EXPECT_EQ(readAll(dir_ + "/" + name), "keep") << name;
    // Only the names written above are left: the saver's own temporary file was renamed.
    std::vector<std::string> files = filesStartingWith(dir_, "");
    files.erase(std::remove_if(files.begin(), files.end(),
                               [](const std::string& f) { return f == "." || f == ".."; }),
                files.end());
    EXPECT_EQ(files.size(), kept.size() + 1);  // + table.bin
    for (const auto& name : kept) std::remove((dir_ + "/" + name).c_str());
  }
}

}  // namespace
}  // namespace npe
