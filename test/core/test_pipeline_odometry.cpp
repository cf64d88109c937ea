// The pipeline with motion_model odometry: the constant-velocity filter until
// the ranges fix the heading, the odometry filter from then on, the constant-velocity
// prediction while odometry is missing, and back.
#include "uwb_novelty_ekf/pipeline/pipeline.h"

#include "test_helpers.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

using namespace uwb_novelty_ekf;

namespace
{
const Eigen::Vector2d kTagOffset(0.3, 0.1);  // m, the tag in the base frame
constexpr double kOdomRotation = 1.0;       // rad, the odom frame's heading in the world frame
const Eigen::Vector2d kOdomOrigin(-2.0, 5.0);

/// The base on the figure-8, facing along its motion.
Pose2D baseAt(double t)
{
  const Eigen::Vector2d p = test::figureEight(t), v = (test::figureEight(t + 1e-4) - test::figureEight(t - 1e-4));
  return {p.x(), p.y(), std::atan2(v.y(), v.x())};
}

/// Perfect odometry: the base in a rotated and shifted odom frame.
OdometryPose odomAt(double t)
{
  const Pose2D b = baseAt(t);
  const Eigen::Vector2d p = rotate(-kOdomRotation, Eigen::Vector2d(b.x, b.y) - kOdomOrigin);
  return {{p.x(), p.y(), wrapAngle(b.yaw - kOdomRotation)}, t};
}

struct OdometryRun
{
  explicit OdometryRun(MotionModel model, FilterMode mode = FilterMode::kStatic, bool robust = false)
    : cfg(test::testConfig())
  {
    cfg.params.mode = mode;
    // The test configuration has the paper's filter; `robust`: the shipped gate, Huber
    // weighting and recovery rule.
    for (const char* key : {"gate_threshold", "robust_threshold", "recovery_timeout"})
      if (robust)
        findScalarParameter(key)->field(cfg.params) = findScalarParameter(key)->defaultValue();
    cfg.params.motion_model = model;
      cfg.base.tag_offset = kTagOffset;
    pipeline.emplace(makePipeline(cfg));
  }
  /// The ranges of the tag at base + R(yaw) tag_offset, 2 cm noise.
  const PipelineOutput& step(double t, bool with_odometry = true)
  {
    const Pose2D b = baseAt(t);
    const Eigen::Vector2d tag = Eigen::Vector2d(b.x, b.y) + rotate(b.yaw, kTagOffset);
    return pipeline->process(t, test::rangesAt(cfg, tag, rng, 0.02),
                             with_odometry ? std::optional<OdometryPose>(odomAt(t)) : std::nullopt);
  }
  Config cfg;
  std::optional<NoveltyPipeline> pipeline;
  std::mt19937 rng{11};
};

double baseError(const PipelineOutput& out, double t)
{
  const Pose2D b = baseAt(t);
  return (out.base.position - Eigen::Vector2d(b.x, b.y)).norm();
}

double headingError(const PipelineOutput& out, double t)
{
  return std::abs(wrapAngle(out.base.yaw - baseAt(t).yaw));
}
}  // namespace

TEST(PipelineOdometry, EngagesOnceTheRangesFixTheHeadingAndThenTracksTheBaseAndItsHeading)
{
  OdometryRun run(MotionModel::kOdometry);
  double engaged_at = -1.0, sum_sq = 0.0, yaw_sq = 0.0;
  int n = 0, outside = 0;
  for (double t = 0.0; t < 40.0; t += 0.1)
  {
    const PipelineOutput& out = run.step(t);
    ASSERT_TRUE(out.state.allFinite() && out.covariance.allFinite());
    if (out.motion == MotionModel::kOdometry && engaged_at < 0.0)
      engaged_at = t;
    if (engaged_at >= 0.0 && t > engaged_at + 5.0)
    {
      ASSERT_EQ(out.motion, MotionModel::kOdometry) << t;
      ASSERT_TRUE(out.base.heading_known);
      EXPECT_TRUE(out.base.lever_arm_applied);
      sum_sq += std::pow(baseError(out, t), 2);
      const double e = headingError(out, t);
      yaw_sq += e * e;
      outside += e > 3.0 * std::sqrt(out.base.yaw_variance);
      ++n;
      // world -> odom: the odom frame's true rotation and origin.
      EXPECT_NEAR(wrapAngle(out.base.world_to_odom.yaw - kOdomRotation), 0.0, 0.05);
      EXPECT_LT((Eigen::Vector2d(out.base.world_to_odom.x, out.base.world_to_odom.y) - kOdomOrigin).norm(), 0.1);
    }
  }
  // The heading fit needs about alignment_min_spread of path (1 m) and a 0.3 rad fit.
  ASSERT_GE(engaged_at, 0.0);
  EXPECT_LT(engaged_at, 10.0);
  ASSERT_GT(n, 200);
  EXPECT_LT(std::sqrt(sum_sq / n), 0.02);     // m
  EXPECT_LT(std::sqrt(yaw_sq / n), 0.02);     // rad
  EXPECT_LT(outside, n / 100 + 1);            // the heading variance contains the error
  const PipelineCounters& c = run.pipeline->counters();
  EXPECT_EQ(c.odometry_engagements, 1u);
  EXPECT_EQ(c.odometry_fallbacks, 0u);
  EXPECT_EQ(c.odometry_missing, 0u);
  EXPECT_GT(c.odometry_epochs, 300u);
}

