// Odometry error states (OdometryNoise::scale_sigma, turn_scale_sigma, drift_sigma): the
// odometry's distance scale, turn scale and heading drift as states of the odometry filter,
// observed through the ranges.
#include "uwb_novelty_ekf/filters/odometry_ekf.h"
#include "uwb_novelty_ekf/pipeline/motion_models.h"

#include "test_helpers.h"

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include <cmath>
#include <random>

using namespace uwb_novelty_ekf;

namespace
{
using ErrorFilter = OdometryEkfT<0, true>;
using Vector6 = ErrorFilter::StateVector;
using Matrix6 = ErrorFilter::StateMatrix;

struct ExposedFilter : ErrorFilter
{
  using ErrorFilter::OdometryEkfT;
  using ErrorFilter::move;
  using ErrorFilter::moveJacobian;
};

OdometryNoise noise(double scale, double turn, double drift)
{
  OdometryNoise n;
  n.along = n.across = 1e-4;
  n.heading_per_turn = 1e-4;
  n.heading_per_metre = 1e-5;
  n.scale_sigma = scale;
  n.turn_scale_sigma = turn;
  n.drift_sigma = drift;
  return n;
}

/// A base driving the test figure-8 (10 Hz epochs) whose odometry reports
/// (1 + k_d) x its travel and (1 + k_t) x its turn + b dt; six anchors range the tag
/// (0.2 m ahead of the base) with 2 cm noise.
struct CircleRun
{
  double k_d, k_t, b;
  std::mt19937 rng{5};
  std::normal_distribution<double> noise{0.0, 0.02};
  /// The test figure-8, facing along its path: turns of both signs and rates, so that the
  /// turn scale and the drift are not confounded (on a circle only k_t w + b is observable).
  static Eigen::Vector3d pose(double t)
  {
    const Eigen::Vector2d p = test::figureEight(t);
    const double vx = 0.5 * std::cos(0.25 * t), vy = 0.5 * std::cos(0.5 * t);
    return {p.x(), p.y(), std::atan2(vy, vx)};
  }
  int ranges_every = 1;  // epochs: the odometry carries the estimate in between
  double frozen_from = -1.0, frozen_to = -1.0;  // s: the odometry reports no motion (a frozen stream)
  /// The position RMSE over the run's second half.
  template <class Ekf>
  double run(Ekf& ekf, double duration)
  {
    const double dt = 0.1;
    ekf.reset(pose(0), Eigen::Matrix3d::Identity() * 1e-4);
    double se = 0.0;
    int n = 0, k = 0;
    for (double t = dt; t <= duration + 1e-9; t += dt)
    {
      const Eigen::Vector3d p0 = pose(t - dt), p1 = pose(t);
      const OdometryIncrement truth = odometryIncrement(p0.x(), p0.y(), p0.z(), p1.x(), p1.y(), p1.z());
      const bool frozen = t >= frozen_from && t < frozen_to;
      ekf.beginEpoch(frozen ? OdometryIncrement{}
                            : OdometryIncrement{(1 + k_d) * truth.dx, (1 + k_d) * truth.dy, (1 + k_t) * truth.dyaw + b * dt},
                     dt);
      const Eigen::Vector2d tag = ekf.tagPosition(p1);
      if (++k % ranges_every == 0)
        for (const Eigen::Vector3d& a : test::kFilterTestAnchors)
          ekf.update(a, test::trueRange(tag, a) + noise(rng), 0.02 * 0.02);
      else
        ekf.predictOnly();
      if (t > duration / 2)
      {
        se += (ekf.state() - p1).template head<2>().squaredNorm();
        ++n;
      }
    }
    return std::sqrt(se / n);
  }
};
}  // namespace

