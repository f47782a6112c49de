#include "npe_control/node/params.h"

#include <ros/node_handle.h>
#include <ros/param.h>

#include <cmath>
#include <sstream>
#include <utility>

namespace npe {
namespace {

std::string number(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

const char* typeName(XmlRpc::XmlRpcValue::Type type) {
  switch (type) {
    case XmlRpc::XmlRpcValue::TypeBoolean:
      return "a bool";
    case XmlRpc::XmlRpcValue::TypeInt:
      return "an int";
    case XmlRpc::XmlRpcValue::TypeDouble:
      return "a double";
    case XmlRpc::XmlRpcValue::TypeString:
      return "a string";
    case XmlRpc::XmlRpcValue::TypeArray:
      return "a list";
    case XmlRpc::XmlRpcValue::TypeStruct:
      return "a namespace (dictionary)";
    default:
      return "an unsupported type";
  }
}

}  // namespace

bool Range::contains(double v) const {
  if (!std::isfinite(v)) return false;
  if (has_lo && (lo_open ? !(v > lo) : !(v >= lo))) return false;
  if (has_hi && (hi_open ? !(v < hi) : !(v <= hi))) return false;
  return true;
}

std::string Range::describe() const {
  if (has_lo && has_hi)
    return std::string(lo_open ? "(" : "[") + number(lo) + ", " + number(hi) +
           (hi_open ? ")" : "]");
  if (has_lo) return std::string(lo_open ? "> " : ">= ") + number(lo);
  if (has_hi) return std::string(hi_open ? "< " : "<= ") + number(hi);
  return "finite";
}

XmlRpc::XmlRpcValue privateParams(const ros::NodeHandle& pnh) {
  XmlRpc::XmlRpcValue v;
  // Nothing set under the namespace: get() fails, and an invalid value means "none".
  if (!ros::param::get(pnh.getNamespace(), v)) return XmlRpc::XmlRpcValue();
  return v;
}

ParamReader::ParamReader(std::string node, const XmlRpc::XmlRpcValue& params)
    : node_(std::move(node)), params_(params) {}

const XmlRpc::XmlRpcValue* ParamReader::find(const std::string& key) {
  known_.insert(key);
  if (params_.getType() != XmlRpc::XmlRpcValue::TypeStruct || !params_.hasMember(key))
    return nullptr;
  return &params_[key];
}

void ParamReader::read(const std::string& key, double& value, const Range& range,
                       const char* unit) {
  const XmlRpc::XmlRpcValue* v = find(key);
  if (!v) return;
  double d = 0.0;
  if (v->getType() == XmlRpc::XmlRpcValue::TypeDouble)
    d = static_cast<const double&>(*v);
  else if (v->getType() == XmlRpc::XmlRpcValue::TypeInt)
    d = static_cast<const int&>(*v);
  else {
    problems_.push_back("parameter ~" + key + ": expected a number [" + unit + "], got " +
                        typeName(v->getType()));
    return;
  }
  if (!range.contains(d)) {
    problems_.push_back("parameter ~" + key + ": " + number(d) + " " + unit + " is outside " +
                        range.describe());
    return;
  }
  value = d;
}

void ParamReader::read(const std::string& key, int& value, const Range& range) {
  const XmlRpc::XmlRpcValue* v = find(key);
  if (!v) return;
  if (v->getType() != XmlRpc::XmlRpcValue::TypeInt) {
    problems_.push_back("parameter ~" + key + ": expected an int, got " + typeName(v->getType()));
    return;
  }
  const int i = static_cast<const int&>(*v);
  if (!range.contains(i)) {
    problems_.push_back("parameter ~" + key + ": " + std::to_string(i) + " is outside " +
                        range.describe());
    return;
  }
  value = i;
}

void ParamReader::read(const std::string& key, bool& value) {
  const XmlRpc::XmlRpcValue* v = find(key);
  if (!v) return;
  if (v->getType() != XmlRpc::XmlRpcValue::TypeBoolean) {
    problems_.push_back("parameter ~" + key + ": expected true or false, got " +
                        typeName(v->getType()));
    return;
  }
  value = static_cast<const bool&>(*v);
}

void ParamReader::read(const std::string& key, std::string& value) {
  const XmlRpc::XmlRpcValue* v = find(key);
  if (!v) return;
  if (v->getType() != XmlRpc::XmlRpcValue::TypeString) {
    problems_.push_back("parameter ~" + key + ": expected a string, got " + typeName(v->getType()) +
                        " (quote it in YAML, or type=\"str\" in a launch file)");
    return;
  }
  value = static_cast<const std::string&>(*v);
}

void ParamReader::read(const std::string& key, std::string& value,
                       const std::vector<std::string>& choices) {
  if (!find(key)) return;  // absent: the caller's default
  std::string candidate;
  const std::size_t before = problems_.size();
  read(key, candidate);
  if (problems_.size() != before) return;  // not a string: read() said so
  for (const auto& c : choices) {
    if (candidate == c) {
      value = candidate;
      return;
    }
  }
  std::string list;
  for (const auto& c : choices) list += (list.empty() ? "" : ", ") + c;
  problems_.push_back("parameter ~" + key + ": '" + candidate + "' is not one of " + list);
}

std::vector<std::string> ParamReader::problems() const {
  std::vector<std::string> all = problems_;
  if (params_.getType() != XmlRpc::XmlRpcValue::TypeStruct) return all;
  std::string known;
  for (const auto& k : known_) known += (known.empty() ? "" : ", ") + k;
  for (auto it = params_.begin(); it != params_.end(); ++it)
    if (!known_.count(it->first))
      all.push_back("unknown parameter ~" + it->first + " (known: " + known + ")");
  return all;
}

std::string ParamReader::error() const {
  const std::vector<std::string> all = problems();
  if (all.empty()) return "";
  std::string line = node_ + ": " + all.front();
  if (all.size() > 1) line += " (and " + std::to_string(all.size() - 1) + " more problems)";
  return line;
}

}  // namespace npe
