#include "uwb_novelty_ekf/geometry/base_frame.h"
#include "uwb_novelty_ekf/errors.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

using namespace uwb_novelty_ekf;

namespace
{
// A robot driving a circle (radius 2 m, 0.5 m/s) in the world; its odom frame is rotated
// by kOdomYaw and shifted against the world, and the tag sits kArm ahead of the base.
constexpr double kOdomYaw = 0.7;
const Eigen::Vector2d kOdomOrigin(2.0, -1.0);  // the odom frame's origin in the world
const Eigen::Vector2d kArm(0.3, 0.0);
constexpr double kRadius = 2.0, kSpeed = 0.5;

struct Truth
{
  Eigen::Vector2d base, base_velocity, tag, tag_velocity;
  double yaw, yaw_rate;
  Pose2D odom_base;
};

Truth truthAt(double t)
{
  Truth s;
  const double w = kSpeed / kRadius, a = w * t;
  s.base = Eigen::Vector2d(5.0 + kRadius * std::sin(a), 3.0 - kRadius * std::cos(a));
  s.base_velocity = kSpeed * Eigen::Vector2d(std::cos(a), std::sin(a));
  s.yaw = a;
  s.yaw_rate = w;
  const Eigen::Vector2d arm = rotate(s.yaw, kArm);
  s.tag = s.base + arm;
  s.tag_velocity = s.base_velocity + w * Eigen::Vector2d(-arm.y(), arm.x());
  const Eigen::Vector2d in_odom = rotate(-kOdomYaw, s.base - kOdomOrigin);
  s.odom_base = {in_odom.x(), in_odom.y(), wrapAngle(s.yaw - kOdomYaw)};
  return s;
}

Eigen::Vector4d tagState(const Truth& s)
{
  Eigen::Vector4d x;
  x << s.tag, s.tag_velocity;
  return x;
}

Eigen::Matrix4d tagCovariance(double position_variance = 1e-4)
{
  Eigen::Matrix4d p = Eigen::Matrix4d::Identity() * 1e-3;
  p(0, 0) = p(1, 1) = position_variance;
  return p;
}

/// Feeds exact estimates and odometry of the first `seconds` of the circle at 10 Hz.
void driveExactly(BaseFrameEstimator& e, double seconds)
{
  for (int i = 0; i <= static_cast<int>(std::lround(10.0 * seconds)); ++i)
  {
    const Truth s = truthAt(0.1 * i);
    e.update(0.1 * i, tagState(s), tagCovariance(), s.odom_base, 0.1 * i);
  }
}

BaseFrameParams armParams()
{
  BaseFrameParams p;
  p.tag_offset = kArm;
  return p;
}
}  // namespace

TEST(BaseFrame, WithoutOdometryTheBaseIsTheTagAndTheHeadingUnknown)
{
  BaseFrameEstimator e(armParams());
  const Truth s = truthAt(3.0);
  const BaseEstimate& out = e.update(3.0, tagState(s), tagCovariance(), std::nullopt, 0.0);
  EXPECT_FALSE(out.heading_known);
  EXPECT_FALSE(out.has_odom);
  EXPECT_FALSE(out.lever_arm_applied);
  EXPECT_LT((out.position - s.tag).norm(), 1e-12);
  EXPECT_LT((out.velocity - s.tag_velocity).norm(), 1e-12);
}

TEST(BaseFrame, TurningRobotGetsHeadingLeverArmAndWorldToOdom)
{
  BaseFrameEstimator e(armParams());
  bool known_before_spread = false;
  for (int i = 0; i <= 400; ++i)  // 40 s at 10 Hz: 20 m of path, 1.6 turns
  {
    const double t = 0.1 * i;
    const Truth s = truthAt(t);
    const BaseEstimate& out = e.update(t, tagState(s), tagCovariance(), s.odom_base, t);
    if (t < 1.0)
      known_before_spread = known_before_spread || out.heading_known;
  }
  EXPECT_FALSE(known_before_spread) << "a heading from less than 1 m of path";
  const double t = 40.0;
  const Truth s = truthAt(t);
  const BaseEstimate& out = e.update(t, tagState(s), tagCovariance(), s.odom_base, t);
  ASSERT_TRUE(out.heading_known);
  EXPECT_TRUE(out.lever_arm_applied);
  EXPECT_NEAR(wrapAngle(out.yaw - s.yaw), 0.0, 1e-6);
  EXPECT_NEAR(out.yaw_rate, s.yaw_rate, 1e-6);
  EXPECT_LT((out.position - s.base).norm(), 1e-6) << "the lever arm (0.3 m) must be taken off";
  EXPECT_LT((out.velocity - s.base_velocity).norm(), 1e-3);
  EXPECT_GT(out.covariance(0, 0), 1e-4 - 1e-12) << "the heading's variance adds to the base's";
  // world -> odom -> base puts the base at the estimate, with the true heading.
  EXPECT_NEAR(wrapAngle(out.world_to_odom.yaw - kOdomYaw), 0.0, 1e-6);
  const Eigen::Vector2d chained = Eigen::Vector2d(out.world_to_odom.x, out.world_to_odom.y) +
                                  rotate(out.world_to_odom.yaw, Eigen::Vector2d(s.odom_base.x, s.odom_base.y));
  EXPECT_LT((chained - out.position).norm(), 1e-9);
  EXPECT_LT((Eigen::Vector2d(out.world_to_odom.x, out.world_to_odom.y) - kOdomOrigin).norm(), 1e-6);
}

