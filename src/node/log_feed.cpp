#include "npe_control/node/log_feed.h"

#include <cstdio>

namespace npe {
namespace {

void publishingLine(char* out, std::size_t size, const char* topic, const PublisherCounts& p) {
  std::snprintf(
      out, size, "%s %llu published, delay mean %.0f us max %.0f us, %llu skipped, %llu replaced",
      topic, static_cast<unsigned long long>(p.delay.count), p.delay.mean_us, p.delay.max_us,
      static_cast<unsigned long long>(p.skipped), static_cast<unsigned long long>(p.replaced));
}

}  // namespace

std::string publishingSummary(const PublisherCounts& status, const PublisherCounts& disturbance) {
  char text[2][160];
  publishingLine(text[0], sizeof(text[0]), "npe/status", status);
  publishingLine(text[1], sizeof(text[1]), "npe/disturbance", disturbance);
  return std::string("fill-to-publish: ") + text[0] + "; " + text[1];
}

const LogFeed::Lines& LogFeed::report(const PublisherCounts& status,
                                      const PublisherCounts& disturbance) {
  char text[256];
  // 10 s after the start, then every 30 s.
  lines_.publishing = ++calls_ % 60 == 20;
  if (lines_.publishing) lines_.publishing_text = publishingSummary(status, disturbance);
  const std::uint64_t dropped =
      status.skipped + status.replaced + disturbance.skipped + disturbance.replaced;
  lines_.dropped = dropped > dropped_warned_;
  if (lines_.dropped) {
    std::snprintf(text, sizeof(text),
                  "%llu npe/status or npe/disturbance messages not published so far (publisher "
                  "thread busy or late)",
                  static_cast<unsigned long long>(dropped));
    lines_.dropped_text = text;
    dropped_warned_ = dropped;
  }
  lines_.mode = static_cast<ControlMode>(mode_.load());
  const double age = odometry_age_s_.load();
  text[0] = '\0';
  if (lines_.mode == ControlMode::kNoOdometry)
    std::snprintf(text, sizeof(text), "no valid odometry yet: commanding zero thrust");
  else if (lines_.mode == ControlMode::kStaleHover)
    std::snprintf(text, sizeof(text),
                  "odometry stale or invalid (last valid %.3f s ago, timeout %.3f s): holding "
                  "hover thrust with zero moments",
                  age, supervision_.odometry_timeout_s);
  else if (lines_.mode == ControlMode::kStaleZero)
    std::snprintf(text, sizeof(text),
                  "odometry stale or invalid for %.1f s (> hover_hold_time %.1f s): commanding "
                  "zero thrust",
                  age, supervision_.hover_hold_time_s);
  lines_.mode_text = text;
  return lines_;
}

}  // namespace npe
