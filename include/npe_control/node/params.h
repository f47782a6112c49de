/// @file params.h
/// Strict reading of a node's private ROS parameters. ros::NodeHandle::param() silently
/// falls back to the default for a misspelt key (`odometry_timout`) or a value of the wrong
/// type (`rate: "fast"`); a flight controller must not start on a configuration it did not
/// understand. ParamReader reads every key the node knows with its type, unit and range,
/// and refuses the keys it was not asked for.
///
/// Use (setup only, never in a real-time thread; it allocates):
///   ParamReader params("npe_controller", privateParams(pnh));
///   params.read("rate", rate_hz_, Range::closed(1.0, 2000.0), "Hz");
///   ...
///   if (!params.ok()) { ROS_FATAL("%s", params.error().c_str()); return false; }
#pragma once

#include <xmlrpcpp/XmlRpcValue.h>

#include <set>
#include <string>
#include <vector>

namespace ros {
class NodeHandle;
}

namespace npe {

/// Accepted interval of a numeric parameter; each end is closed, open or absent.
struct Range {
  double lo = 0.0, hi = 0.0;
  bool has_lo = false, has_hi = false;
  bool lo_open = false, hi_open = false;

  static Range any() { return {}; }
  static Range closed(double lo, double hi) { return {lo, hi, true, true, false, false}; }
  static Range atLeast(double lo) { return {lo, 0.0, true, false, false, false}; }
  static Range above(double lo) { return {lo, 0.0, true, false, true, false}; }
  /// (lo, hi]
  static Range aboveUpTo(double lo, double hi) { return {lo, hi, true, true, true, false}; }

  bool contains(double v) const;
  /// "[1, 2000]", "> 0", ">= 0", "(0, 1000]", "any".
  std::string describe() const;
};

/// The node's private namespace as one XmlRpc struct (an empty struct when nothing is set).
XmlRpc::XmlRpcValue privateParams(const ros::NodeHandle& pnh);

class ParamReader {
 public:
  /// `node` prefixes every message; `params` is the private namespace as a struct (anything
  /// else, e.g. an invalid value, is treated as "no parameters set").
  ParamReader(std::string node, const XmlRpc::XmlRpcValue& params);

  /// Each read() leaves `value` untouched when the key is absent (the caller's default) and
  /// records a problem when it is present with the wrong type or outside `range`. A double
  /// parameter accepts an integer value (roslaunch types value="0" as int).
  void read(const std::string& key, double& value, const Range& range, const char* unit);
  void read(const std::string& key, int& value, const Range& range);
  void read(const std::string& key, bool& value);
  void read(const std::string& key, std::string& value);
  /// A string that must be one of `choices`: "parameter ~key: 'x' is not one of a, b".
  void read(const std::string& key, std::string& value, const std::vector<std::string>& choices);

  /// After all reads: true when every key present was read and valid.
  bool ok() const { return problems().empty(); }
  /// One line: "<node>: parameter ~rate: 5000 Hz is outside [1, 2000]" or "<node>: unknown
  /// parameter ~odometry_timout (known: ...)", with "(and N more problems)" when there are
  /// several. Empty when ok().
  std::string error() const;
  /// Every problem, one line each (the unknown keys last).
  std::vector<std::string> problems() const;

 private:
  const XmlRpc::XmlRpcValue* find(const std::string& key);

  std::string node_;
  XmlRpc::XmlRpcValue params_;
  std::set<std::string> known_;
  std::vector<std::string> problems_;
};

}  // namespace npe
