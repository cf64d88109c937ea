// Internal: reading the configuration and the model's sidecar with yaml-cpp (what ROS
// packages, robot_localization included, use), with errors that name the file and key.
#pragma once

#include "uwb_novelty_ekf/errors.h"

#include <yaml-cpp/yaml.h>

#include <string>
#include <vector>

namespace uwb_novelty_ekf::detail
{
/// Parses YAML text; throws ConfigError "ORIGIN: not valid YAML (line L, column C: ...)".
YAML::Node parseYaml(const std::string& text, const std::string& origin);

/// Reads a whole file; throws ConfigError naming the file if it cannot be read.
std::string readTextFile(const std::string& path);

/// A scalar as T (double, int, bool, std::string); throws ConfigError "WHAT: expected
/// EXPECTED" for anything else (a sequence, a mapping, "abc" for a number, ...).
template <typename T>
T readScalar(const YAML::Node& node, const std::string& what, const char* expected)
{
  if (node.IsScalar())
  {
    try
    {
      return node.as<T>();
    }
    catch (const YAML::Exception&)
    {
    }
  }
  throw ConfigError(what + ": expected " + expected);
}

/// A number or a sequence of numbers as a vector; throws ConfigError naming `what`.
std::vector<double> readNumbers(const YAML::Node& node, const std::string& what);

/// A sequence of scalars (ids such as A0 or 101) as strings; throws ConfigError naming `what`.
std::vector<std::string> readStrings(const YAML::Node& node, const std::string& what);
}  // namespace uwb_novelty_ekf::detail
