// The stream a real robot sends, through the pipeline: gaps in the ranges, messages out of
// order, the silence timer's predictions between messages. Each must leave the filter and
// the heading fit as a clean stream would, or re-initialise honestly.
#include "uwb_novelty_ekf/pipeline/pipeline.h"

#include "test_helpers.h"

#include <gtest/gtest.h>

#include <cmath>

using namespace uwb_novelty_ekf;

namespace
{
const Eigen::Vector2d kTagOffset(0.3, 0.1);
constexpr double kChi2Two99 = 9.21;  // 99 % of a 2-D Gaussian

Pose2D baseAt(double t)
{
  const Eigen::Vector2d p = test::figureEight(t), v = test::figureEight(t + 1e-4) - test::figureEight(t - 1e-4);
  return {p.x(), p.y(), std::atan2(v.y(), v.x())};
}

/// Perfect odometry in an odom frame turned by 1 rad.
OdometryPose odomAt(double t)
{
  const Pose2D b = baseAt(t);
  const Eigen::Vector2d p = rotate(-1.0, Eigen::Vector2d(b.x, b.y));
  return {{p.x(), p.y(), wrapAngle(b.yaw - 1.0)}, t};
}

/// The shipped defaults (gate, Huber, recovery, covariance scaling) on the test site, static
/// mode, a lever arm; ranges of the tag on the figure-8 with 2 cm noise.
struct Stream
{
  explicit Stream(MotionModel model = MotionModel::kConstantVelocity) : cfg(test::testConfig())
  {
    cfg.params = PipelineParams{};
    cfg.params.mode = FilterMode::kStatic;
    cfg.params.static_variance = 0.02 * 0.02;
    cfg.params.ekf.tag_height = test::testConfig().params.ekf.tag_height;
    cfg.params.motion_model = model;
    cfg.base.tag_offset = kTagOffset;
    pipeline.emplace(makePipeline(cfg));
  }
  Eigen::Vector2d tagAt(double t) const
  {
    const Pose2D b = baseAt(t);
    return Eigen::Vector2d(b.x, b.y) + rotate(b.yaw, kTagOffset);
  }
  /// Every anchor in one message, or (`anchor` >= 0) that one only.
  std::vector<RangeInput> rangesAt(double t, int anchor = -1)
  {
    std::vector<RangeInput> all = test::rangesAt(cfg, tagAt(t), rng, 0.02);
    return anchor < 0 ? all : std::vector<RangeInput>{all[static_cast<std::size_t>(anchor)]};
  }
  const PipelineOutput& step(double t, int anchor = -1) { return pipeline->process(t, rangesAt(t, anchor), odomAt(t)); }
  /// The tag's error in its own reported covariance (NEES, 2 degrees of freedom).
  double nees(const PipelineOutput& out, double t) const
  {
    const Eigen::Vector2d e = out.state.head<2>() - tagAt(t);
    return e.dot(out.covariance.topLeftCorner<2, 2>().inverse() * e);
  }
  Config cfg;
  std::optional<NoveltyPipeline> pipeline;
  std::mt19937 rng{3};
};
}  // namespace

TEST(PipelineStream, AfterAGapTheEstimateStartsOverInsideItsOwnEllipse)
{
  for (const double gap : {5.0, 20.0, 60.0})
    for (const bool one_anchor_per_message : {false, true})
    {
      Stream s;
      double t = 0.0;
      for (; t < 20.0; t += 0.1)
        s.step(t, one_anchor_per_message ? static_cast<int>(std::lround(t * 10)) % 6 : -1);
      t += gap;
      double outside_since = -1.0, worst_outside = 0.0, first_nees = -1.0;
      int published = 0;
      for (const double end = t + 10.0; t < end; t += 0.1)
      {
        const PipelineOutput& out = s.step(t, one_anchor_per_message ? static_cast<int>(std::lround(t * 10)) % 6 : -1);
        if (!out.initialised)
          continue;  // nothing published while the fix gathers three anchors
        ++published;
        if (first_nees < 0.0)
          first_nees = s.nees(out, t);
        if (s.nees(out, t) > kChi2Two99)
          outside_since = outside_since < 0.0 ? t : outside_since;
        else
          outside_since = -1.0;
        worst_outside = std::max(worst_outside, outside_since < 0.0 ? 0.0 : t - outside_since);
      }
      EXPECT_GT(published, 90) << "gap " << gap;
      // The first estimate after the gap is a fix, not one update from a prior metres wide.
      EXPECT_LT(first_nees, kChi2Two99) << "gap " << gap << " s, one anchor per message " << one_anchor_per_message;
      EXPECT_LE(worst_outside, 1.0) << "gap " << gap << " s, one anchor per message " << one_anchor_per_message;
      EXPECT_GE(s.pipeline->counters().gap_resets, 1u) << "gap " << gap;
    }
}