TEST(OdometryErrorStates, MotionJacobianMatchesNumericalDerivatives)
{
  Vector6 x;
  x << 1.0, 2.0, 0.7, 0.03, -0.02, 0.002;
  const OdometryIncrement u{0.12, 0.01, 0.05};
  const double dt = 0.1;
  const Matrix6 F = ExposedFilter::moveJacobian(x, u, dt);
  for (int j = 0; j < 6; ++j)
  {
    Vector6 h = Vector6::Zero();
    h[j] = 1e-6;
    const Vector6 numeric = (ExposedFilter::move(x + h, u, dt) - ExposedFilter::move(x - h, u, dt)) / 2e-6;
    EXPECT_LT((numeric - F.col(j)).cwiseAbs().maxCoeff(), 1e-7) << "column " << j;
  }
  // The errors are removed from the increment: a 3 % long odometry moves the base 3 % less.
  const Vector6 moved = ExposedFilter::move(x, u, dt);
  EXPECT_NEAR(std::hypot(moved[0] - x[0], moved[1] - x[1]), std::hypot(u.dx, u.dy) / 1.03, 1e-12);
  EXPECT_NEAR(moved[2] - x[2], (u.dyaw - 0.002 * dt) / 0.98, 1e-12);
}

// The target: the distance scale within 0.5 % of the run's after 60 s of driving;
// the turn scale and the drift found too.
TEST(OdometryErrorStates, TheRangesFindTheOdometrysScaleTurnAndDrift)
{
  ErrorFilter ekf(test::filterTestParams(), noise(0.05, 0.05, 0.01), Eigen::Vector2d(0.2, 0.0));
  CircleRun run{0.03, -0.02, 0.002};
  run.run(ekf, 60.0);
  const OdometryErrorEstimate e = ekf.odometryErrors();
  ASSERT_TRUE(e.estimated);
  EXPECT_NEAR(e.distance_scale, 0.03, 0.005);
  EXPECT_NEAR(e.turn_scale, -0.02, 0.01);
  EXPECT_NEAR(e.heading_drift, 0.002, 0.001);
  EXPECT_LT(std::sqrt(e.distance_scale_variance), 0.005);
  // Honest: the errors inside 3 sd of what the filter says.
  EXPECT_LT(std::abs(e.distance_scale - 0.03), 3 * std::sqrt(e.distance_scale_variance));
  EXPECT_LT(std::abs(e.turn_scale + 0.02), 3 * std::sqrt(e.turn_scale_variance));
}

// A component not modelled stays 0 exactly, with no variance, whatever the ranges say; a
// re-initialisation of the pose keeps the odometry's errors (they are the robot's).
TEST(OdometryErrorStates, AComponentNotModelledIsZeroExactlyAndResetKeepsTheOthers)
{
  ErrorFilter ekf(test::filterTestParams(), noise(0.05, 0.0, 0.0), Eigen::Vector2d(0.2, 0.0));
  CircleRun run{0.03, -0.02, 0.002};
  run.run(ekf, 30.0);
  OdometryErrorEstimate e = ekf.odometryErrors();
  EXPECT_EQ(e.turn_scale, 0.0);
  EXPECT_EQ(e.turn_scale_variance, 0.0);
  EXPECT_EQ(e.heading_drift, 0.0);
  EXPECT_EQ(e.heading_drift_variance, 0.0);
  EXPECT_GT(e.distance_scale, 0.01);
  ekf.reset(Eigen::Vector3d(3.0, 1.0, 0.0), Eigen::Matrix3d::Identity() * 0.01);
  EXPECT_EQ(ekf.odometryErrors().distance_scale, e.distance_scale);
  EXPECT_EQ(ekf.odometryErrors().distance_scale_variance, e.distance_scale_variance);

  // Switched off: 0 exactly; on again: from its prior.
  ekf.setParams(test::filterTestParams(), noise(0.0, 0.0, 0.0));
  e = ekf.odometryErrors();
  EXPECT_FALSE(e.estimated);
  EXPECT_EQ(e.distance_scale, 0.0);
  EXPECT_EQ(e.distance_scale_variance, 0.0);
  ekf.setParams(test::filterTestParams(), noise(0.04, 0.0, 0.0));
  EXPECT_DOUBLE_EQ(ekf.odometryErrors().distance_scale_variance, 0.04 * 0.04);
}

