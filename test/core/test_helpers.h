// Shared fixtures of the core tests: the test configuration and a synthetic trajectory.
#pragma once

#include "uwb_novelty_ekf/configuration/config_file.h"

#include <cmath>
#include <random>
#include <string>
#include <vector>

namespace uwb_novelty_ekf::test
{
inline std::string dataPath(const std::string& name) { return std::string(UWB_TEST_DATA_DIR) + "/" + name; }

inline Config testConfig() { return loadConfigFile(dataPath("test_config.yaml")); }

/// Figure-8 inside the test anchors: x in [1, 5], y in [0.5, 2.5], peak speed ~0.7 m/s.
inline Eigen::Vector2d figureEight(double t)
{
  return {3.0 + 2.0 * std::sin(0.25 * t), 1.5 + 1.0 * std::sin(0.5 * t)};
}

/// One epoch of ranges from every anchor with Gaussian noise (sigma in m) and a constant bias.
inline std::vector<RangeInput> rangesAt(const Config& cfg, const Eigen::Vector2d& p, std::mt19937& rng,
                                        double sigma, double bias = 0.0)
{
  std::normal_distribution<double> noise(0.0, sigma);
  std::vector<RangeInput> out;
  for (const Anchor& a : cfg.anchors)
  {
    const Eigen::Vector3d tag(p.x(), p.y(), cfg.params.ekf.tag_height);
    out.push_back({a.id, (tag - a.position).norm() + bias + noise(rng)});
  }
  return out;
}
}  // namespace uwb_novelty_ekf::test
