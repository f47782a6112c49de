// Background table saves (TableSaver, NpeScheduler::requestSave) and the freeing of dropped
// elements off the query thread. Ground truth: the saved file read back, allocation counts on
// the query thread, and the saver's own free count (ASan and TSan runs check the lifetimes).
#include "npe_control/core/local_law.h"
#include "npe_control/core/nlp.h"
#include "npe_control/core/npe_scheduler.h"
#include "npe_control/core/table_file.h"
#include "npe_control/core/table_saver.h"

#include <gtest/gtest.h>

#include "../common/test_util.h"

#include <chrono>
#include <cstdio>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "../common/alloc_counter.h"

namespace npe {
namespace {

double msSince(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t).count();
}

// A table file of `count` copies (ids 1..count) of one real element: hover at 1 m.
std::string writeTable(const NpeSettings& s, int count, const std::string& name) {
  const MpcProblem problem(s, s.model.horizon);
  NlpSolver nlp(problem);
  ElementBuilder builder(problem);
  Vector12 x0 = Vector12::Zero();
  x0[kPz] = 1.0;
  const Eigen::VectorXd refs = problem.constantReference({0.0, 0.0, 1.0}, 0.0);
  EXPECT_EQ(nlp.solve(x0, refs, problem.UHover()), NlpStatus::kSolved);
  TableElement e;
  BuildInfo info;
  EXPECT_TRUE(builder.build(x0, refs, Vector6::Zero(), nlp.solution(), e, info));
  std::vector<std::unique_ptr<TableElement>> copies;
  std::vector<const TableElement*> view;
  for (int i = 0; i < count; ++i) {
    copies.push_back(std::make_unique<TableElement>(e));
    copies.back()->id = static_cast<std::uint32_t>(i + 1);
    copies.back()->last_used_s = count - i;
    view.push_back(copies.back().get());
  }
  const std::string path = ::testing::TempDir() + name;
  std::string error;
  EXPECT_TRUE(saveElements(path, view, count + 1, problem, &error)) << error;
  return path;
}

// The query thread keeps ticking while a 500-element table is written: the save's snapshot
// is the table at the request, elements cleared during the save are freed only after it,
// and the query thread allocates nothing. Also prints its worst tick against the time a
// save on the query thread would have blocked it (the node's npe/save_table before).
TEST(TableSaver, ASaveRunsBesideTheTicksAndFreesNothingItMayRead) {
  NpeSettings s = test::shipped();
  s.table.max_size = 600;
  const int count = 500;
  const std::string in = writeTable(s, count, "npe_saver_in.bin");
  const std::string out = ::testing::TempDir() + "npe_saver_out.bin";
  SchedulerOptions opt;
  opt.mode = WorkerMode::kThreaded;
  opt.control_dt_s = 0.005;
  NpeScheduler sched(s, opt);
  std::string error;
  ASSERT_TRUE(sched.loadTable(in, &error)) << error;
  ASSERT_EQ(sched.table().size(), count);
  Vector12 x = Vector12::Zero();
  x[kPz] = 1.0;
  const Eigen::VectorXd refs = sched.problem().constantReference({0.0, 0.0, 1.0}, 0.0);
  for (int i = 0; i < 20; ++i) sched.step(x, refs, i * 0.005);  // warm up

  countThisThread();
  g_allocations = 0;
  g_count_allocations = true;
  ASSERT_TRUE(sched.requestSave(out.c_str()));
  EXPECT_FALSE(sched.requestSave(out.c_str()));  // one at a time
  double worst_ms = 0.0;
  bool ok = false, done = false, cleared = false;
  char message[256] = {0};
  int ticks = 0;
  for (; ticks < 4000 && !done; ++ticks) {
    const auto t0 = std::chrono::steady_clock::now();
    sched.step(x, refs, (20 + ticks) * 0.005);
    if (ticks == 2) {
      sched.clearTable();  // while the saver reads the elements
      cleared = true;
    }
    done = sched.takeSaveResult(ok, message, sizeof(message));
    worst_ms = std::max(worst_ms, msSince(t0));
    std::this_thread::sleep_for(std::chrono::microseconds(500));
  }
  g_count_allocations = false;
  EXPECT_EQ(g_allocations.load(), 0) << "the query thread allocated";
  ASSERT_TRUE(done);
  ASSERT_TRUE(cleared);
  EXPECT_TRUE(ok) << message;
  EXPECT_EQ(std::string(message), "saved 500 elements to " + out);
  for (const auto& e : sched.table().elements())  // only what was learnt since the clear
    EXPECT_GT(e->id, static_cast<std::uint32_t>(count));
  EXPECT_EQ(sched.saver().savesDone(), 1);
  // The cleared elements are freed after the save, once handed over by a tick.
  for (int i = 0; i < 2000 && sched.saver().freed() < count; ++i) {
    sched.step(x, refs, (20 + ticks + i) * 0.005);
    std::this_thread::sleep_for(std::chrono::microseconds(500));
  }
  EXPECT_EQ(sched.saver().freed(), count);

  const MpcProblem problem(s, s.model.horizon);
  std::vector<ControllerTable::ElementPtr> loaded;
  std::uint32_t next_id = 0;
  ASSERT_TRUE(loadTable(out, problem, loaded, &next_id, &error)) << error;
  ASSERT_EQ(static_cast<int>(loaded.size()), count);
  EXPECT_EQ(next_id, static_cast<std::uint32_t>(count + 1));
  for (int i = 0; i < count; ++i) EXPECT_EQ(loaded[i]->id, static_cast<std::uint32_t>(i + 1));

  // The same save on the query thread, for the comparison.
  NpeScheduler again(s, opt);
  ASSERT_TRUE(again.loadTable(in, &error)) << error;
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_TRUE(again.saveTable(out, &error)) << error;
  const double inline_ms = msSince(t0);
  std::printf(
      "SAVE 500 elements: the query thread's worst tick %.3f ms during a background "
      "save (%d ticks); a save on the query thread blocks it %.1f ms\n",
      worst_ms, ticks, inline_ms);
  std::remove(in.c_str());
  std::remove(out.c_str());
}

// A failed save reports its reason once, and the saver takes the next one.
TEST(TableSaver, AFailedSaveReportsItsReasonAndTheNextOneRuns) {
  const NpeSettings& s = test::shipped();
  const MpcProblem problem(s, s.model.horizon);
  ControllerTable table(problem, 10);
  TableSaver saver(problem, 10);
  const std::string bad = ::testing::TempDir() + "no_such_folder/table.bin";
  ASSERT_TRUE(saver.startSave(table, bad.c_str()));
  bool ok = true;
  char message[256];
  while (!saver.takeResult(ok, message, sizeof(message)))
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  EXPECT_FALSE(ok);
  EXPECT_NE(std::string(message).find("no_such_folder"), std::string::npos) << message;
  EXPECT_FALSE(saver.takeResult(ok, message, sizeof(message)));  // once
  const std::string good = ::testing::TempDir() + "npe_saver_empty.bin";
  ASSERT_TRUE(saver.startSave(table, good.c_str()));
  while (!saver.takeResult(ok, message, sizeof(message)))
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  EXPECT_TRUE(ok) << message;
  EXPECT_FALSE(saver.startSave(table, ""));  // no path
  std::remove(good.c_str());
}

}  // namespace
}  // namespace npe
