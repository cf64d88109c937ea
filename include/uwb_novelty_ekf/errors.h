// Exceptions thrown by the core library. Every message names the offending entry
// (parameter, anchor, file) and the reason, so that a driver can print it as is.
#pragma once

#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

namespace uwb_novelty_ekf
{
/// An invalid configuration value: a parameter out of range, a malformed anchor list,
/// an unknown key in a configuration file.
class ConfigError : public std::invalid_argument
{
public:
  using std::invalid_argument::invalid_argument;
};

/// A number as error messages show it (6 significant digits).
inline std::string numberForMessage(double v)
{
  char text[32];
  std::snprintf(text, sizeof text, "%.6g", v);
  return text;
}

/// Throws ConfigError unless v is finite and in the closed range [lo, hi].
inline void requireInRange(const std::string& name, double v, double lo, double hi)
{
  if (!std::isfinite(v) || !(v >= lo) || !(v <= hi))
    throw ConfigError(name + ": must be in [" + numberForMessage(lo) + ", " + numberForMessage(hi) + "], got " +
                      numberForMessage(v));
}

/// An autoencoder model that cannot be used: missing file, malformed sidecar, input size
/// or anchor ids that do not match the configured anchors.
class ModelError : public std::runtime_error
{
public:
  using std::runtime_error::runtime_error;
};
}  // namespace uwb_novelty_ekf