TEST(PipelineOdometry, BeatsTheConstantVelocityModelOnTheSameRanges)
{
  OdometryRun odometry(MotionModel::kOdometry), cv(MotionModel::kConstantVelocity);
  double odo_sq = 0.0, cv_sq = 0.0;
  int n = 0;
  for (double t = 0.0; t < 60.0; t += 0.1)
  {
    const PipelineOutput& o = odometry.step(t);
    const double eo = baseError(o, t);
    const PipelineOutput& c = cv.step(t);
    if (t > 20.0)
    {
      odo_sq += eo * eo;
      cv_sq += std::pow(baseError(c, t), 2);
      ++n;
    }
  }
  EXPECT_LT(std::sqrt(odo_sq / n), 0.7 * std::sqrt(cv_sq / n));
}

TEST(PipelineOdometry, FallsBackToConstantVelocityWithoutOdometryAndReEngagesWhenItReturns)
{
  OdometryRun run(MotionModel::kOdometry);
  double t = 0.0;
  for (; t < 30.0; t += 0.1)
    run.step(t);
  ASSERT_EQ(run.pipeline->counters().odometry_engagements, 1u);
  double worst_tag = 0.0, worst_base = 0.0;
  for (const double end = t + 5.0; t < end; t += 0.1)
  {
    const PipelineOutput& out = run.step(t, false);
    EXPECT_EQ(out.motion, MotionModel::kConstantVelocity);
    const Pose2D b = baseAt(t);
    worst_tag = std::max(worst_tag, (out.state.head<2>() - (Eigen::Vector2d(b.x, b.y) + rotate(b.yaw, kTagOffset))).norm());
    worst_base = std::max(worst_base, baseError(out, t));
  }
  EXPECT_EQ(run.pipeline->counters().odometry_fallbacks, 1u);
  EXPECT_GE(run.pipeline->counters().odometry_missing, 49u);
  // The ranges still track the tag. The heading coasts on the odometry's last turn rate
  // for a second (BaseFrameEstimator), then is unknown and the base is published at the
  // tag: off by the lever arm, no more.
  EXPECT_LT(worst_tag, 0.1);
  EXPECT_LT(worst_base, kTagOffset.norm() + 0.05);
  double back = -1.0;
  for (const double end = t + 10.0; t < end; t += 0.1)
  {
    const PipelineOutput& out = run.step(t);
    if (out.motion == MotionModel::kOdometry && back < 0.0)
      back = t;
    if (back >= 0.0)
    {
      EXPECT_LT(baseError(out, t), 0.05) << t;
      EXPECT_LT(headingError(out, t), 0.05) << t;
    }
  }
  // The odom frame did not move: the heading fit still holds, the next epoch re-engages.
  EXPECT_GE(back, 0.0);
  EXPECT_LT(back - (t - 10.0), 0.25);
  EXPECT_EQ(run.pipeline->counters().odometry_engagements, 2u);
}