// Better than the odometry filter without the states on the same run: the scale error is
// no longer a bias of every step.
TEST(OdometryErrorStates, ModellingThemMakesTheBaseMoreAccurate)
{
  ErrorFilter with(test::filterTestParams(), noise(0.05, 0.05, 0.01), Eigen::Vector2d(0.2, 0.0));
  OdometryEkf without(test::filterTestParams(), noise(0.0, 0.0, 0.0), Eigen::Vector2d(0.2, 0.0));
  // Ranges once a second, so that the odometry carries the estimate between them.
  CircleRun a{0.04, 0.03, 0.003}, b{0.04, 0.03, 0.003};
  a.ranges_every = b.ranges_every = 10;
  const double rmse_with = a.run(with, 120.0), rmse_without = b.run(without, 120.0);
  EXPECT_LT(rmse_with, 0.8 * rmse_without) << rmse_with << " vs " << rmse_without;
}

// A frozen odometry stream (no motion reported for 30 s while the robot drives) pushes the
// distance scale far negative; it stays where the ranges can bring it back, and they do.
TEST(OdometryErrorStates, AFrozenOdometryStreamDoesNotLeaveTheScaleStuck)
{
  OdometryNoise n = noise(0.3, 0.0, 0.0);
  n.scale_walk = 0.01;
  ErrorFilter ekf(test::filterTestParams(), n, Eigen::Vector2d(0.2, 0.0));
  CircleRun run{0.03, 0.0, 0.0};
  run.frozen_from = 20.0;
  run.frozen_to = 50.0;
  run.run(ekf, 180.0);
  EXPECT_NEAR(ekf.odometryErrors().distance_scale, 0.03, 0.02);
}

// MotionModels reports them once the odometry model has predicted with them, not without
// the keys, and a switch of the range error states keeps what they learnt.
TEST(OdometryErrorStates, MotionModelsReportThemOnceEngagedAndKeepThemThroughASwitch)
{
  PipelineParams pp;
  pp.motion_model = MotionModel::kOdometry;
  PipelineCounters counters;
  MotionModels motion(pp.ekf, Eigen::Vector2d::Zero());
  motion.setParams(pp.ekf, pp.odometry_noise);
  EXPECT_FALSE(motion.odometryErrors().estimated);
  pp.odometry_noise.scale_sigma = 0.02;
  motion.setParams(pp.ekf, pp.odometry_noise);
  EXPECT_FALSE(motion.odometryErrors().estimated);  // a prior, not an estimate: not engaged yet
  motion.reset(Eigen::Vector4d(3.0, 1.0, 0.5, 0.0), Eigen::Matrix4d::Identity() * 0.01);
  OdometryPose odom;
  odom.stamp = 0.0;
  motion.engage(0.0, 0.01, odom, 0.0, counters);
  odom.stamp = 0.1;
  odom.pose.x = 0.05;
  motion.beginEpoch(0.1, odom, pp, counters);
  for (const Eigen::Vector3d& a : test::kFilterTestAnchors)
    motion.update(0, a, test::trueRange(Eigen::Vector2d(3.04, 1.0), a), 1e-4, 0.0, {});
  const OdometryErrorEstimate e = motion.odometryErrors();
  EXPECT_TRUE(e.estimated);
  EXPECT_NE(e.distance_scale, 0.0);
  EXPECT_LT(e.distance_scale_variance, 0.02 * 0.02);
  EXPECT_EQ(e.turn_scale_variance, 0.0);
  // Range error states switched on and off: another variant takes over, with these.
  for (double sigma : {0.05, 0.0})
  {
    pp.ekf.range_error_sigma = sigma;
    motion.setParams(pp.ekf, pp.odometry_noise);
    EXPECT_DOUBLE_EQ(motion.odometryErrors().distance_scale, e.distance_scale) << sigma;
    EXPECT_DOUBLE_EQ(motion.odometryErrors().distance_scale_variance, e.distance_scale_variance) << sigma;
  }
}
