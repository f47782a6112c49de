#include "npe_control/core/yaml_util.h"

#include "npe_control/core/file_util.h"

#include <cmath>
#include <sstream>

namespace npe {
namespace yaml {
namespace {

std::string join(const std::string& path, const char* key) {
  return path.empty() ? std::string(key) : path + "." + key;
}

double toFiniteDouble(const YAML::Node& node, const std::string& path) {
  if (!node.IsScalar()) throw ConfigError(path + ": expected a number");
  double value = 0.0;
  try {
    value = node.as<double>();
  } catch (const YAML::Exception&) {
    throw ConfigError(path + ": expected a number, got '" + node.Scalar() + "'");
  }
  if (!std::isfinite(value))
    throw ConfigError(path + ": must be finite (got " + node.Scalar() + ")");
  return value;
}

}  // namespace

// ConfigError promises one line, but yaml-cpp's messages quote the offending character (a
// raw newline, NUL, ...) and our messages quote keys and scalars from the file, which may
// hold any control character. Every loader's outermost catch passes its message through this.
std::string oneLine(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (const char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    if (c == '\n') {
      out += "\\n";
    } else if (c < 0x20 || c == 0x7f) {
      static const char kHex[] = "0123456789abcdef";
      out += "\\x";
      out += kHex[c >> 4];
      out += kHex[c & 0xf];
    } else {
      out += ch;
    }
  }
  return out;
}

void requireMap(const YAML::Node& node, const std::string& path) {
  if (!node.IsMap()) throw ConfigError((path.empty() ? "document" : path) + ": expected a map");
}

void requireKnownKeys(const YAML::Node& node, const std::string& path,
                      std::initializer_list<const char*> allowed) {
  requireMap(node, path);
  for (const auto& kv : node) {
    // A list or map used as a key ("? [a]: 1") would make as<>() throw YAML::BadConversion
    // instead of a ConfigError.
    if (!kv.first.IsScalar())
      throw ConfigError((path.empty() ? "document" : path) + ": keys must be plain names");
    const std::string key = kv.first.as<std::string>();
    bool known = false;
    for (const char* a : allowed) known = known || key == a;
    if (!known) {
      std::ostringstream msg;
      msg << join(path, key.c_str()) << ": unknown key (allowed:";
      for (const char* a : allowed) msg << ' ' << a;
      msg << ')';
      throw ConfigError(msg.str());
    }
  }
}

void readDouble(const YAML::Node& parent, const std::string& path, const char* key, double& value,
                bool required) {
  const YAML::Node node = parent[key];
  if (!node) {
    if (required) throw ConfigError(join(path, key) + ": missing");
    return;
  }
  value = toFiniteDouble(node, join(path, key));
}

void readInt(const YAML::Node& parent, const std::string& path, const char* key, int& value,
             bool required) {
  const YAML::Node node = parent[key];
  if (!node) {
    if (required) throw ConfigError(join(path, key) + ": missing");
    return;
  }
  const double d = toFiniteDouble(node, join(path, key));
  if (d != std::floor(d) || std::fabs(d) > 1e9)
    throw ConfigError(join(path, key) + ": expected an integer, got '" + node.Scalar() + "'");
  value = static_cast<int>(d);
}

void readBool(const YAML::Node& parent, const std::string& path, const char* key, bool& value,
              bool required) {
  const YAML::Node node = parent[key];
  if (!node) {
    if (required) throw ConfigError(join(path, key) + ": missing");
    return;
  }
  try {
    value = node.as<bool>();
  } catch (const YAML::Exception&) {
    throw ConfigError(join(path, key) + ": expected true or false");
  }
}

void readString(const YAML::Node& parent, const std::string& path, const char* key,
                std::string& value, bool required) {
  const YAML::Node node = parent[key];
  if (!node) {
    if (required) throw ConfigError(join(path, key) + ": missing");
    return;
  }
  if (!node.IsScalar()) throw ConfigError(join(path, key) + ": expected a string");
  value = node.Scalar();
}

void readVector(const YAML::Node& parent, const std::string& path, const char* key,
                Eigen::VectorXd& value, int size, bool required) {
  const YAML::Node node = parent[key];
  const std::string p = join(path, key);
  if (!node) {
    if (required) throw ConfigError(p + ": missing");
    return;
  }
  if (!node.IsSequence()) throw ConfigError(p + ": expected a list of numbers");
  const int n = static_cast<int>(node.size());
  if (size >= 0 && n != size)
    throw ConfigError(p + ": expected " + std::to_string(size) + " numbers, got " +
                      std::to_string(n));
  if (n == 0) throw ConfigError(p + ": empty list");
  value.resize(n);
  for (int i = 0; i < n; ++i) value[i] = toFiniteDouble(node[i], p + "[" + std::to_string(i) + "]");
}

void readVector3(const YAML::Node& parent, const std::string& path, const char* key,
                 Eigen::Vector3d& value, bool required) {
  Eigen::VectorXd v = value;
  readVector(parent, path, key, v, 3, required);
  value = v;
}

void checkPositive(const std::string& path, double value) {
  if (!(value > 0.0)) throw ConfigError(path + ": must be > 0 (got " + std::to_string(value) + ")");
}

void checkNonNegative(const std::string& path, double value) {
  if (!(value >= 0.0))
    throw ConfigError(path + ": must be >= 0 (got " + std::to_string(value) + ")");
}

void checkRange(const std::string& path, double value, double lo, double hi) {
  if (!(value >= lo && value <= hi))
    throw ConfigError(path + ": must be in [" + std::to_string(lo) + ", " + std::to_string(hi) +
                      "] (got " + std::to_string(value) + ")");
}

YAML::Node loadFile(const std::string& file) {
  // Not YAML::LoadFile(), which opens any path with std::ifstream: /dev/zero would fill
  // memory and a FIFO would block (see file_util.h).
  std::string text, why;
  if (!readRegularFile(file, kMaxTextFileBytes, &text, &why))
    throw ConfigError(oneLine(file + ": " + why));
  try {
    return YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(oneLine(file + ": " + e.what()));
  }
}

}  // namespace yaml
}  // namespace npe