TEST(PipelineOdometry, AnOdometryResetIsNotAJumpAndBadOdometryIsNone)
{
  OdometryRun run(MotionModel::kOdometry);
  double t = 0.0;
  for (; t < 30.0; t += 0.1)
    run.step(t);
  const Eigen::Vector2d before = run.pipeline->state().head<2>();
  // The robot's odometry restarts at the origin of a new odom frame (a 100 m jump).
  const Pose2D b = baseAt(t);
  const Eigen::Vector2d tag = Eigen::Vector2d(b.x, b.y) + rotate(b.yaw, kTagOffset);
  const PipelineOutput& out = run.pipeline->process(t, test::rangesAt(run.cfg, tag, run.rng, 0.02),
                                                    OdometryPose{{100.0, 0.0, 0.0}, t});
  EXPECT_EQ(out.motion, MotionModel::kConstantVelocity);
  EXPECT_LT((out.state.head<2>() - before).norm(), 0.2);
  EXPECT_EQ(run.pipeline->counters().odometry_fallbacks, 1u);
  // Non-finite odometry is none: counted, and nothing non-finite reaches the estimate.
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::uint64_t missing = run.pipeline->counters().odometry_missing;
  for (const OdometryPose bad : {OdometryPose{{nan, 0.0, 0.0}, t + 0.1}, OdometryPose{{0.0, 0.0, nan}, t + 0.2},
                                 OdometryPose{{0.0, 0.0, 0.0}, nan}})
  {
    const PipelineOutput& o = run.pipeline->process(bad.stamp == bad.stamp ? bad.stamp : t + 0.3,
                                                    test::rangesAt(run.cfg, tag, run.rng, 0.02), bad);
    EXPECT_TRUE(o.state.allFinite() && o.covariance.allFinite() && o.base.covariance.allFinite());
  }
  EXPECT_EQ(run.pipeline->counters().odometry_missing, missing + 3);
  EXPECT_EQ(run.pipeline->counters().internal_errors, 0u);
}

TEST(PipelineOdometry, TheConstantVelocityModelOnlyTakesTheHeadingFromOdometry)
{
  OdometryRun with(MotionModel::kConstantVelocity), without(MotionModel::kConstantVelocity);
  bool heading = false;
  for (double t = 0.0; t < 20.0; t += 0.1)
  {
    const PipelineOutput& a = with.step(t, true);
    const Eigen::Vector4d tag_with = a.state;
    heading = heading || a.base.heading_known;
    EXPECT_EQ(a.motion, MotionModel::kConstantVelocity);
    const PipelineOutput& b = without.step(t, false);
    ASSERT_EQ((tag_with - b.state).norm(), 0.0) << t;
    EXPECT_FALSE(b.base.heading_known);
  }
  EXPECT_TRUE(heading);
  EXPECT_EQ(with.pipeline->counters().odometry_epochs, 0u);
}

TEST(PipelineOdometry, ARecoveryReinitialisationKeepsTheHeading)
{
  // The robot is carried 2 m sideways (its wheels do not see it): the ranges disagree with
  // the estimate until the recovery rule re-initialises by trilateration. The odometry
  // model resumes at once with its heading (a new fit of the odom frame would take
  // metres of path), and tracks the moved robot.
  OdometryRun run(MotionModel::kOdometry, FilterMode::kStatic, true);
  double t = 0.0;
  for (; t < 30.0; t += 0.1)
    run.step(t);
  ASSERT_EQ(run.pipeline->counters().odometry_engagements, 1u);
  const Eigen::Vector2d carried(0.0, 2.0);
  bool recovered = false;
  double odometry_after_recovery = 0.0, epochs_after_recovery = 0.0, worst_late = 0.0, worst_heading = 0.0;
  double yaw_variance_at_recovery = 0.0;
  for (const double end = t + 10.0; t < end; t += 0.1)
  {
    const Pose2D b = baseAt(t);
    const Eigen::Vector2d base = Eigen::Vector2d(b.x, b.y) + carried;
    const Eigen::Vector2d tag = base + rotate(b.yaw, kTagOffset);
    const PipelineOutput& out =
        run.pipeline->process(t, test::rangesAt(run.cfg, tag, run.rng, 0.02), odomAt(t));
    if (out.reset_by_recovery && !recovered)
      yaw_variance_at_recovery = out.base.yaw_variance;
    recovered = recovered || out.reset_by_recovery;
    if (recovered)
    {
      epochs_after_recovery += 1.0;
      odometry_after_recovery += out.motion == MotionModel::kOdometry;
    }
    if (t > end - 3.0)
    {
      worst_late = std::max(worst_late, (out.base.position - base).norm());
      worst_heading = std::max(worst_heading, std::abs(wrapAngle(out.base.yaw - b.yaw)));
    }
  }
  ASSERT_TRUE(recovered);
  EXPECT_GE(run.pipeline->counters().recovery_resets, 1u);
  EXPECT_GT(odometry_after_recovery, epochs_after_recovery - 2.0);  // odometry-driven from the next epoch
  // The heading it kept, honestly uncertain: its own variance plus (0.3 rad)^2 (not the
  // fit's, which would restart from the carried path).
  EXPECT_GT(yaw_variance_at_recovery, 0.09);
  EXPECT_LT(yaw_variance_at_recovery, 0.5);
  EXPECT_LT(worst_late, 0.05);
  EXPECT_LT(worst_heading, 0.05);
}
