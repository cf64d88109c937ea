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
/// The range filters' tests: six anchors around a 6 m x 4 m area, the tag at 0.3 m.
inline const std::vector<Eigen::Vector3d> kFilterTestAnchors = {{0, 0, 1.5}, {3, -1, 2.0}, {6, 0, 1.6},
                                                                {6, 3, 1.5}, {3, 4, 2.1},  {0, 3, 1.7}};
/// Their parameters: q = 0.5, the gate and the Huber weighting as given (0: off).
inline EkfParams filterTestParams(double gate = 0.0, double robust = 0.0)
{
  EkfParams p;
  p.tag_height = 0.3;
  p.accel_noise_density = 0.5;
  p.gate_threshold = gate;
  p.robust_threshold = robust;
  return p;
}
/// A correlated covariance of [x, y, vx, vy] to start the filters' batch comparisons from.
inline Eigen::Matrix4d filterTestCovariance()
{
  Eigen::Matrix4d P;
  P << 0.20, 0.03, 0.01, 0.00,  //
      0.03, 0.15, 0.00, 0.02,   //
      0.01, 0.00, 0.30, 0.05,   //
      0.00, 0.02, 0.05, 0.25;
  return P;
}
/// The range from the tag at p (height 0.3 m) to anchor a.
inline double trueRange(const Eigen::Vector2d& p, const Eigen::Vector3d& a)
{
  return (Eigen::Vector3d(p.x(), p.y(), 0.3) - a).norm();
}
}  // namespace uwb_novelty_ekf::test