TEST(BaseFrame, StandingStillNeverFixesTheHeading)
{
  BaseFrameEstimator e(armParams());
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.02);
  const Truth s = truthAt(0.0);
  for (int i = 0; i < 600; ++i)
  {
    Eigen::Vector4d x = tagState(s);
    x.head<2>() += Eigen::Vector2d(noise(rng), noise(rng));
    const BaseEstimate& out = e.update(0.1 * i, x, tagCovariance(4e-4), s.odom_base, 0.1 * i);
    ASSERT_FALSE(out.heading_known) << "at " << 0.1 * i << " s";
    EXPECT_FALSE(out.lever_arm_applied);
    EXPECT_LT((out.position - x.head<2>()).norm(), 1e-12);
  }
}

TEST(BaseFrame, NoisyEstimatesGiveAnHonestHeadingVariance)
{
  // 3 cm noise on the filter's estimate: the fitted heading's error within 3 sigma of
  // its reported standard deviation, in every one of 20 runs.
  for (unsigned seed = 1; seed <= 20; ++seed)
  {
    BaseFrameEstimator e(armParams());
    std::mt19937 rng(seed);
    std::normal_distribution<double> noise(0.0, 0.03);
    BaseEstimate last;
    for (int i = 0; i <= 600; ++i)
    {
      const double t = 0.1 * i;
      const Truth s = truthAt(t);
      Eigen::Vector4d x = tagState(s);
      x.head<2>() += Eigen::Vector2d(noise(rng), noise(rng));
      last = e.update(t, x, tagCovariance(9e-4), s.odom_base, t);
    }
    const Truth s = truthAt(60.0);
    ASSERT_TRUE(last.heading_known) << "seed " << seed;
    EXPECT_LT(std::abs(wrapAngle(last.yaw - s.yaw)), 3.0 * std::sqrt(last.yaw_variance)) << "seed " << seed;
    EXPECT_LT(std::sqrt(last.yaw_variance), 0.05);
  }
}

TEST(BaseFrame, OlderOdometryIsPairedWithTheEstimateMovedBack)
{
  BaseFrameEstimator exact(armParams()), late(armParams());
  for (int i = 0; i <= 400; ++i)
  {
    const double t = 0.1 * i;
    const Truth s = truthAt(t), before = truthAt(t - 0.05);
    const BaseEstimate& a = exact.update(t, tagState(s), tagCovariance(), s.odom_base, t);
    // The same instant, but odometry only known up to 50 ms before the ranges.
    const BaseEstimate& b = late.update(t, tagState(s), tagCovariance(), before.odom_base, t - 0.05);
    if (i == 400)
    {
      ASSERT_TRUE(a.heading_known && b.heading_known);
      EXPECT_LT((b.position - a.position).norm(), 0.005);
      EXPECT_NEAR(wrapAngle(b.world_to_odom.yaw - a.world_to_odom.yaw), 0.0, 0.005);
      EXPECT_LT(std::hypot(b.world_to_odom.x - a.world_to_odom.x, b.world_to_odom.y - a.world_to_odom.y), 0.005);
    }
  }
}

TEST(BaseFrame, OdometryGoingBackInTimeForgetsTheFit)
{
  BaseFrameEstimator e(armParams());
  driveExactly(e, 40.0);
  const Truth s = truthAt(1.0);
  EXPECT_FALSE(e.update(1.0, tagState(s), tagCovariance(), s.odom_base, 1.0).heading_known);
}

TEST(BaseFrame, InvalidParametersAreRefused)
{
  BaseFrameParams p;
  p.tag_offset = Eigen::Vector2d(std::nan(""), 0.0);
  EXPECT_THROW(BaseFrameEstimator{p}, ConfigError);
  p = BaseFrameParams{};
  p.alignment_min_spread = 0.0;
  EXPECT_THROW(BaseFrameEstimator{p}, ConfigError);
}

