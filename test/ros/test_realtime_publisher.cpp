// RealtimePublisher (node/realtime_publisher.h) with a fake publish function: nothing lost
// when the consumer keeps up, a busy lock skips (and counts) the tick's message, the real-time
// side allocates nothing, stop() publishes what is pending and joins. No ROS master;
// header-only, so the binary also runs under ThreadSanitizer (scripts/test).
#include "npe_control/node/realtime_publisher.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

// After the system headers: it redeclares malloc and friends.
#include "../common/alloc_counter.h"

namespace npe {
namespace {

using Clock = std::chrono::steady_clock;

// A message with a preallocated string and vector, like a ROS message after its first fill.
struct FakeMsg {
  std::uint64_t seq = 0;
  std::string frame_id = "world";
  std::vector<double> values = std::vector<double>(16, 0.0);
};

struct Received {
  std::mutex mutex;
  std::vector<std::uint64_t> seqs;
  void add(const FakeMsg& m) {
    std::lock_guard<std::mutex> lock(mutex);
    seqs.push_back(m.seq);
  }
  std::size_t size() {
    std::lock_guard<std::mutex> lock(mutex);
    return seqs.size();
  }
};

bool waitFor(const std::function<bool()>& done, std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  while (!done()) {
    if (Clock::now() > deadline) return false;
    std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
  return true;
}

// One message per 1 ms tick (5 times the node's 200 Hz): the consumer keeps up and every
// message accepted is published, in order, with its content. A tick may meet the lock held
// by the publisher thread's own timed wake-up (try_lock fails: skipped, by design); it then
// tries again, and the skips are counted exactly.
TEST(RealtimePublisher, NothingLostWhenTheConsumerKeepsUp) {
  Received received;
  std::atomic<bool> bad_content{false};
  RealtimePublisher<FakeMsg> pub([&](const FakeMsg& m) {
    if (m.frame_id != "world" || m.values[3] != static_cast<double>(m.seq)) bad_content = true;
    received.add(m);
  });
  pub.start();
  constexpr std::uint64_t kMessages = 300;
  std::uint64_t sent = 0, skips = 0;
  for (std::uint64_t seq = 1; seq <= kMessages; ++seq) {
    // A tick whose predecessor is still pending would replace it: give the consumer its turn,
    // as the node's 5 ms period does.
    ASSERT_TRUE(waitFor([&] { return received.size() == sent; }, std::chrono::seconds(2)));
    int attempts = 0;
    while (!pub.tryPublish([seq](FakeMsg& m) {
      m.seq = seq;
      for (double& v : m.values) v = static_cast<double>(seq);
    })) {
      ++skips;
      ASSERT_LT(++attempts, 1000) << "the lock stayed busy";
      std::this_thread::sleep_for(std::chrono::microseconds(50));
    }
    ++sent;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ASSERT_TRUE(waitFor([&] { return received.size() == kMessages; }, std::chrono::seconds(2)));
  pub.stop();
  EXPECT_FALSE(bad_content);
  EXPECT_EQ(pub.skipped(), skips);
  EXPECT_LT(skips, kMessages / 10);  // the wake-ups' lock is held briefly
  EXPECT_EQ(pub.replaced(), 0u);
  for (std::uint64_t i = 0; i < kMessages; ++i) EXPECT_EQ(received.seqs[i], i + 1);
  const PublishDelayStats d = pub.delayStats();
  EXPECT_EQ(d.count, kMessages);
  EXPECT_GE(d.max_us, d.mean_us);
  RecordProperty("delay_mean_us", static_cast<int>(d.mean_us));
  RecordProperty("delay_max_us", static_cast<int>(d.max_us));
  std::printf("fill-to-publish delay (fake publish, 1 kHz): mean %.1f us, max %.1f us, %llu msgs\n",
              d.mean_us, d.max_us, static_cast<unsigned long long>(d.count));
}

// At twice the node's rate without waiting for the consumer: every tick is accounted for
// (published, replaced while pending, or skipped). How many are replaced depends on the
// machine's load, so only the totals are checked.
TEST(RealtimePublisher, EveryTickAccountedFor) {
  std::atomic<std::uint64_t> published{0};
  RealtimePublisher<FakeMsg> pub([&](const FakeMsg&) { ++published; });
  pub.start();
  constexpr std::uint64_t kTicks = 200;
  std::uint64_t accepted = 0;
  for (std::uint64_t seq = 1; seq <= kTicks; ++seq) {
    if (pub.tryPublish([seq](FakeMsg& m) { m.seq = seq; })) ++accepted;
    std::this_thread::sleep_for(std::chrono::microseconds(2500));
  }
  pub.stop();
  EXPECT_EQ(accepted + pub.skipped(), kTicks);
  EXPECT_EQ(published.load() + pub.replaced(), accepted);
}

// The lock busy (held as the publisher thread holds it while copying the message out): the
// tick's message is skipped, counted, not filled, and the call returns without waiting.
TEST(RealtimePublisher, BusyLockSkipsAndCounts) {
  Received received;
  RealtimePublisher<FakeMsg> pub([&](const FakeMsg& m) { received.add(m); });
  pub.start();
  {
    auto held = pub.lockForTesting();
    bool filled = false;
    const auto t0 = Clock::now();
    for (int i = 0; i < 5; ++i)
      EXPECT_FALSE(pub.tryPublish([&](FakeMsg& m) {
        filled = true;
        m.seq = 1;
      }));
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    EXPECT_LT(ms, 100.0);
    EXPECT_FALSE(filled);
    EXPECT_EQ(pub.skipped(), 5u);
  }
  EXPECT_TRUE(pub.tryPublish([](FakeMsg& m) { m.seq = 2; }));
  ASSERT_TRUE(waitFor([&] { return received.size() == 1; }, std::chrono::seconds(2)));
  pub.stop();
  EXPECT_EQ(received.seqs[0], 2u);
  EXPECT_EQ(pub.skipped(), 5u);
}

// A message filled while its predecessor is still unpublished replaces it (counted); the
// newest one is published.
TEST(RealtimePublisher, PendingMessageReplacedIsCounted) {
  Received received;
  std::atomic<bool> in_publish{false}, release{false};
  RealtimePublisher<FakeMsg> pub([&](const FakeMsg& m) {
    received.add(m);
    in_publish = true;
    while (!release) std::this_thread::sleep_for(std::chrono::microseconds(100));
  });
  pub.start();
  ASSERT_TRUE(pub.tryPublish([](FakeMsg& m) { m.seq = 1; }));
  ASSERT_TRUE(waitFor([&] { return in_publish.load(); }, std::chrono::seconds(2)));
  // The publisher thread is inside publish (outside the lock): the fills go through.
  EXPECT_TRUE(pub.tryPublish([](FakeMsg& m) { m.seq = 2; }));
  EXPECT_TRUE(pub.tryPublish([](FakeMsg& m) { m.seq = 3; }));
  EXPECT_EQ(pub.replaced(), 1u);
  release = true;
  ASSERT_TRUE(waitFor([&] { return received.size() == 2; }, std::chrono::seconds(2)));
  pub.stop();
  EXPECT_EQ(received.seqs[0], 1u);
  EXPECT_EQ(received.seqs[1], 3u);
  EXPECT_EQ(pub.skipped(), 0u);
}

// The real-time side allocates nothing (fill, flag, notify), the consumer (copy, publish)
// may.
TEST(RealtimePublisher, RealTimeSideAllocatesNothing) {
  std::atomic<std::uint64_t> published{0};
  RealtimePublisher<FakeMsg> pub([&](const FakeMsg& m) {
    std::string copy = m.frame_id + " published";  // allocates on the consumer thread
    if (!copy.empty()) ++published;
  });
  pub.start();
  long allocations = -1;
  std::thread rt([&] {
    countThisThread();
    g_allocations = 0;
    g_count_allocations = true;
    for (std::uint64_t seq = 1; seq <= 100; ++seq) {
      pub.tryPublish([seq](FakeMsg& m) {
        m.seq = seq;
        m.values[0] = static_cast<double>(seq);
      });
      std::this_thread::sleep_for(std::chrono::microseconds(500));
    }
    g_count_allocations = false;
    allocations = g_allocations.load();
  });
  rt.join();
  pub.stop();
  EXPECT_EQ(allocations, 0);
  EXPECT_GT(published.load(), 0u);
}

// stop() publishes the message still pending and joins; it is idempotent, and a publisher
// never started stops too.
TEST(RealtimePublisher, StopPublishesThePendingMessageAndJoins) {
  Received received;
  {
    RealtimePublisher<FakeMsg> pub([&](const FakeMsg& m) { received.add(m); }, FakeMsg(),
                                   std::chrono::seconds(10));
    pub.start();
    ASSERT_TRUE(waitFor([&] { return true; }, std::chrono::milliseconds(1)));
    EXPECT_TRUE(pub.tryPublish([](FakeMsg& m) { m.seq = 42; }));
    pub.stop();
    pub.stop();
  }
  ASSERT_EQ(received.size(), 1u);
  EXPECT_EQ(received.seqs[0], 42u);
  RealtimePublisher<FakeMsg> never_started([](const FakeMsg&) {});
  never_started.stop();
}

}  // namespace
}  // namespace npe
