// npe_controller's parts around the core, without a ROS master: its parameters, the input
// gate between the callbacks and the query thread, the status message of a tick, the
// markers, /diagnostics, the service mailbox and requests, and the periodic log.
#include "npe_control/node/controller_params.h"
#include "npe_control/node/diagnostics.h"
#include "npe_control/node/inputs.h"
#include "npe_control/node/log_feed.h"
#include "npe_control/node/markers.h"
#include "npe_control/node/paths.h"
#include "npe_control/node/request_mailbox.h"
#include "npe_control/node/service_requests.h"
#include "npe_control/node/status.h"

#include "npe_control/core/controller.h"
#include "npe_control/core/supervisor.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <mutex>
#include <string>
#include <thread>

#include <unistd.h>

// After the system headers: it redeclares malloc and friends.
#include "../common/alloc_counter.h"

namespace npe {
namespace {

using Clock = std::chrono::steady_clock;
const std::string kConfig = std::string(NPE_SOURCE_DIR) + "/config/npe.yaml";

nav_msgs::Odometry odometryAt(double z, double stamp_s) {
  nav_msgs::Odometry msg;
  msg.header.frame_id = "world";
  msg.header.stamp = ros::Time(stamp_s);
  msg.pose.pose.orientation.w = 1.0;
  msg.pose.pose.position.z = z;
  return msg;
}

geometry_msgs::PoseStamped setpointAt(double x, double y, double z) {
  geometry_msgs::PoseStamped pose;
  pose.header.frame_id = "world";
  pose.pose.orientation.w = 1.0;
  pose.pose.position.x = x, pose.pose.position.y = y, pose.pose.position.z = z;
  return pose;
}

// What reaches the query thread: the newest valid state with its arrival time, whether the
// newest message was refused, and refusals counted by reason.
TEST(InputGate, OdometryReachesTheQueryThreadWithItsArrivalTime) {
  InputGate gate(OdometryConvention(), 0.1, 5.0);
  const Clock::time_point t0 = Clock::now();
  EXPECT_FALSE(gate.odometry(t0).have_good);
  ASSERT_EQ(gate.offerOdometry(odometryAt(2.0, 100.0), 100.0, t0 + std::chrono::milliseconds(250)),
            OdometryCheck::kOk);
  OdometryInput o = gate.odometry(t0);
  EXPECT_TRUE(o.have_good);
  EXPECT_FALSE(o.last_was_bad);
  EXPECT_EQ(o.x(kPz), 2.0);
  EXPECT_DOUBLE_EQ(o.received_s, 0.25);
  // Stale (0.2 s old): refused, counted; the state stays, the newest is marked bad.
  EXPECT_EQ(gate.offerOdometry(odometryAt(3.0, 99.9), 100.1, t0 + std::chrono::seconds(1)),
            OdometryCheck::kStale);
  o = gate.odometry(t0);
  EXPECT_TRUE(o.last_was_bad);
  EXPECT_EQ(o.x(kPz), 2.0);
  EXPECT_DOUBLE_EQ(o.received_s, 0.25);
  EXPECT_EQ(decideMode(o, 0.26, SupervisorSettings()), ControlMode::kStaleHover);
  nav_msgs::Odometry bad = odometryAt(3.0, 100.2);
  bad.header.frame_id = "map";
  EXPECT_EQ(gate.offerOdometry(bad, 100.2, t0), OdometryCheck::kWrongFrame);
  EXPECT_EQ(gate.refused().odometry(OdometryCheck::kStale), 1u);
  EXPECT_EQ(gate.refused().odometry(OdometryCheck::kWrongFrame), 1u);
  EXPECT_EQ(gate.refused().odometryTotal(), 2u);
  ASSERT_EQ(gate.offerOdometry(odometryAt(3.0, 100.3), 100.3, t0 + std::chrono::seconds(2)),
            OdometryCheck::kOk);
  o = gate.odometry(t0);
  EXPECT_FALSE(o.last_was_bad);
  EXPECT_EQ(o.x(kPz), 3.0);
}

// Jumps are measured from the vehicle before the first reference, then from the reference
// in effect; a refused reference leaves the previous one in effect.
TEST(InputGate, ReferencesAreCheckedForJumpsFromWhatIsInEffect) {
  InputGate gate(OdometryConvention(), 0.1, 5.0);
  EXPECT_EQ(gate.reference(), nullptr);
  ASSERT_EQ(gate.offerOdometry(odometryAt(10.0, 1.0), 1.0, Clock::now()), OdometryCheck::kOk);
  double jump = -1.0;
  // 6 m from the vehicle at (0, 0, 10): refused.
  EXPECT_EQ(gate.offerSetpoint(setpointAt(0, 0, 4.0), 1.0, &jump), ReferenceCheck::kJump);
  EXPECT_DOUBLE_EQ(jump, 6.0);
  EXPECT_EQ(gate.reference(), nullptr);
  ASSERT_EQ(gate.offerSetpoint(setpointAt(3.0, 0, 14.0), 1.0, &jump), ReferenceCheck::kOk);  // 5 m
  const ReferenceSamples* r = gate.reference();
  ASSERT_NE(r, nullptr);
  EXPECT_EQ(r->position_m[0], Eigen::Vector3d(3, 0, 14));
  // Now measured from (3, 0, 14), not from the vehicle: (3, 4, 14) is 4 m away.
  ASSERT_EQ(gate.offerSetpoint(setpointAt(3.0, 4.0, 14.0), 1.0, &jump), ReferenceCheck::kOk);
  EXPECT_DOUBLE_EQ(jump, 4.0);
  EXPECT_EQ(gate.offerSetpoint(setpointAt(9.0, 4.0, 14.0), 1.0, &jump), ReferenceCheck::kJump);
  geometry_msgs::PoseStamped wrong = setpointAt(3.0, 4.0, 14.0);
  wrong.header.frame_id = "map";
  EXPECT_EQ(gate.offerSetpoint(wrong, 1.0, &jump), ReferenceCheck::kWrongFrame);
  trajectory_msgs::MultiDOFJointTrajectory empty;
  EXPECT_EQ(gate.offerTrajectory(empty, 1.0, &jump), ReferenceCheck::kEmpty);
  ReferenceSamples in_effect;
  gate.referenceInEffect(in_effect);
  EXPECT_EQ(in_effect.count, 1);
  EXPECT_EQ(in_effect.position_m[0], Eigen::Vector3d(3, 4, 14));
  EXPECT_EQ(gate.refused().reference(ReferenceCheck::kJump), 2u);
  EXPECT_EQ(gate.refused().referenceTotal(), 4u);
}

// The log lines of refusals quote the message and the limit it broke.
TEST(InputGate, RefusalsAreDescribed) {
  InputGate gate(OdometryConvention(), 0.1, 5.0);
  nav_msgs::Odometry stale = odometryAt(1.0, 99.5);
  stale.child_frame_id = "base_link";
  EXPECT_EQ(gate.refusal(OdometryCheck::kStale, stale, 100.0),
            std::string("refused odometry: ") + toString(OdometryCheck::kStale) +
                " (frame 'world', child_frame_id 'base_link', stamp 99.500 s, now 100.000 s, "
                "odometry_timeout 0.100 s)");
  EXPECT_EQ(gate.refusal(ReferenceCheck::kJump, 6.0, "setpoint", "world"),
            "refused setpoint: jump larger than max_reference_jump (6.000 m > 5.000 m) (frame "
            "'world'); holding the last valid reference");
  EXPECT_EQ(gate.refusal(ReferenceCheck::kWrongFrame, 0.0, "reference", "map"),
            std::string("refused reference: ") + toString(ReferenceCheck::kWrongFrame) +
                " (frame 'map'); holding the last valid reference");
}

// A controller whose every report is set by the test.
class ScriptedController final : public Controller {
 public:
  const char* name() const override { return "scripted"; }
  void step(const Vector12&, const Eigen::Ref<const Eigen::VectorXd>&, double, const Vector6&,
            ControlReport& out) override {
    out = report;
  }
  ControlReport report;
};

// A Supervisor in front of a ScriptedController, with the shipped settings.
struct ScriptedSupervisor {
  ScriptedSupervisor() : ScriptedSupervisor(std::make_unique<ScriptedController>()) {}
  explicit ScriptedSupervisor(std::unique_ptr<ScriptedController> c)
      : scripted(c.get()), sup(std::move(c), loadSettings(kConfig), SupervisorSettings()) {}
  ScriptedController* scripted;
  Supervisor sup;
};

TEST(Status, OneTickFillsTheMessage) {
  ScriptedSupervisor scripted_sup;
  ScriptedController* scripted = scripted_sup.scripted;
  Supervisor& sup = scripted_sup.sup;
  scripted->report.u << 6.0, 0.01, -0.02, 0.003;
  scripted->report.controller_id = 0;
  scripted->report.query_ms = 0.5;
  scripted->report.intermediate_ms = 0.25;
  scripted->report.control_step_ms = 0.875;
  scripted->report.job_posted = true;
  scripted->report.nlp_running = true;
  scripted->report.fallback = true;
  InputGate gate(OdometryConvention(), 0.1, 5.0);
  nav_msgs::Odometry bad = odometryAt(1.0, 0.0);
  bad.pose.pose.orientation.w = 0.0;
  gate.offerOdometry(bad, 0.0, Clock::now());
  double jump = 0.0;
  gate.offerSetpoint(setpointAt(0, 0, 1e7), 0.0, &jump);

  OdometryInput o;
  o.x = Vector12::Zero();
  o.x(kPx) = 1.0, o.x(kVy) = 2.0, o.x(kYaw) = 0.3;
  o.have_good = true;
  ReferenceSamples ref;
  ref.count = 1;
  ref.time_s[0] = 0.0;
  ref.position_m[0] = Eigen::Vector3d(4, 5, 6);
  ref.velocity_mps[0] = Eigen::Vector3d::Zero();
  ref.yaw_rad[0] = 0.7;
  const TickResult& r = sup.tick(0.0, 0.0, o, &ref);
  RateLoopStats loop;
  loop.misses = 3;
  loop.worst_tick_ms = 2.0;
  loop.last_tick_ms = 0.1;
  loop.wakeup_late_ms = 0.05;
  loop.worst_wakeup_late_ms = 1.5;
  npe_control::ControllerStatus s;
  o.stamp_s = 12.5;
  ref.stamp_s = 7.25;
  fillStatus(sup, r, o, &ref, gate.refused(), loop, 9.0, s);
  EXPECT_EQ(s.odometry_stamp, ros::Time(12.5));  // the messages the tick flew on
  EXPECT_EQ(s.reference_stamp, ros::Time(7.25));
  EXPECT_EQ(s.odometry_age_ms, 0.0);  // measured at the tick
  EXPECT_EQ(s.mode, npe_control::ControllerStatus::MODE_CONTROL);
  EXPECT_EQ(s.active_id, 0);
  EXPECT_EQ(s.table_size, 0u);  // no table
  EXPECT_TRUE(s.nlp_running);
  EXPECT_TRUE(s.job_posted);
  EXPECT_TRUE(s.fallback);
  EXPECT_EQ(s.query_ms, 0.5);
  EXPECT_EQ(s.intermediate_ms, 0.25);
  EXPECT_EQ(s.control_step_ms, 0.875);  // the controller's own time, not the tick's
  EXPECT_EQ(s.deadline_misses, 3u);
  EXPECT_EQ(s.worst_tick_ms, 2.0);
  EXPECT_EQ(s.worst_wakeup_late_ms, 1.5);
  EXPECT_EQ(s.ticks, 1u);
  EXPECT_EQ(s.intermediate_ticks, 1u);
  EXPECT_EQ(s.jobs_posted, 1u);
  EXPECT_EQ(s.bad_odometry, 1u);
  EXPECT_EQ(s.odometry_bad_quaternion, 1u);
  EXPECT_EQ(s.bad_reference, 1u);
  EXPECT_EQ(s.reference_out_of_range, 1u);
  EXPECT_EQ(s.position[0], 1.0);
  EXPECT_EQ(s.velocity[1], 2.0);
  EXPECT_EQ(s.attitude[2], 0.3);
  EXPECT_EQ(s.reference_position[2], 6.0);  // r1
  EXPECT_DOUBLE_EQ(s.reference_yaw, 0.7);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(s.command[i], scripted->report.u(i));

  // A safe tick: no controller ran, so control_step_ms is the tick's own time.
  o.last_was_bad = true;
  fillStatus(sup, sup.tick(0.005, 0.005, o, nullptr), o, nullptr, gate.refused(), loop, 9.0, s);
  EXPECT_EQ(s.reference_stamp, ros::Time(0.0));  // no reference
  EXPECT_NEAR(s.odometry_age_ms, 5.0, 1e-9);
  EXPECT_EQ(s.mode, npe_control::ControllerStatus::MODE_STALE_HOVER);
  EXPECT_EQ(s.active_id, -1);
  EXPECT_EQ(s.control_step_ms, 9.0);
  EXPECT_EQ(s.safe_ticks, 1u);
  EXPECT_FALSE(s.job_posted);
  EXPECT_TRUE(s.nlp_running);  // the job is still out: only a controller step takes it

  Vector6 d;
  d << 1, 2, 3, 4, 5, 6;
  geometry_msgs::Wrench w;
  disturbanceWrench(d, w);
  EXPECT_EQ(w.force.z, 3.0);
  EXPECT_EQ(w.torque.x, 4.0);
}

// Both messages of a tick reach their publish functions, from threads of their own, with
// the stamp, the frames and the controller's name; the query thread's side allocates nothing.
TEST(Status, PublishersCarryTheTickOffTheQueryThread) {
  ScriptedSupervisor scripted_sup;
  ScriptedController* scripted = scripted_sup.scripted;
  Supervisor& sup = scripted_sup.sup;
  scripted->report.u << 6.0, 0.01, -0.02, 0.003;
  scripted->report.controller_id = 0;
  std::mutex mutex;
  npe_control::ControllerStatus status;
  geometry_msgs::WrenchStamped disturbance;
  int statuses = 0, disturbances = 0;
  StatusPublishers publishers(
      "scripted", "map",
      [&](const npe_control::ControllerStatus& m) {
        std::lock_guard<std::mutex> lock(mutex);
        status = m;
        ++statuses;
      },
      [&](const geometry_msgs::WrenchStamped& m) {
        std::lock_guard<std::mutex> lock(mutex);
        disturbance = m;
        ++disturbances;
      });
  EXPECT_EQ(publishers.start(0), "");
  OdometryInput o;
  o.have_good = true;
  RefusalCounters refused;
  long allocations = -1;
  Vector6 explained = Vector6::Zero();
  Vector4 command = Vector4::Zero();
  std::thread query([&] {
    const TickResult& first = sup.tick(0.0, 0.0, o, nullptr);
    publishers.publish(ros::Time(1.0), sup, first, o, nullptr, refused, RateLoopStats(), 0.1);
    countThisThread();
    g_allocations = 0;
    g_count_allocations = true;
    for (int i = 1; i <= 20; ++i) {
      o.received_s = i * 0.005;
      const TickResult& r = sup.tick(o.received_s, o.received_s, o, nullptr);
      publishers.publish(ros::Time(1.0 + o.received_s), sup, r, o, nullptr, refused,
                         RateLoopStats(), 0.1);
      explained = r.explained;
      command = r.u;
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    g_count_allocations = false;
    allocations = g_allocations.load();
  });
  query.join();
  g_count_only_marked_threads = false;  // the tests after this one count every thread
  publishers.stop();                    // the last messages are published before it returns
  EXPECT_EQ(allocations, 0);
  std::lock_guard<std::mutex> lock(mutex);
  EXPECT_GT(statuses, 0);
  EXPECT_GT(disturbances, 0);
  EXPECT_EQ(static_cast<std::uint64_t>(statuses), publishers.status().delayStats().count);
  EXPECT_EQ(status.header.frame_id, "map");
  EXPECT_EQ(status.controller, "scripted");
  EXPECT_EQ(disturbance.header.frame_id, "map");
  // The last tick's messages, unless the publisher thread held a lock at that moment (a
  // skip, counted) on a loaded machine.
  if (publishers.status().skipped() == 0) {
    EXPECT_EQ(status.header.stamp, ros::Time(1.1));
    EXPECT_EQ(status.ticks, 21u);
    EXPECT_EQ(status.command[0], command(0));
  }
  if (publishers.disturbance().skipped() == 0) {
    EXPECT_EQ(disturbance.header.stamp, ros::Time(1.1));
    EXPECT_EQ(disturbance.wrench.force.z, explained(2));
    EXPECT_EQ(disturbance.wrench.torque.x, explained(3));
  }
}

TEST(Status, TheTableOfNpeIsReported) {
  const NpeSettings settings = loadSettings(kConfig);
  SchedulerOptions opt;
  opt.mode = WorkerMode::kDeterministic;
  opt.deliver_after_ticks = 1;
  Supervisor sup(makeController("npe", settings, opt), settings, SupervisorSettings());
  OdometryInput o;  // on the ground at the origin
  o.have_good = true;
  ReferenceSamples takeoff;  // a setpoint 1 m up
  takeoff.count = 1;
  takeoff.time_s[0] = 0.0;
  takeoff.position_m[0] = Eigen::Vector3d(0, 0, 1);
  takeoff.velocity_mps[0] = Eigen::Vector3d::Zero();
  takeoff.yaw_rad[0] = 0.0;
  npe_control::ControllerStatus s;
  long added = 0;
  for (int i = 0; i < 40; ++i) {
    o.received_s = i * 0.005;
    const TickResult& r = sup.tick(o.received_s, o.received_s, o, &takeoff);
    fillStatus(sup, r, o, &takeoff, RefusalCounters(), RateLoopStats(), 0.0, s);
    added += s.element_added;
  }
  ASSERT_GT(added, 0);
  EXPECT_EQ(s.table_size, static_cast<std::uint32_t>(sup.controller().scheduler()->table().size()));
  EXPECT_EQ(s.elements_added, static_cast<std::uint64_t>(added));
  const auto& c = sup.controller().scheduler()->counters();
  EXPECT_EQ(s.nlp_rejections, static_cast<std::uint64_t>(c.nlp_failures));
  EXPECT_EQ(s.build_failures, static_cast<std::uint64_t>(c.build_failures));
  ASSERT_GT(c.region_elements, 0);  // the climb's second element is a neighbouring region's
  EXPECT_EQ(s.region_elements, static_cast<std::uint64_t>(c.region_elements));
  EXPECT_EQ(s.job_failures, s.nlp_rejections + s.build_failures);
  // nlp_failures, the name outside checks read, is every job without an element.
  EXPECT_EQ(s.nlp_failures, s.job_failures);
  EXPECT_GT(s.nlp_ms + s.local_qp_ms, 0.0);  // no NLP if a neighbouring region made it
  EXPECT_GT(s.job_ms, 0.0);
}

TEST(Markers, ColoursOfControllerIds) {
  const std_msgs::ColorRGBA red = colourOf(0), white = colourOf(kBaselineId);
  EXPECT_EQ(red.r, 1.0f);
  EXPECT_LT(red.g, 0.2f);
  EXPECT_EQ(white.r, white.g);
  EXPECT_EQ(white.g, white.b);
  for (int id = 1; id < 50; ++id) {  // neighbouring elements differ; none is red or grey
    const std_msgs::ColorRGBA a = colourOf(id), b = colourOf(id + 1);
    EXPECT_GT(std::abs(a.r - b.r) + std::abs(a.g - b.g) + std::abs(a.b - b.b), 0.05f) << id;
    EXPECT_FALSE(a.r == a.g && a.g == a.b) << id;
  }
}

TEST(Markers, PathAndReference) {
  MarkerFeed feed("npe", true, 10, 3);     // three path samples kept
  for (long tick = 1; tick <= 20; ++tick)  // every 4th tick is kept: 4, 8, 12, 16, 20
    feed.addPathPoint(tick, Eigen::Vector3d(tick, 0, 1), tick < 16 ? 5 : 0, tick == 20);
  feed.collect();
  ReferenceSamples ref;
  visualization_msgs::MarkerArray out;
  feed.build("world", ros::Time(5.0), ref, out);
  ASSERT_EQ(out.markers.size(), 4u);
  const auto& path = out.markers[0];
  EXPECT_EQ(path.ns, "path");
  EXPECT_EQ(path.header.frame_id, "world");
  ASSERT_EQ(path.points.size(), 4u);  // samples 12, 16, 20: two segments
  EXPECT_EQ(path.points[0].x, 12.0);
  EXPECT_EQ(path.points[3].x, 20.0);
  EXPECT_EQ(path.colors[0].r, colourOf(0).r);  // the segment's end was flown by id 0
  EXPECT_FLOAT_EQ(path.colors[2].r, 0.4f);     // ... then by a safe command: grey
  EXPECT_EQ(out.markers[1].action, visualization_msgs::Marker::DELETE);  // no table yet
  EXPECT_EQ(out.markers[2].pose.position.x, 20.0);                       // the label
  EXPECT_EQ(out.markers[3].action, visualization_msgs::Marker::DELETE);  // no reference
  ref.count = 2;
  ref.position_m[0] = Eigen::Vector3d(1, 2, 3);
  ref.position_m[1] = Eigen::Vector3d(4, 5, 6);
  feed.build("world", ros::Time(5.0), ref, out);
  ASSERT_EQ(out.markers[3].points.size(), 2u);
  EXPECT_EQ(out.markers[3].points[1].z, 6.0);
}

// The label and the path come from the Supervisor's ticks.
TEST(Markers, TheLabelSaysWhoFlewTheLastTick) {
  ScriptedSupervisor scripted_sup;
  ScriptedController* scripted = scripted_sup.scripted;
  Supervisor& sup = scripted_sup.sup;
  MarkerFeed npe_like("npe", true, 10, 100), baseline("pd", false, 10, 100);
  OdometryInput o;
  o.have_good = true;
  scripted->report.controller_id = 0;
  for (int i = 0; i < 8; ++i) {
    o.received_s = i * 0.005;
    const TickResult& r = sup.tick(o.received_s, o.received_s, o, nullptr);
    npe_like.addTick(sup, r, o);
    baseline.addTick(sup, r, o);
  }
  visualization_msgs::MarkerArray out;
  npe_like.build("world", ros::Time(1.0), ReferenceSamples(), out);
  EXPECT_EQ(out.markers[2].text, "npe: intermediate 0 | table 0");
  EXPECT_EQ(out.markers[2].color.r, colourOf(0).r);
  baseline.build("world", ros::Time(1.0), ReferenceSamples(), out);
  EXPECT_EQ(out.markers[2].text, "pd");
  o.last_was_bad = true;  // a safe tick
  baseline.addTick(sup, sup.tick(0.1, 0.1, o, nullptr), o);
  baseline.collect();
  baseline.build("world", ros::Time(1.0), ReferenceSamples(), out);
  EXPECT_EQ(out.markers[2].text, "pd: SAFE (mode 2)");
  EXPECT_EQ(out.markers[0].points.size(), 2u);  // ticks 4 and 8 of 9: one segment
}

TEST(Markers, TheTableIsCopiedWhenItChanges) {
  const NpeSettings settings = loadSettings(kConfig);
  SchedulerOptions opt;
  opt.mode = WorkerMode::kDeterministic;
  opt.deliver_after_ticks = 1;
  NpeScheduler npe(settings, opt);
  MarkerFeed feed("npe", true, settings.table.max_size, 100);
  const Eigen::VectorXd refs = npe.problem().constantReference({0, 0, 1}, 0.0);
  for (int i = 0; i < 40; ++i) {
    const StepResult r = npe.step(Vector12::Zero(), refs, i * 0.005);
    feed.updateTable(npe.table(), r.element_added);
  }
  ASSERT_GT(npe.table().size(), 0);
  feed.collect();
  visualization_msgs::MarkerArray out;
  feed.build("world", ros::Time(1.0), ReferenceSamples(), out);
  const auto& table = out.markers[1];
  ASSERT_EQ(table.points.size(), static_cast<std::size_t>(npe.table().size()));
  EXPECT_EQ(table.points[0].z, npe.table().elements().front()->x0(kPz));
  npe.clearTable();
  feed.markTableChanged();
  feed.updateTable(npe.table(), false);
  feed.collect();
  feed.build("world", ros::Time(1.0), ReferenceSamples(), out);
  EXPECT_EQ(out.markers[1].action, visualization_msgs::Marker::DELETE);
}

const diagnostic_msgs::DiagnosticStatus* findStatus(const diagnostic_msgs::DiagnosticArray& a,
                                                    const std::string& name) {
  for (const auto& s : a.status)
    if (s.name == name) return &s;
  return nullptr;
}

std::string findValue(const diagnostic_msgs::DiagnosticStatus& s, const std::string& key) {
  for (const auto& kv : s.values)
    if (kv.key == key) return kv.value;
  return "<missing " + key + ">";
}

// The query thread's ticks reach the report without the query thread allocating; the
// report is one DiagnosticStatus per item, the worker's jobs included.
TEST(Diagnostics, TicksReachTheReportWithoutAllocation) {
  ScriptedSupervisor scripted_sup;
  ScriptedController* scripted = scripted_sup.scripted;
  Supervisor& sup = scripted_sup.sup;
  DiagnosticsFeed feed(HealthThresholds(), 200.0, "npe_controller");
  RefusalCounters refused;
  diagnostic_msgs::DiagnosticArray msg;
  OdometryInput o;
  o.have_good = true;
  RateLoopStats loop;
  // The first tick (the feed's buffers are set up at construction).
  feed.addTick(sup, sup.tick(0.0, 0.0, o, nullptr), loop, 0.0);
  g_allocations = 0;
  g_count_allocations = true;
  for (int i = 1; i <= 200; ++i) {
    const double t = i * 0.005;
    o.received_s = t;
    scripted->report.job_finished = i % 50 == 0;  // four jobs, one without an element
    scripted->report.element_added = i % 50 == 0 && i != 100;
    scripted->report.job_nlp_ms = i == 150 ? 300.0 : 2.0;
    loop.misses = i >= 100 ? 2 : 0;
    feed.addTick(sup, sup.tick(t, t, o, nullptr), loop, t);
  }
  g_count_allocations = false;
  EXPECT_EQ(g_allocations.load(), 0);

  feed.report(1.002, refused, ros::Time(5.0), msg);
  EXPECT_EQ(msg.header.stamp, ros::Time(5.0));
  ASSERT_EQ(msg.status.size(), 5u);
  for (const auto& s : msg.status) EXPECT_EQ(s.hardware_id, "npe_controller");
  const auto* loop_status = findStatus(msg, "npe_controller: control loop");
  ASSERT_NE(loop_status, nullptr);
  EXPECT_EQ(loop_status->level, diagnostic_msgs::DiagnosticStatus::WARN);  // 2 misses
  EXPECT_EQ(findValue(*loop_status, "rate [Hz]"), "200.00");
  const auto* mode = findStatus(msg, "npe_controller: mode");
  ASSERT_NE(mode, nullptr);
  EXPECT_EQ(mode->level, diagnostic_msgs::DiagnosticStatus::OK);
  EXPECT_EQ(mode->message, "flying");
  const auto* worker = findStatus(msg, "npe_controller: worker");
  ASSERT_NE(worker, nullptr);
  EXPECT_EQ(worker->level, diagnostic_msgs::DiagnosticStatus::WARN);  // p99 300 ms
  EXPECT_EQ(findValue(*worker, "jobs in the window"), "4");
  EXPECT_EQ(findValue(*worker, "failed jobs in the window"), "1");
  EXPECT_EQ(feed.monitor().nlpP99Ms(), 300.0);

  // No tick since: the loop is an ERROR; the odometry stops: the mode too.
  feed.report(2.0, refused, ros::Time(6.0), msg);
  EXPECT_EQ(findStatus(msg, "npe_controller: control loop")->level,
            diagnostic_msgs::DiagnosticStatus::ERROR);
  for (int i = 201; i <= 400; ++i) {
    const double t = i * 0.005;
    feed.addTick(sup, sup.tick(t, t, o, nullptr), loop, t);  // o.received_s stays at 1 s
  }
  feed.report(2.001, refused, ros::Time(7.0), msg);
  const auto* stale = findStatus(msg, "npe_controller: mode");
  EXPECT_EQ(stale->level, diagnostic_msgs::DiagnosticStatus::ERROR);
  EXPECT_EQ(findValue(*stale, "mode"), "hover hold");
  EXPECT_EQ(findStatus(msg, "npe_controller: control loop")->level,
            diagnostic_msgs::DiagnosticStatus::OK);
}

// The paths: the plan of the command in use rolled out on the prediction model from the
// tick's state under its estimate, and r1..rN; one tick in a path period is copied, without
// allocating; a safe-mode tick holds its command.
TEST(Paths, TheCommandInUseRolledOut) {
  const NpeSettings settings = loadSettings(kConfig);
  SchedulerOptions opt;
  opt.mode = WorkerMode::kDeterministic;
  opt.deliver_after_ticks = 1;
  Supervisor sup(makeController("npe", settings, opt), settings, SupervisorSettings());
  PathFeed feed(settings, 200.0, 5.0);  // one tick in 20
  const MpcProblem problem(settings, settings.model.horizon);
  const int N = problem.horizon();
  ReferenceSamples takeoff;
  takeoff.count = 1;
  takeoff.time_s[0] = 0.0;
  takeoff.position_m[0] = Eigen::Vector3d(0.5, 0, 1);
  takeoff.velocity_mps[0] = Eigen::Vector3d::Zero();
  takeoff.yaw_rad[0] = 0.4;
  OdometryInput o;
  o.have_good = true;
  o.x(kPz) = 0.2;
  nav_msgs::Path predicted, reference;
  predicted.poses.reserve(N + 1);
  reference.poses.reserve(N);
  Eigen::VectorXd U(kNu * N);
  bool counting = false;  // the feed's allocations (the deterministic worker's NLPs do)
  const auto tick = [&](int i) -> const TickResult& {
    o.received_s = i * 0.005;
    const TickResult& r = sup.tick(o.received_s, o.received_s, o, &takeoff);
    g_count_allocations = counting;
    feed.addTick(sup, r, o);
    g_count_allocations = false;
    return r;
  };
  tick(0);  // the first copy (its buffers were set up at construction)
  ASSERT_TRUE(feed.build("world", ros::Time(3.0), predicted, reference));
  EXPECT_FALSE(feed.build("world", ros::Time(3.1), predicted, reference));  // nothing new
  g_allocations = 0;
  counting = true;
  for (int i = 1; i < 40; ++i) tick(i);
  const TickResult& r = tick(40);  // copied: 40 = 2 x 20
  counting = false;
  EXPECT_EQ(g_allocations.load(), 0);
  ASSERT_TRUE(sup.controller().plannedInputs(U));
  const Vector6 d = r.d;
  ASSERT_TRUE(feed.build("world", ros::Time(5.0), predicted, reference));
  ASSERT_EQ(predicted.poses.size(), static_cast<std::size_t>(N + 1));
  ASSERT_EQ(reference.poses.size(), static_cast<std::size_t>(N));
  EXPECT_EQ(predicted.header.frame_id, "world");
  EXPECT_EQ(predicted.poses[0].pose.position.z, 0.2);  // x0
  Vector12 x = o.x;
  for (int k = 0; k < N; ++k) x = problem.model().step(x, U.segment<kNu>(kNu * k), d);
  EXPECT_NEAR(predicted.poses[N].pose.position.z, x(kPz), 1e-12);
  EXPECT_NEAR(predicted.poses[N].pose.position.x, x(kPx), 1e-12);
  EXPECT_NEAR((predicted.poses[N].header.stamp - ros::Time(5.0)).toSec(), N * problem.model().dt(),
              1e-9);
  EXPECT_EQ(reference.poses[0].pose.position.x, 0.5);
  EXPECT_NEAR(
      yawFromQuaternion(Eigen::Quaterniond(
          reference.poses[N - 1].pose.orientation.w, reference.poses[N - 1].pose.orientation.x,
          reference.poses[N - 1].pose.orientation.y, reference.poses[N - 1].pose.orientation.z)),
      0.4, 1e-12);

  // Stale odometry: hover thrust held from the last valid state (the model's, which the
  // Supervisor sends divided by the thrust effectiveness).
  o.last_was_bad = true;
  for (int i = 41; i <= 60; ++i) tick(i);  // copied: 60
  ASSERT_TRUE(feed.build("world", ros::Time(6.0), predicted, reference));
  x = o.x;
  for (int k = 0; k < N; ++k)
    x = problem.model().step(x, problem.uHover(), sup.observer().estimate());
  EXPECT_NEAR(predicted.poses[N].pose.position.z, x(kPz), 1e-12);
}

// A request is answered between two ticks of a thread that never waits; one that nobody
// answers is withdrawn after its timeout.
TEST(RequestMailbox, RequestsAreAnsweredOrWithdrawn) {
  RequestMailbox mailbox;
  std::atomic<bool> alive{true};
  std::thread query([&] {
    while (alive.load()) {
      if (mailbox.pending() == 2) mailbox.answer(true, "done 2");
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  });
  bool ok = false;
  std::string text;
  ASSERT_TRUE(mailbox.call(2, std::chrono::seconds(5), alive, ok, text));
  EXPECT_TRUE(ok);
  EXPECT_EQ(text, "done 2");
  const auto start = Clock::now();
  EXPECT_FALSE(mailbox.call(3, std::chrono::milliseconds(50), alive, ok, text));  // unanswered
  EXPECT_GE(Clock::now() - start, std::chrono::milliseconds(50));
  EXPECT_EQ(mailbox.pending(), 0);  // withdrawn
  alive = false;
  query.join();
  EXPECT_FALSE(mailbox.call(2, std::chrono::seconds(5), alive, ok, text));  // nobody there
}

// Unset keys keep the defaults of config/ros/npe_controller.yaml; set ones land in their
// fields, the frames and the twist frame in the odometry convention.
TEST(ControllerParams, DefaultsAndValues) {
  ControllerParams p;
  EXPECT_EQ(readControllerParams(XmlRpc::XmlRpcValue(), "/share/npe.yaml", p), "");
  EXPECT_EQ(p.controller, "npe");
  EXPECT_EQ(p.config, "/share/npe.yaml");
  EXPECT_EQ(p.rate_hz, 200.0);
  EXPECT_EQ(p.odometry.twist_frame, TwistFrame::kChild);
  EXPECT_EQ(p.odometry.body_frame, "base_link");

  XmlRpc::XmlRpcValue v;
  v["controller"] = "pd";
  v["config"] = "";  // empty: the default
  v["table_out"] = "/tmp/t.bin";
  v["rate"] = 100;  // an int for a double
  v["odometry_timeout"] = 0.2;
  v["hover_hold_time"] = 1.5;
  v["compensate_odometry_delay"] = false;
  v["max_reference_jump"] = 2.0;
  v["path_length"] = 10;
  v["world_frame"] = "map";
  v["body_frame"] = "fcu";
  v["odometry_twist_frame"] = "world";
  v["realtime_priority"] = 80;
  v["diag_misses_error"] = 5;
  ControllerParams q;
  ASSERT_EQ(readControllerParams(v, "/share/npe.yaml", q), "");
  EXPECT_EQ(q.controller, "pd");
  EXPECT_EQ(q.config, "/share/npe.yaml");
  EXPECT_EQ(q.table_out, "/tmp/t.bin");
  EXPECT_EQ(q.rate_hz, 100.0);
  EXPECT_EQ(q.supervision.odometry_timeout_s, 0.2);
  EXPECT_EQ(q.supervision.hover_hold_time_s, 1.5);
  EXPECT_FALSE(q.supervision.compensate_odometry_delay);
  EXPECT_EQ(q.max_reference_jump_m, 2.0);
  EXPECT_EQ(q.path_length, 10);
  EXPECT_EQ(q.odometry.world_frame, "map");
  EXPECT_EQ(q.odometry.body_frame, "fcu");
  EXPECT_EQ(q.odometry.twist_frame, TwistFrame::kWorld);
  EXPECT_EQ(q.realtime_priority, 80);
  EXPECT_EQ(q.health.misses_error, 5);

  // The Supervisor of the parameters; the start-up line quotes the frame the twist is in.
  q.config = kConfig;
  NpeSettings settings;
  const std::unique_ptr<Supervisor> sup = makeSupervisor(q, settings);
  EXPECT_STREQ(sup->controller().name(), "pd");
  EXPECT_EQ(sup->controller().scheduler(), nullptr);
  EXPECT_EQ(settings.model.horizon, loadSettings(kConfig).model.horizon);
  const std::string line = describeStartup(q, *sup);
  EXPECT_EQ(line.rfind("controller pd, config " + kConfig + ", N = ", 0), 0u) << line;
  EXPECT_NE(line.find(", 100 Hz, odometry_timeout 0.200 s, odometry twist in the world frame "
                      "(map), table_out '/tmp/t.bin', disturbance observer "),
            std::string::npos)
      << line;
  p.config = kConfig;  // npe: its worker on a thread of its own
  EXPECT_NE(makeSupervisor(p, settings)->controller().scheduler(), nullptr);
  p.config = kConfig + ".missing";
  EXPECT_ANY_THROW(makeSupervisor(p, settings));
}

// Each refusal is one line that names the parameter; the reader's come first.
TEST(ControllerParams, RefusalsNameTheParameter) {
  const auto refusal = [](const char* key, XmlRpc::XmlRpcValue value) {
    XmlRpc::XmlRpcValue v;
    v[key] = value;
    ControllerParams p;
    return readControllerParams(v, "npe.yaml", p);
  };
  EXPECT_EQ(refusal("rate", 5000.0),
            "npe_controller: parameter ~rate: 5000 Hz is outside [1, 2000]");
  EXPECT_EQ(refusal("odometry_timout", 0.2)
                .rfind("npe_controller: unknown parameter ~odometry_timout", 0),
            0u);
  EXPECT_EQ(refusal("odometry_twist_frame", "body"),
            "npe_controller: parameter ~odometry_twist_frame: 'body' is not one of child, world");
  EXPECT_EQ(refusal("controller", "mpc"),
            "npe_controller: parameter ~controller: 'mpc' is not one of npe, lmpc, pd, nmpc");
  EXPECT_EQ(refusal("world_frame", ""),
            "npe_controller: parameters ~world_frame and ~body_frame must not be empty");
  EXPECT_EQ(refusal("body_frame", ""),
            "npe_controller: parameters ~world_frame and ~body_frame must not be empty");
  // Across keys: the odometry age that warns must be below the timeout.
  EXPECT_EQ(
      refusal("odometry_timeout", 0.01)
          .rfind("npe_controller: parameter ~diag_odometry_age_warn: 0.05 s must not exceed", 0),
      0u);
}

PublisherCounts publisherCounts(std::uint64_t published, std::uint64_t skipped,
                                std::uint64_t replaced) {
  PublisherCounts c;
  c.delay.count = published;
  c.delay.mean_us = 35.4;
  c.delay.max_us = 120.0;
  c.skipped = skipped;
  c.replaced = replaced;
  return c;
}

// The log timer's lines: the safe mode of the last tick, drops warned of as they grow, the
// publishers' summary at the 20th call (10 s at 2 Hz), then every 60th.
TEST(LogFeed, LinesOfTheLogTimer) {
  SupervisorSettings supervision;
  supervision.odometry_timeout_s = 0.1;
  supervision.hover_hold_time_s = 2.0;
  LogFeed log(supervision);
  const PublisherCounts none = publisherCounts(0, 0, 0);
  const LogFeed::Lines* l = &log.report(none, none);  // before the first tick
  EXPECT_EQ(l->mode, ControlMode::kNoOdometry);
  EXPECT_EQ(l->mode_text, "no valid odometry yet: commanding zero thrust");
  EXPECT_FALSE(l->dropped);
  EXPECT_FALSE(l->publishing);

  TickResult tick;
  tick.mode = ControlMode::kStaleHover;
  tick.odometry_age_s = 0.25;
  log.addTick(tick);
  l = &log.report(none, none);
  EXPECT_EQ(l->mode_text,
            "odometry stale or invalid (last valid 0.250 s ago, timeout 0.100 s): holding hover "
            "thrust with zero moments");
  tick.mode = ControlMode::kStaleZero;
  tick.odometry_age_s = 2.54;
  log.addTick(tick);
  EXPECT_EQ(log.report(none, none).mode_text,
            "odometry stale or invalid for 2.5 s (> hover_hold_time 2.0 s): commanding zero "
            "thrust");
  tick.mode = ControlMode::kControl;
  log.addTick(tick);
  l = &log.report(publisherCounts(10, 1, 2), publisherCounts(10, 0, 1));  // call 4
  EXPECT_EQ(l->mode, ControlMode::kControl);
  EXPECT_EQ(l->mode_text, "");
  ASSERT_TRUE(l->dropped);
  EXPECT_EQ(l->dropped_text,
            "4 npe/status or npe/disturbance messages not published so far (publisher thread "
            "busy or late)");
  EXPECT_FALSE(log.report(publisherCounts(10, 1, 2), publisherCounts(10, 0, 1)).dropped);
  EXPECT_TRUE(log.report(publisherCounts(10, 1, 2), publisherCounts(10, 1, 1)).dropped);  // 6

  int summaries = 0;
  for (int call = 7; call <= 140; ++call) {
    l = &log.report(publisherCounts(20, 0, 0), publisherCounts(7, 0, 0));
    if (!l->publishing) continue;
    ++summaries;
    EXPECT_TRUE(call == 20 || call == 80 || call == 140) << call;
    EXPECT_EQ(l->publishing_text,
              "fill-to-publish: npe/status 20 published, delay mean 35 us max 120 us, 0 skipped, "
              "0 replaced; npe/disturbance 7 published, delay mean 35 us max 120 us, 0 skipped, 0 "
              "replaced");
  }
  EXPECT_EQ(summaries, 3);
}

// The services without a table, or without table_out, are refused at once; the observer's
// reset is every controller's.
TEST(ServiceRequests, RefusedWithoutATable) {
  const NpeSettings settings = loadSettings(kConfig);
  Supervisor sup(makeController("pd", settings, SchedulerOptions()), settings,
                 SupervisorSettings());
  int cleared = 0;
  ServiceRequests pd(sup, "pd", "/tmp/unused.bin", [&] { ++cleared; });
  std::atomic<bool> alive{true};
  std::string message;
  EXPECT_FALSE(pd.call(ServiceRequest::kSave, alive, message));
  EXPECT_EQ(message, "controller pd has no table");
  EXPECT_FALSE(pd.call(ServiceRequest::kClear, alive, message));
  EXPECT_EQ(message, "controller pd has no table");
  ServiceRequests nowhere(sup, "pd", "", [&] { ++cleared; });
  EXPECT_FALSE(nowhere.call(ServiceRequest::kSave, alive, message));
  EXPECT_EQ(message, "parameter table_out is empty: nowhere to save");
  // Nobody serves it (the query thread is gone): withdrawn.
  alive = false;
  EXPECT_FALSE(pd.call(ServiceRequest::kResetObserver, alive, message));
  EXPECT_EQ(message, "the query thread did not answer within 10 s");

  alive = true;
  std::atomic<bool> serving{true};
  std::thread query([&] {
    while (serving.load()) {
      pd.serve();
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  });
  const bool ok = pd.call(ServiceRequest::kResetObserver, alive, message);
  serving = false;
  query.join();
  EXPECT_TRUE(ok);
  EXPECT_EQ(message, sup.observer().enabled()
                         ? "disturbance estimate reset to zero"
                         : "disturbance estimate reset (the observer is disabled)");
  EXPECT_EQ(cleared, 0);
}

// Save (written on the saver thread, answered once finished) and clear, served between the
// ticks of a thread that neither waits nor allocates.
TEST(ServiceRequests, SaveAndClearBetweenTicksWithoutAllocation) {
  const NpeSettings settings = loadSettings(kConfig);
  SchedulerOptions opt;
  opt.mode = WorkerMode::kDeterministic;
  opt.deliver_after_ticks = 1;
  Supervisor sup(makeController("npe", settings, opt), settings, SupervisorSettings());
  OdometryInput o;
  o.have_good = true;
  ReferenceSamples takeoff;
  takeoff.count = 1;
  takeoff.time_s[0] = 0.0;
  takeoff.position_m[0] = Eigen::Vector3d(0, 0, 1);
  takeoff.velocity_mps[0] = Eigen::Vector3d::Zero();
  takeoff.yaw_rad[0] = 0.0;
  for (int i = 0; i < 40; ++i) {
    o.received_s = i * 0.005;
    sup.tick(o.received_s, o.received_s, o, &takeoff);
  }
  const NpeScheduler& npe = *sup.controller().scheduler();
  const int n = npe.table().size();
  ASSERT_GT(n, 0);
  const std::string table_out =
      ::testing::TempDir() + "npe_service_requests_" + std::to_string(::getpid()) + ".bin";
  std::remove(table_out.c_str());
  std::atomic<int> cleared{0};
  ServiceRequests requests(sup, "npe", table_out, [&] { ++cleared; });

  std::atomic<bool> alive{true}, serving{true};
  std::atomic<long> query_allocations{-1};
  std::thread query([&] {
    requests.serve();  // nothing pending
    countThisThread();
    g_allocations = 0;
    g_count_allocations = true;
    while (serving.load()) {
      requests.serve();
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    g_count_allocations = false;
    query_allocations = g_allocations.load();
  });
  std::string message;
  const bool saved = requests.call(ServiceRequest::kSave, alive, message);
  EXPECT_TRUE(saved) << message;
  EXPECT_NE(message.find(std::to_string(n) + " elements"), std::string::npos) << message;
  const bool clear = requests.call(ServiceRequest::kClear, alive, message);
  serving = false;
  query.join();
  g_count_only_marked_threads = false;  // the tests after this one count every thread
  EXPECT_EQ(query_allocations.load(), 0);
  EXPECT_TRUE(clear);
  EXPECT_EQ(message, "cleared " + std::to_string(n) + " elements");
  EXPECT_EQ(npe.table().size(), 0);
  EXPECT_EQ(cleared.load(), 1);

  // The files before start and after stop: table_in loaded into another table, table_out
  // saved at once.
  Supervisor other(makeController("npe", settings, opt), settings, SupervisorSettings());
  ServiceRequests reloaded(other, "npe", table_out + ".again", [] {});
  std::string line;
  EXPECT_TRUE(reloaded.loadTable(table_out, line));
  EXPECT_EQ(line, "loaded " + std::to_string(n) + " table elements from " + table_out);
  EXPECT_TRUE(reloaded.saveTable(line));
  EXPECT_EQ(line, "saved " + std::to_string(n) + " table elements to " + table_out + ".again");
  std::remove((table_out + ".again").c_str());
  std::remove(table_out.c_str());
  EXPECT_FALSE(reloaded.loadTable(table_out, line));  // gone
  EXPECT_EQ(line.rfind("table_in " + table_out + " refused (", 0), 0u) << line;
  EXPECT_NE(line.find("): starting with an empty table"), std::string::npos) << line;
  ServiceRequests nowhere(other, "npe", "/nonexistent/dir/table.bin", [] {});
  EXPECT_FALSE(nowhere.saveTable(line));
  EXPECT_EQ(line.rfind("could not save the table to /nonexistent/dir/table.bin: ", 0), 0u) << line;
}

}  // namespace
}  // namespace npe