TEST(BaseFrame, AMissedOdometryCoastsOnTheLastHeadingForASecond)
{
  BaseFrameEstimator e(armParams());
  driveExactly(e, 40.0);
  // 0.3 s without odometry: the heading is extrapolated with odometry's turn rate.
  const Truth s = truthAt(40.3);
  const BaseEstimate& coasting = e.update(40.3, tagState(s), tagCovariance(), std::nullopt, 0.0);
  ASSERT_TRUE(coasting.heading_known);
  EXPECT_FALSE(coasting.has_odom);
  EXPECT_NEAR(wrapAngle(coasting.yaw - s.yaw), 0.0, 1e-6);
  EXPECT_LT((coasting.position - s.base).norm(), 1e-6);
  EXPECT_GT(coasting.yaw_variance, 0.01) << "the extrapolated heading is less certain";
  // 2 s without: unknown, the estimate is the tag's.
  const Truth later = truthAt(42.0);
  const BaseEstimate& lost = e.update(42.0, tagState(later), tagCovariance(), std::nullopt, 0.0);
  EXPECT_FALSE(lost.heading_known);
  EXPECT_LT((lost.position - later.tag).norm(), 1e-12);
}

TEST(BaseFrame, NonFiniteOdometryIsIgnored)
{
  BaseFrameEstimator e(armParams());
  driveExactly(e, 40.0);
  const Truth s = truthAt(40.1);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const BaseEstimate& out = e.update(40.1, tagState(s), tagCovariance(), Pose2D{nan, 0.0, 0.0}, 40.1);
  EXPECT_FALSE(out.has_odom);
  EXPECT_TRUE(out.position.allFinite());
  EXPECT_TRUE(out.heading_known) << "the last good heading is coasted on";
  EXPECT_LT((out.position - s.base).norm(), 1e-3);
  const BaseEstimate& bad_stamp = e.update(40.2, tagState(truthAt(40.2)), tagCovariance(), truthAt(40.2).odom_base, nan);
  EXPECT_FALSE(bad_stamp.has_odom);
  EXPECT_TRUE(bad_stamp.position.allFinite());
  OdometryTrack track;
  track.add(1.0, {0.0, 0.0, 0.0});
  track.add(2.0, {nan, 0.0, 0.0});
  track.add(3.0, {2.0, 0.0, 0.0});
  ASSERT_TRUE(track.at(2.0, 5.0).has_value());
  EXPECT_DOUBLE_EQ(track.at(2.0, 5.0)->first.x, 1.0);  // interpolated over the good poses
  EXPECT_EQ(track.size(), 2u);
}

TEST(OdometryTrack, AGapLongerThanMaxAgeIsMissingOdometryAsItWasLive)
{
  OdometryTrack track;
  for (int i = 0; i <= 10; ++i)
    track.add(0.02 * i, {0.1 * i, 0.0, 0.0});
  track.add(5.0, {10.0, 0.0, 0.0});  // odometry resumes after a 4.8 s gap
  const auto inside = track.at(0.05, 0.2);
  ASSERT_TRUE(inside.has_value());
  EXPECT_NEAR(inside->first.x, 0.25, 1e-12);
  EXPECT_DOUBLE_EQ(inside->second, 0.05);
  // Just after the gap began: the last pose before it, with its stamp (no interpolation
  // over the gap, which a live driver could not have done).
  const auto early = track.at(0.3, 0.2);
  ASSERT_TRUE(early.has_value());
  EXPECT_DOUBLE_EQ(early->first.x, 1.0);
  EXPECT_DOUBLE_EQ(early->second, 0.2);
  EXPECT_FALSE(track.at(2.0, 0.2).has_value());
  ASSERT_TRUE(track.at(5.1, 0.2).has_value());
  // A live driver's memory: the pose before the stamp stays, so interpolation at it does too.
  track.dropBefore(0.05);
  EXPECT_EQ(track.size(), 10u);
  EXPECT_NEAR(track.at(0.05, 0.2)->first.x, 0.25, 1e-12);
  track.clear();
  EXPECT_TRUE(track.empty());
}

TEST(BaseFrame, TheRunningFitStaysExactOverALongRun)
{
  // 1000 s on the circle: 500 m of path, some 5000 samples added and 4700 removed from a
  // 30 m window (the running sums are rebuilt every 1000 changes). Exact data: the fitted
  // rotation is the odom frame's to rounding, its variance the floor's.
  BaseFrameEstimator e(armParams());
  driveExactly(e, 1000.0);
  const auto heading = e.odomHeading();
  ASSERT_TRUE(heading.has_value());
  EXPECT_NEAR(wrapAngle(heading->first - kOdomYaw), 0.0, 1e-9);
  // The 1e-4 m^2 floor x10 (correlated samples) over the window's spread: ~300 samples
  // about 2 m from their centroid, 1e-3 / 1200.
  EXPECT_GT(heading->second, 0.5e-6);
  EXPECT_LT(heading->second, 1.5e-6);
}
