// npe_replay's engine (node/replay.h) without a ROS master: a flight flown here through the
// node's own path (InputGate, Supervisor) on the Simbody plant with a deterministic worker,
// written to a bag as the node and its recorder would have written it, replays to exactly
// the commands that were sent; with another worker latency it does not, by little.
#include "npe_control/node/replay.h"

#include "npe_control/ControllerStatus.h"
#include "npe_control/core/controller.h"
#include "npe_control/node/inputs.h"
#include "npe_control/node/status.h"
#include "npe_control/sim/quadrotor_plant.h"
#include "npe_control/sim/scenario.h"

#include <geometry_msgs/WrenchStamped.h>
#include <rosbag/bag.h>

#include <gtest/gtest.h>

#include <unistd.h>
#include <chrono>
#include <cstdio>
#include <string>

namespace npe {
namespace {

using SteadyClock = std::chrono::steady_clock;
const std::string kSource = NPE_SOURCE_DIR;

SteadyClock::time_point steadyAt(double s) {
  return SteadyClock::time_point(
      std::chrono::duration_cast<SteadyClock::duration>(std::chrono::duration<double>(s)));
}

// ROS time of tick k: on the nanosecond grid, as a bag stores it.
ros::Time tickTime(long k) { return ros::Time(100, 0) + ros::Duration(0, 5000000) * k; }

std::string tempBag(const char* name) {
  return "/tmp/npe_test_replay_" + std::to_string(getpid()) + "_" + name + ".bag";
}

// How the node's view of the odometry differs from the recorder's.
struct Differences {
  long starved_from = -1, starved_to = -1;  ///< the node gets these ticks' odometry at the last
  long again_from = -1, again_to = -1;      ///< a second such stretch
  long missing_from = -1, missing_to = -1;  ///< odometry the recorder does not get
};

// Flies `ticks` ticks of `controller` (worker latency `latency_ticks`) from the ground to a
// 1 m setpoint, then a trajectory point 0.5 m to the side, and writes what the node and a
// recorder of launch/sim_common.launch would have: odometry 1 ms before each tick, the
// references when received, npe/status and command/wrench stamped at the tick. with_status
// false leaves npe/status out. Returns the commands sent and, in *modes, the ticks' modes.
std::vector<Vector4> record(const std::string& path, const std::string& controller,
                            int latency_ticks, int ticks, bool with_status,
                            const Differences& differ = Differences(),
                            std::vector<ControlMode>* modes = nullptr) {
  const NpeSettings settings = loadSettings(kSource + "/config/npe.yaml");
  const Scenario scenario = loadScenario(kSource + "/config/scenarios/takeoff_land.yaml");
  SchedulerOptions opt;
  opt.mode = WorkerMode::kDeterministic;
  opt.deliver_after_ticks = latency_ticks;
  Supervisor sup(makeController(controller, settings, opt), settings, SupervisorSettings());
  InputGate gate(OdometryConvention(), 0.1, 5.0);
  QuadrotorPlant plant(settings.vehicle, scenario.sim, 0);
  plant.resetToStart(scenario);

  rosbag::Bag bag(path, rosbag::bagmode::Write);
  std::vector<Vector4> sent;
  std::vector<nav_msgs::Odometry> late;  // received by the recorder, not yet by the node
  npe_control::ControllerStatus status;
  status.controller = controller;
  for (long k = 0; k < ticks; ++k) {
    const ros::Time t = tickTime(k);
    if (k == 0 || k == 300) {  // the references, received 2 ms before the tick
      const ros::Time received = t - ros::Duration(0, 2000000);
      double jump = 0.0;
      if (k == 0) {
        geometry_msgs::PoseStamped p;
        p.header.stamp = received;
        p.header.frame_id = "world";
        p.pose.position.z = 1.0;
        p.pose.orientation.w = 1.0;
        EXPECT_EQ(gate.offerSetpoint(p, received.toSec(), &jump), ReferenceCheck::kOk);
        bag.write("/setpoint", received, p);
      } else {
        trajectory_msgs::MultiDOFJointTrajectory r;
        r.header.stamp = received;
        r.header.frame_id = "world";
        r.points.resize(1);
        trajectoryPoint(Eigen::Vector3d(0.5, 0, 1), Eigen::Vector3d::Zero(), 0.0, 0.0, r.points[0]);
        EXPECT_EQ(gate.offerTrajectory(r, received.toSec(), &jump), ReferenceCheck::kOk);
        bag.write("/reference", received, r);
      }
    }
    const ros::Time received = t - ros::Duration(0, 1000000);
    nav_msgs::Odometry o;
    o.header.stamp = received;
    o.header.frame_id = "world";
    o.child_frame_id = "base_link";
    odometryFromState(plant.odometry(), TwistFrame::kChild, o);
    const auto in = [k](long from, long to) { return k >= from && k < to; };
    // The node's steady clock: the tick's (k periods), 1 ms before it.
    const double t_s = k * (1.0 / 200.0);
    const auto arrival = steadyAt(t_s - (t.toSec() - received.toSec()));
    if (in(differ.starved_from, differ.starved_to) || in(differ.again_from, differ.again_to)) {
      late.push_back(o);
    } else {
      for (const nav_msgs::Odometry& m : late)  // all at once, now
        gate.offerOdometry(m, received.toSec(), arrival);
      late.clear();
      gate.offerOdometry(o, received.toSec(), arrival);
    }
    if (!in(differ.missing_from, differ.missing_to)) bag.write("/odometry", received, o);

    const OdometryInput odometry = gate.odometry(steadyAt(0.0));
    const ReferenceSamples* reference = gate.reference();
    // The node's clock: its deadlines k period (it wakes on time here).
    const TickResult& r = sup.tick(t_s, t.toSec(), odometry, reference);
    sent.push_back(r.u);
    if (modes) modes->push_back(r.mode);
    plant.step(r.u, 0.005);
    fillStatus(sup, r, odometry, reference, gate.refused(), RateLoopStats(), 0.0, status);
    status.header.stamp = t;
    status.control_step_ms = 0.0;  // the stamp is the tick's start
    if (with_status) bag.write("/npe/status", t, status);
    geometry_msgs::WrenchStamped w;
    w.header.stamp = t;
    wrenchFromInput(r.u, w.wrench);
    bag.write("/command/wrench", t + ros::Duration(0, 100000), w);
  }
  bag.close();
  return sent;
}

TEST(Replay, ADeterministicFlightReplaysExactly) {
  const std::string bag = tempBag("npe");
  const std::vector<Vector4> sent = record(bag, "npe", 3, 600, true);
  ASSERT_EQ(sent.size(), 600u);
  const RecordedFlight flight = readFlight(bag);
  EXPECT_EQ(flight.tick_source, "npe/status");
  EXPECT_EQ(flight.controller, "npe");
  EXPECT_EQ(flight.odometry.size(), 600u);
  EXPECT_EQ(flight.references.size(), 2u);
  ASSERT_EQ(flight.ticks.size(), 600u);
  ASSERT_FALSE(flight.job_latency_ticks.empty());
  for (int l : flight.job_latency_ticks) EXPECT_EQ(l, 3);

  const NpeSettings settings = loadSettings(kSource + "/config/npe.yaml");
  const ReplayResult r = replayFlight(flight, settings, ReplayOptions());
  EXPECT_EQ(r.controller, "npe");
  EXPECT_EQ(r.latency_ticks, -1);  // the recorded latencies
  EXPECT_EQ(r.median_latency_ticks, 3);
  EXPECT_EQ(r.jobs_at_median_latency, 0);
  EXPECT_EQ(r.jobs_at_recorded_latency, static_cast<long>(flight.job_latency_ticks.size()));
  ASSERT_EQ(r.ticks.size(), 600u);
  EXPECT_EQ(r.odometry_matched, 600);
  EXPECT_GT(r.elements_added, 2);
  // Exact but for the receipt times, which pass through differences of ROS times.
  for (std::size_t k = 0; k < sent.size(); ++k)
    ASSERT_LT((r.ticks[k].u - sent[k]).cwiseAbs().maxCoeff(), 1e-9) << "tick " << k;
  const ReplayComparison c = compareReplay(r);
  std::printf("REPLAY of a deterministic flight: largest difference %.3g\n",
              c.max_difference.maxCoeff());
  EXPECT_EQ(c.ticks, 600);
  EXPECT_EQ(c.identical, 600);
  EXPECT_EQ(c.same_id, 600);
  EXPECT_GT(c.rms_recorded(0), 5.0);  // thrust about m g

  // Elements that arrive later: other commands around the arrivals, by little.
  ReplayOptions late;
  late.latency_ticks = 6;
  const ReplayComparison d = compareReplay(replayFlight(flight, settings, late));
  std::printf(
      "REPLAY latency 6 instead of 3 ticks: %ld of %ld ticks identical, %ld same id, rms "
      "difference F %.4g N, tau %.3g %.3g %.3g N m, max F %.4g N\n",
      d.identical, d.ticks, d.same_id, d.rms_difference(0), d.rms_difference(1),
      d.rms_difference(2), d.rms_difference(3), d.max_difference(0));
  EXPECT_LT(d.identical, d.ticks);
  EXPECT_LT(d.same_id, d.ticks);
  EXPECT_LT(d.rms_difference(0), 0.1 * c.rms_recorded(0));
  std::remove(bag.c_str());
}

// The node and the recorder saw different odometry: the node none at first while the bag
// has some, then messages the recorder missed, then late odometry that put the node in
// hover hold while the bag got it on time. The status's stamps and modes give the replay
// what the node had.
TEST(Replay, WhatTheNodeSawNotWhatTheBagGot) {
  const std::string bag = tempBag("differ");
  Differences differ;
  differ.starved_from = 0, differ.starved_to = 10;   // no odometry yet for the node
  differ.missing_from = 20, differ.missing_to = 31;  // the recorder dropped 11
  differ.again_from = 300, differ.again_to = 360;    // 0.3 s late: hover hold
  std::vector<ControlMode> modes;
  const std::vector<Vector4> sent = record(bag, "npe", 3, 600, true, differ, &modes);
  ASSERT_EQ(modes[5], ControlMode::kNoOdometry);
  ASSERT_EQ(modes[350], ControlMode::kStaleHover);
  const RecordedFlight flight = readFlight(bag);
  EXPECT_EQ(flight.odometry.size(), 589u);
  const ReplayResult r =
      replayFlight(flight, loadSettings(kSource + "/config/npe.yaml"), ReplayOptions());
  EXPECT_EQ(r.odometry_made, 11);
  ASSERT_EQ(r.ticks.size(), sent.size());
  double worst = 0.0;
  for (std::size_t k = 0; k < sent.size(); ++k) {
    ASSERT_EQ(r.ticks[k].mode, modes[k]) << "tick " << k;
    EXPECT_EQ(r.ticks[k].id, r.ticks[k].recorded.id) << "tick " << k;
    worst = std::max(worst, (r.ticks[k].u - sent[k]).cwiseAbs().maxCoeff());
  }
  // The made messages' body rates are the next message's: a trace in the observer.
  std::printf("REPLAY with different views: largest difference %.3g\n", worst);
  EXPECT_LT(worst, 1e-6);
  std::remove(bag.c_str());
}

TEST(Replay, ABaselineReplaysExactlyFromCommandsAlone) {
  const std::string bag = tempBag("lmpc");
  const std::vector<Vector4> sent = record(bag, "lmpc", 0, 400, false);
  const RecordedFlight flight = readFlight(bag);
  EXPECT_EQ(flight.tick_source, "command/wrench");
  EXPECT_EQ(flight.controller, "");
  ASSERT_EQ(flight.ticks.size(), 400u);
  ReplayOptions opt;
  opt.controller = "lmpc";
  const ReplayResult r = replayFlight(flight, loadSettings(kSource + "/config/npe.yaml"), opt);
  EXPECT_EQ(r.odometry_matched, 0);  // by receipt time: no status to match
  // Without status the stamps stand in for the node's clock (the observer's time steps,
  // the prediction over the odometry's age).
  const ReplayComparison c = compareReplay(r);
  std::printf("REPLAY from commands alone: largest difference %.3g\n", c.max_difference.maxCoeff());
  EXPECT_LT(c.max_difference.maxCoeff(), 1e-6);
  EXPECT_EQ(c.same_id, -1);  // no status: ids unknown
  std::remove(bag.c_str());
}

TEST(Replay, BadBagsAreRefusedWithOneLine) {
  try {
    readFlight("/nonexistent/flight.bag");
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()).find("/nonexistent/flight.bag: "), 0u) << e.what();
  }
  const std::string empty = tempBag("empty");
  {
    rosbag::Bag bag(empty, rosbag::bagmode::Write);
    geometry_msgs::WrenchStamped w;
    bag.write("/command/wrench", ros::Time(1, 0), w);
  }
  try {
    readFlight(empty);
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), empty + ": no /odometry messages");
  }
  std::remove(empty.c_str());
}

}  // namespace
}  // namespace npe
