/// @file yaml_util.h
/// Strict YAML reading helpers shared by every loader (settings, scenarios): unknown keys
/// are refused and every value error names its full key path ("npe.weights.q").
#pragma once

#include <yaml-cpp/yaml.h>

#include <Eigen/Core>

#include <initializer_list>
#include <stdexcept>
#include <string>
#include <vector>

namespace npe {

/// Error thrown by the loaders; what() is one line naming the file and key.
class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

namespace yaml {

/// Throws ConfigError if `node` (a map at `path`) has a key not in `allowed`.
void requireKnownKeys(const YAML::Node& node, const std::string& path,
                      std::initializer_list<const char*> allowed);
/// Throws ConfigError unless `node` is a map.
void requireMap(const YAML::Node& node, const std::string& path);

/// Reads a finite double; if the key is absent and `required` is false, keeps `value`.
void readDouble(const YAML::Node& parent, const std::string& path, const char* key, double& value,
                bool required = false);
void readInt(const YAML::Node& parent, const std::string& path, const char* key, int& value,
             bool required = false);
void readBool(const YAML::Node& parent, const std::string& path, const char* key, bool& value,
              bool required = false);
void readString(const YAML::Node& parent, const std::string& path, const char* key,
                std::string& value, bool required = false);
/// Reads a list of finite doubles of exactly `size` entries (size < 0: any length >= 1).
void readVector(const YAML::Node& parent, const std::string& path, const char* key,
                Eigen::VectorXd& value, int size, bool required = false);
void readVector3(const YAML::Node& parent, const std::string& path, const char* key,
                 Eigen::Vector3d& value, bool required = false);

/// Range checks that throw ConfigError "<path>: must be ... (got ...)".
void checkPositive(const std::string& path, double value);
void checkNonNegative(const std::string& path, double value);
void checkRange(const std::string& path, double value, double lo, double hi);

/// `text` with newlines and other control characters escaped (\n, \xNN), so that a
/// ConfigError quoting a file's keys or yaml-cpp's messages stays one line.
std::string oneLine(const std::string& text);

/// Loads a file; throws ConfigError "<file>: <parser message>" on syntax errors and
/// "<file>: <reason>" on a file readRegularFile() refuses (not regular, over 16 MiB).
YAML::Node loadFile(const std::string& file);

}  // namespace yaml
}  // namespace npe
