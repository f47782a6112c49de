// RealtimeBuffer (node/realtime_buffer.h): the real-time reader never waits for the writer,
// every value handed over is read, and no read is torn under a concurrent writer. No ROS
// master; header-only, so the binary also runs under ThreadSanitizer (scripts/test).
#include "npe_control/node/realtime_buffer.h"

#include <gtest/gtest.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <thread>
#include <vector>

namespace npe {
namespace {

using Clock = std::chrono::steady_clock;

// A value whose words depend on its sequence number and which carries their checksum: a read
// that mixes two writes fails check().
struct Checked {
  std::uint64_t seq = 0;
  std::array<std::uint64_t, 32> words{};
  std::uint64_t checksum = 0;

  static std::uint64_t sum(std::uint64_t seq, const std::array<std::uint64_t, 32>& w) {
    std::uint64_t h = 1469598103934665603ull ^ seq;
    for (const std::uint64_t x : w) h = (h ^ x) * 1099511628211ull;
    return h;
  }
  static Checked make(std::uint64_t seq) {
    Checked c;
    c.seq = seq;
    for (std::size_t k = 0; k < c.words.size(); ++k) c.words[k] = seq * 2654435761ull + k;
    c.checksum = sum(seq, c.words);
    return c;
  }
  bool check() const {
    if (checksum != sum(seq, words)) return false;
    for (std::size_t k = 0; k < words.size(); ++k)
      if (words[k] != seq * 2654435761ull + k) return false;
    return true;
  }
};

TEST(RealtimeBuffer, InitialValueUntilTheFirstWrite) {
  RealtimeBuffer<int> buffer(7);
  bool got_new = true;
  EXPECT_EQ(buffer.readFromRT(&got_new), 7);
  EXPECT_FALSE(got_new);
  buffer.write(8);
  EXPECT_EQ(buffer.readFromRT(&got_new), 8);
  EXPECT_TRUE(got_new);
  EXPECT_EQ(buffer.readFromRT(&got_new), 8);  // no new value: the same one again
  EXPECT_FALSE(got_new);
}

// A writer inside the lock (update() with a fill that waits) does not make the reader wait:
// the try-lock fails and the reader keeps the previous value; once the writer has left, the
// next read takes the new value.
TEST(RealtimeBuffer, ReaderNeverBlocksWhileTheWriterHoldsTheLock) {
  RealtimeBuffer<int> buffer(1);
  std::atomic<bool> inside{false}, release{false};
  std::thread writer([&] {
    buffer.update([&](int& v) {
      v = 2;
      inside = true;
      while (!release) std::this_thread::sleep_for(std::chrono::microseconds(100));
    });
  });
  while (!inside) std::this_thread::yield();
  const auto t0 = Clock::now();
  for (int i = 0; i < 1000; ++i) {
    bool got_new = true;
    EXPECT_EQ(buffer.readFromRT(&got_new), 1);
    EXPECT_FALSE(got_new);
  }
  const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  release = true;
  writer.join();
  // 1000 failed try-locks take microseconds; a reader that waited would take until release.
  EXPECT_LT(ms, 200.0);
  bool got_new = false;
  EXPECT_EQ(buffer.readFromRT(&got_new), 2);
  EXPECT_TRUE(got_new);
}

// A writer that waits until each value has been read: the reader sees every value, in order,
// each exactly once (got_new), whatever the interleaving of the try-locks.
TEST(RealtimeBuffer, EveryWrittenValueIsRead) {
  constexpr int kValues = 200;
  RealtimeBuffer<int> buffer(0);
  std::atomic<int> seen{0};
  std::atomic<bool> done{false};
  std::vector<int> read;
  read.reserve(kValues);
  std::thread reader([&] {
    while (!done) {
      bool got_new = false;
      const int v = buffer.readFromRT(&got_new);
      if (got_new) {
        read.push_back(v);
        seen = v;
      }
    }
  });
  for (int i = 1; i <= kValues; ++i) {
    buffer.write(i);
    const auto deadline = Clock::now() + std::chrono::seconds(2);
    while (seen.load() != i && Clock::now() < deadline) std::this_thread::yield();
    ASSERT_EQ(seen.load(), i) << "value " << i << " not read within 2 s";
  }
  done = true;
  reader.join();
  ASSERT_EQ(static_cast<int>(read.size()), kValues);
  for (int i = 0; i < kValues; ++i) EXPECT_EQ(read[i], i + 1);
}

// A writer that does not wait: values in between may be replaced before they are read, but
// what is read only goes forward and the last value written is read.
TEST(RealtimeBuffer, TheLastValueIsReadAndReadsGoForward) {
  constexpr int kValues = 20000;
  RealtimeBuffer<int> buffer(0);
  std::atomic<bool> writer_done{false};
  std::thread writer([&] {
    for (int i = 1; i <= kValues; ++i) buffer.write(i);
    writer_done = true;
  });
  int last = 0;
  bool backwards = false;
  const auto deadline = Clock::now() + std::chrono::seconds(3);
  while (Clock::now() < deadline) {
    const int v = buffer.readFromRT();
    if (v < last) backwards = true;
    last = v;
    if (writer_done && last == kValues) break;
  }
  writer.join();
  EXPECT_FALSE(backwards);
  EXPECT_EQ(last, kValues);
}

// Writer and reader at full speed on a value larger than a cache line: every read passes its
// checksum, stays unchanged until the next read, and the sequence numbers never go back.
TEST(RealtimeBuffer, NoTornReadsUnderAConcurrentWriter) {
  RealtimeBuffer<Checked> buffer(Checked::make(0));
  std::atomic<bool> stop{false};
  std::atomic<std::uint64_t> written{0};
  std::thread writer([&] {
    std::uint64_t seq = 0;
    while (!stop) {
      ++seq;
      if (seq % 2 == 0) {
        buffer.write(Checked::make(seq));
      } else {
        buffer.update([seq](Checked& c) { c = Checked::make(seq); });
      }
      written = seq;
    }
  });
  long reads = 0, fresh = 0, torn = 0, changed = 0, backwards = 0;
  std::uint64_t last = 0;
  const auto end = Clock::now() + std::chrono::milliseconds(400);
  const auto give_up = Clock::now() + std::chrono::seconds(3);
  while ((Clock::now() < end || fresh < 100) && Clock::now() < give_up) {
    bool got_new = false;
    const Checked& c = buffer.readFromRT(&got_new);
    const Checked copy = c;
    ++reads;
    if (got_new) ++fresh;
    if (!copy.check()) ++torn;
    if (copy.seq < last) ++backwards;
    last = copy.seq;
    // The reference stays valid and unchanged while the writer goes on.
    for (int spin = 0; spin < 50; ++spin) std::atomic_signal_fence(std::memory_order_seq_cst);
    if (c.seq != copy.seq || c.checksum != copy.checksum) ++changed;
  }
  stop = true;
  writer.join();
  EXPECT_EQ(torn, 0);
  EXPECT_EQ(changed, 0);
  EXPECT_EQ(backwards, 0);
  EXPECT_GE(fresh, 100);
  EXPECT_GT(written.load(), 100u);
  RecordProperty("reads", static_cast<int>(reads));
  RecordProperty("fresh_reads", static_cast<int>(fresh));
}

// The reverse direction: the real-time writer never waits either (tryWriteFromRT fails while
// the reader holds the lock), and a read is consistent.
TEST(RealtimeToNonRtBuffer, WriterSkipsWhileTheReaderHoldsTheLockAndReadsAreWhole) {
  RealtimeToNonRtBuffer<Checked> buffer(Checked::make(0));
  std::atomic<bool> stop{false};
  std::thread reader([&] {
    Checked out;
    while (!stop) {
      if (buffer.readIfNew(out)) {
        EXPECT_TRUE(out.check());
      }
      std::this_thread::sleep_for(std::chrono::microseconds(20));
    }
  });
  long accepted = 0;
  for (std::uint64_t seq = 1; seq <= 2000; ++seq) {
    if (buffer.tryWriteFromRT(Checked::make(seq))) ++accepted;
    if (seq % 16 == 0) std::this_thread::sleep_for(std::chrono::microseconds(50));
  }
  stop = true;
  reader.join();
  EXPECT_GT(accepted, 0);
  Checked out;
  while (!buffer.tryWriteFromRT(Checked::make(99999))) {
  }
  ASSERT_TRUE(buffer.readIfNew(out));
  EXPECT_EQ(out.seq, 99999u);
  EXPECT_TRUE(out.check());
  EXPECT_FALSE(buffer.readIfNew(out));
}

}  // namespace
}  // namespace npe
