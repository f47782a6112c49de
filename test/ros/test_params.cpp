// Strict private-parameter reading (no roscore: the namespace is built as XmlRpc values, as
// ros::param::get returns it).
#include "npe_control/node/params.h"

#include <gtest/gtest.h>

#include <limits>
#include <string>
#include <vector>

namespace npe {
namespace {

XmlRpc::XmlRpcValue sample() {
  XmlRpc::XmlRpcValue v;
  v["rate"] = 200.0;
  v["path_length"] = 5000;
  v["odometry_timeout"] = 1;  // roslaunch types value="1" as an int
  v["controller"] = "npe";
  v["exit_at_end"] = true;
  return v;
}

TEST(Params, ReadsKnownKeysAndKeepsDefaults) {
  ParamReader p("node", sample());
  double rate = 0, timeout = 0, absent = 42.0;
  int length = 0;
  std::string name;
  bool exit_at_end = false;
  p.read("rate", rate, Range::closed(1, 2000), "Hz");
  p.read("odometry_timeout", timeout, Range::above(0), "s");
  p.read("absent", absent, Range::any(), "m");
  p.read("path_length", length, Range::atLeast(2));
  p.read("controller", name);
  p.read("exit_at_end", exit_at_end);
  EXPECT_TRUE(p.ok()) << p.error();
  EXPECT_EQ(p.error(), "");
  EXPECT_EQ(rate, 200.0);
  EXPECT_EQ(timeout, 1.0);
  EXPECT_EQ(absent, 42.0);
  EXPECT_EQ(length, 5000);
  EXPECT_EQ(name, "npe");
  EXPECT_TRUE(exit_at_end);
}

TEST(Params, UnknownKeyIsRefusedByName) {
  XmlRpc::XmlRpcValue v = sample();
  v["odometry_timout"] = 0.2;  // the typo this exists for
  ParamReader p("npe_controller", v);
  double rate = 0, timeout = 0.1;
  int length = 0;
  std::string name;
  bool exit_at_end = false;
  p.read("rate", rate, Range::closed(1, 2000), "Hz");
  p.read("odometry_timeout", timeout, Range::above(0), "s");
  p.read("path_length", length, Range::atLeast(2));
  p.read("controller", name);
  p.read("exit_at_end", exit_at_end);
  ASSERT_FALSE(p.ok());
  const std::string e = p.error();
  EXPECT_EQ(e.find("npe_controller: unknown parameter ~odometry_timout (known: "), 0u) << e;
  EXPECT_NE(e.find("odometry_timeout"), std::string::npos) << e;  // the list of known keys
  EXPECT_EQ(e.find('\n'), std::string::npos);
  EXPECT_EQ(timeout, 1.0);  // the correctly spelt key was still read
}

TEST(Params, WrongTypeAndRangeAreRefusedAndLeaveTheDefault) {
  XmlRpc::XmlRpcValue v;
  v["rate"] = "fast";
  v["path_length"] = 1.5;  // an int parameter does not take a double
  v["odometry_timeout"] = 0.0;
  v["hover_hold_time"] = -1;
  v["table_in"] = 3;
  v["exit_at_end"] = 1;
  v["marker_rate"] = std::numeric_limits<double>::quiet_NaN();
  ParamReader p("n", v);
  double rate = 200, timeout = 0.1, hold = 2.0, marker = 5.0;
  int length = 5000;
  std::string table = "keep";
  bool exit_at_end = true;
  p.read("rate", rate, Range::closed(1, 2000), "Hz");
  p.read("path_length", length, Range::atLeast(2));
  p.read("odometry_timeout", timeout, Range::above(0), "s");
  p.read("hover_hold_time", hold, Range::atLeast(0), "s");
  p.read("table_in", table);
  p.read("exit_at_end", exit_at_end);
  p.read("marker_rate", marker, Range::above(0), "Hz");
  const auto all = p.problems();
  ASSERT_EQ(all.size(), 7u);
  EXPECT_EQ(all[0], "parameter ~rate: expected a number [Hz], got a string");
  EXPECT_EQ(all[1], "parameter ~path_length: expected an int, got a double");
  EXPECT_EQ(all[2], "parameter ~odometry_timeout: 0 s is outside > 0");
  EXPECT_EQ(all[3], "parameter ~hover_hold_time: -1 s is outside >= 0");
  EXPECT_EQ(all[4].find("parameter ~table_in: expected a string, got an int"), 0u);
  EXPECT_EQ(all[5], "parameter ~exit_at_end: expected true or false, got an int");
  EXPECT_EQ(all[6], "parameter ~marker_rate: nan Hz is outside > 0");
  EXPECT_EQ(p.error(), "n: " + all[0] + " (and 6 more problems)");
  EXPECT_EQ(rate, 200.0);
  EXPECT_EQ(length, 5000);
  EXPECT_EQ(timeout, 0.1);
  EXPECT_EQ(hold, 2.0);
  EXPECT_EQ(table, "keep");
  EXPECT_TRUE(exit_at_end);
  EXPECT_EQ(marker, 5.0);
}

TEST(Params, OneOfChoices) {
  const std::vector<std::string> frames = {"child", "world"};
  XmlRpc::XmlRpcValue v;
  v["a"] = "world";
  v["b"] = "body";
  v["c"] = 1;
  ParamReader p("npe_controller", v);
  std::string a = "child", b = "child", c = "child", absent = "not checked when absent";
  p.read("a", a, frames);
  p.read("b", b, frames);
  p.read("c", c, frames);
  p.read("absent", absent, frames);
  const auto all = p.problems();
  ASSERT_EQ(all.size(), 2u) << p.error();
  EXPECT_EQ(all[0], "parameter ~b: 'body' is not one of child, world");
  EXPECT_EQ(all[1].find("parameter ~c: expected a string, got an int"), 0u) << all[1];
  EXPECT_EQ(a, "world");
  EXPECT_EQ(b, "child");
  EXPECT_EQ(c, "child");
  EXPECT_EQ(absent, "not checked when absent");
}

TEST(Params, NestedNamespaceIsAnUnknownKey) {
  XmlRpc::XmlRpcValue v;
  v["rate"] = 100.0;
  v["gains"]["kp"] = 1.0;
  ParamReader p("n", v);
  double rate = 0;
  p.read("rate", rate, Range::closed(1, 2000), "Hz");
  EXPECT_EQ(p.error(), "n: unknown parameter ~gains (known: rate)");
}

TEST(Params, NoParametersAtAll) {
  ParamReader p("n", XmlRpc::XmlRpcValue());
  double rate = 7;
  p.read("rate", rate, Range::closed(1, 2000), "Hz");
  EXPECT_TRUE(p.ok());
  EXPECT_EQ(rate, 7.0);
}

TEST(Params, RangeEnds) {
  EXPECT_TRUE(Range::closed(1, 2).contains(1));
  EXPECT_TRUE(Range::closed(1, 2).contains(2));
  EXPECT_FALSE(Range::closed(1, 2).contains(2.0000001));
  EXPECT_FALSE(Range::above(0).contains(0));
  EXPECT_TRUE(Range::atLeast(0).contains(0));
  EXPECT_FALSE(Range::aboveUpTo(0, 1000).contains(0));
  EXPECT_TRUE(Range::aboveUpTo(0, 1000).contains(1000));
  EXPECT_FALSE(Range::any().contains(std::numeric_limits<double>::infinity()));
  EXPECT_EQ(Range::aboveUpTo(0, 1000).describe(), "(0, 1000]");
  EXPECT_EQ(Range::closed(1, 2000).describe(), "[1, 2000]");
}

}  // namespace
}  // namespace npe
