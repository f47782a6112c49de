// RateLoop on a fake clock: passes on the deadlines start + k period whatever each pass
// costs, an overrun skips the lost periods (deadlines worked out by hand), lateness and
// pass times measured exactly.
#include "npe_control/core/rate_loop.h"

#include <gtest/gtest.h>

#include <chrono>
#include <vector>

namespace npe {
namespace {

using std::chrono::microseconds;
using std::chrono::milliseconds;

// Time moves only when a pass works (advance()) or the loop sleeps; a sleep may be made to
// oversleep.
struct FakeClock {
  using time_point = std::chrono::steady_clock::time_point;
  using duration = std::chrono::steady_clock::duration;
  static time_point now() { return current; }
  static void sleepUntil(time_point t) {
    if (t > current) current = t;
    current += oversleep;
  }
  static void advance(duration d) { current += d; }
  static time_point current;
  static duration oversleep;
};
FakeClock::time_point FakeClock::current{};
FakeClock::duration FakeClock::oversleep{};

const FakeClock::time_point kStart = FakeClock::time_point(std::chrono::seconds(1000));

class RateLoopTest : public ::testing::Test {
 protected:
  void SetUp() override {
    FakeClock::current = kStart;
    FakeClock::oversleep = FakeClock::duration::zero();
  }
};

// Runs `work.size()` passes of the given durations; returns when each pass started
// (relative to the start).
std::vector<microseconds> runPasses(RateLoop<FakeClock>& loop,
                                    const std::vector<microseconds>& work) {
  std::vector<microseconds> woke;
  std::size_t i = 0;
  loop.run([&] { return i < work.size(); },
           [&](FakeClock::time_point t) {
             woke.push_back(std::chrono::duration_cast<microseconds>(t - kStart));
             FakeClock::advance(work[i++]);
           });
  return woke;
}

TEST_F(RateLoopTest, PeriodIsTheRatesInverseOnTheClocksResolution) {
  EXPECT_EQ(RateLoop<FakeClock>(200.0).period(), milliseconds(5));
  EXPECT_EQ(RateLoop<FakeClock>(1000.0).period(), microseconds(1000));
  EXPECT_EQ(RateLoop<FakeClock>(3.0).period(),
            std::chrono::nanoseconds(333333333));  // rounded down
}

TEST_F(RateLoopTest, PassesStartOnTheDeadlinesWhateverTheyCost) {
  RateLoop<FakeClock> loop(200.0);
  const std::vector<microseconds> woke =
      runPasses(loop, {microseconds(100), microseconds(4900), microseconds(5000), microseconds(1),
                       microseconds(2500)});
  // A pass that ends exactly on the next deadline is on time: the next one starts then.
  EXPECT_EQ(woke,
            (std::vector<microseconds>{microseconds(0), microseconds(5000), microseconds(10000),
                                       microseconds(15000), microseconds(20000)}));
  EXPECT_EQ(loop.stats().misses, 0);
  EXPECT_EQ(loop.stats().worst_tick_ms, 5.0);
  EXPECT_EQ(loop.stats().last_tick_ms, 2.5);
  EXPECT_EQ(loop.stats().worst_wakeup_late_ms, 0.0);
  EXPECT_EQ(loop.deadline() - kStart, microseconds(25000));
}

// Pass 1 (from 5 ms) takes 12 ms: it ends at 17 ms, past the deadlines at 10 and 15 ms; the
// loop skips them and wakes at 20 ms (not at 10 and 15 ms in a burst). Pass 3 (from 25 ms)
// takes 5.5 ms: it ends at 30.5 ms, past the deadline at 30 ms; the next pass is at 35 ms.
TEST_F(RateLoopTest, AnOverrunSkipsTheLostPeriods) {
  RateLoop<FakeClock> loop(200.0);
  const std::vector<microseconds> woke =
      runPasses(loop, {microseconds(1000), microseconds(12000), microseconds(1000),
                       microseconds(5500), microseconds(1000)});
  EXPECT_EQ(woke,
            (std::vector<microseconds>{microseconds(0), microseconds(5000), microseconds(20000),
                                       microseconds(25000), microseconds(35000)}));
  EXPECT_EQ(loop.stats().misses, 2);
  EXPECT_EQ(loop.stats().worst_tick_ms, 12.0);
  EXPECT_EQ(loop.stats().worst_wakeup_late_ms, 0.0);  // skipped deadlines are not "late"
}

TEST_F(RateLoopTest, LateWakeUpsAreMeasuredAndDoNotShiftTheDeadlines) {
  FakeClock::oversleep = microseconds(300);
  RateLoop<FakeClock> loop(200.0);
  const std::vector<microseconds> woke =
      runPasses(loop, {microseconds(1000), microseconds(1000), microseconds(1000)});
  // The first pass starts at once; each later one 0.3 ms after its deadline, the deadlines
  // themselves staying at 5 and 10 ms.
  EXPECT_EQ(woke,
            (std::vector<microseconds>{microseconds(0), microseconds(5300), microseconds(10300)}));
  EXPECT_DOUBLE_EQ(loop.stats().wakeup_late_ms, 0.3);
  EXPECT_DOUBLE_EQ(loop.stats().worst_wakeup_late_ms, 0.3);
  EXPECT_EQ(loop.stats().misses, 0);
}

TEST_F(RateLoopTest, TheStepsAloneGiveTheSameArithmetic) {
  RateLoop<FakeClock> loop(100.0);  // 10 ms
  loop.start(kStart);
  EXPECT_EQ(loop.deadline(), kStart);
  loop.begin(kStart + microseconds(2000));
  EXPECT_DOUBLE_EQ(loop.stats().wakeup_late_ms, 2.0);
  EXPECT_FALSE(loop.end(kStart + milliseconds(10)));  // on the deadline: not a miss
  EXPECT_EQ(loop.deadline(), kStart + milliseconds(10));
  EXPECT_DOUBLE_EQ(loop.stats().last_tick_ms, 8.0);
  loop.begin(kStart + milliseconds(10));
  EXPECT_TRUE(loop.end(kStart + milliseconds(45)));  // past 20, 30, 40 ms
  EXPECT_EQ(loop.deadline(), kStart + milliseconds(50));
  EXPECT_EQ(loop.stats().misses, 1);
}

}  // namespace
}  // namespace npe