TEST(PipelineStream, NoGapResetOnACleanStream)
{
  Stream s;
  for (double t = 0.0; t < 60.0; t += 0.1)
    s.step(t, static_cast<int>(std::lround(t * 10)) % 6);
  EXPECT_EQ(s.pipeline->counters().gap_resets, 0u);
  EXPECT_EQ(s.pipeline->counters().initialisations, 1u);
}

TEST(PipelineStream, AStaleMessageTouchesNoStateNorTheHeading)
{
  Stream clean(MotionModel::kConstantVelocity), late(MotionModel::kConstantVelocity);
  double t = 0.0;
  for (; t < 40.0; t += 0.1)
  {
    clean.step(t);
    late.step(t);
  }
  ASSERT_TRUE(late.pipeline->process(t, late.rangesAt(t), odomAt(t)).base.heading_known);
  clean.pipeline->process(t, clean.rangesAt(t), odomAt(t));
  // A message 30 ms older than the last one, with the odometry of its own (older) stamp.
  std::mt19937 other{99};  // its noise from its own stream: both runs keep drawing the same
  const PipelineOutput& stale = late.pipeline->process(
      t - 0.03, test::rangesAt(late.cfg, late.tagAt(t - 0.03), other, 0.02), odomAt(t - 0.03));
  EXPECT_EQ(stale.outcome, MessageOutcome::kStaleStamp);
  EXPECT_TRUE(stale.base.heading_known);
  for (t += 0.1; t < 45.0; t += 0.1)
  {
    const PipelineOutput& a = clean.step(t);
    const Eigen::Vector4d xa = a.state;
    const double yaw_a = a.base.yaw;
    const PipelineOutput& b = late.step(t);
    ASSERT_TRUE(b.base.heading_known);
    EXPECT_EQ(b.state, xa);  // the clean stream's estimate, to the bit
    EXPECT_EQ(b.base.yaw, yaw_a);
  }
}

TEST(PipelineStream, PredictionsBetweenMessagesCommitNothing)
{
  for (const MotionModel model : {MotionModel::kConstantVelocity, MotionModel::kOdometry})
  {
    Stream plain(model), timed(model);
    for (double t = 0.0; t < 40.0; t += 0.1)
    {
      const PipelineOutput& a = plain.step(t);
      const Eigen::Vector4d xa = a.state;
      const Eigen::Matrix4d Pa = a.covariance;
      const BaseEstimate ba = a.base;
      const PipelineOutput& b = timed.step(t);
      ASSERT_EQ(b.state, xa) << t;
      ASSERT_EQ(b.covariance, Pa) << t;
      ASSERT_EQ(b.base.heading_known, ba.heading_known) << t;
      ASSERT_EQ(b.base.yaw, ba.yaw) << t;
      // The silence timer: predictions past the next message's stamp (a driver's latency),
      // with the odometry of their own instant.
      for (const double ahead : {0.05, 0.12})
      {
        const PipelineOutput& p = timed.pipeline->predictTo(t + ahead, odomAt(t + ahead));
        if (p.outcome == MessageOutcome::kUpdated)
          ASSERT_TRUE(p.state.allFinite());
      }
    }
    EXPECT_EQ(plain.pipeline->counters().odometry_engagements, timed.pipeline->counters().odometry_engagements);
    if (model == MotionModel::kOdometry)
      EXPECT_GE(timed.pipeline->counters().odometry_engagements, 1u);  // the odometry model was exercised
  }
}

TEST(PipelineStream, ADivergedPredictionIsNotPublishedAndResetsNothing)
{
  Stream s;
  double t = 0.0;
  for (; t < 5.0; t += 0.1)
    s.step(t);
  const std::uint64_t initialisations = s.pipeline->counters().initialisations;
  const PipelineOutput& far = s.pipeline->predictTo(t + 1e4);  // the covariance beyond divergence_variance
  EXPECT_EQ(far.outcome, MessageOutcome::kEmpty);
  EXPECT_TRUE(s.pipeline->initialised());
  EXPECT_EQ(s.pipeline->counters().divergence_resets, 0u);
  EXPECT_EQ(s.step(t).outcome, MessageOutcome::kUpdated);
  EXPECT_EQ(s.pipeline->counters().initialisations, initialisations);
}
