// The pipeline's later stages on their own: the motion models (which filter predicts, the
// odometry's engagement and fall-back, a prediction that commits nothing), health
// (recovery, covariance scaling, divergence), the base and the statistics.
#include "uwb_novelty_ekf/pipeline/base_tracker.h"
#include "uwb_novelty_ekf/pipeline/health.h"
#include "uwb_novelty_ekf/pipeline/motion_models.h"
#include "uwb_novelty_ekf/pipeline/range_intake.h"
#include "uwb_novelty_ekf/pipeline/statistics.h"

#include "uwb_novelty_ekf/errors.h"

#include "test_helpers.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

using namespace uwb_novelty_ekf;

namespace
{
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

RangeOutcome updated(double nis, bool used, bool down_weighted = false)
{
  RangeOutcome r;
  r.nis = nis;
  r.used = used;
  r.down_weighted = down_weighted;
  return r;
}

PipelineParams odometryParams()
{
  PipelineParams p;
  p.motion_model = MotionModel::kOdometry;
  return p;
}

Eigen::Matrix4d startCovariance() { return Eigen::Vector4d(0.01, 0.01, 1.0, 1.0).asDiagonal(); }
}  // namespace

TEST(RecoveryMonitor, DueOnlyWhenMostRangesDisagreedForLongerThanTau)
{
  RecoveryMonitor m;
  m.restart(0.0);
  const std::vector<RangeOutcome> disagree = {updated(30.0, false), updated(20.0, true, true), updated(1.0, true)};
  const std::vector<RangeOutcome> agree = {updated(1.0, true), updated(0.5, true), updated(30.0, false)};
  EXPECT_FALSE(m.due(1.0, disagree, 2.0));  // not before tau since the restart
  EXPECT_TRUE(m.due(2.5, disagree, 2.0));
  m.restart(2.5);
  for (double t = 2.6; t < 6.0; t += 0.1)
    EXPECT_FALSE(m.due(t, agree, 2.0)) << t;  // two of three agree
  EXPECT_FALSE(m.due(10.0, disagree, 0.0));   // tau 0: off
  RecoveryMonitor no_ranges;
  no_ranges.restart(0.0);
  EXPECT_FALSE(no_ranges.due(5.0, {updated(kNaN, false)}, 2.0));  // no update, nothing to judge
}

TEST(CovarianceScaler, MeanClippedNisAboveOneScales)
{
  CovarianceScaler s;
  s.update(0.0, {updated(4.0, true), updated(2.0, true)}, 2.0);
  EXPECT_DOUBLE_EQ(s.scale(), 3.0);
  s.restart();
  EXPECT_DOUBLE_EQ(s.scale(), 1.0);
  s.update(1.0, {updated(1000.0, false), updated(kNaN, false)}, 2.0);  // clipped at 25; a NaN NIS is no update
  EXPECT_DOUBLE_EQ(s.scale(), 25.0);
  s.update(1.0, {updated(1.0, true)}, 2.0);  // the same instant: no decay
  EXPECT_DOUBLE_EQ(s.scale(), 13.0);
  s.update(3.0, {updated(0.1, true)}, 2.0);
  const double decay = std::exp(-1.0);
  EXPECT_NEAR(s.scale(), (26.0 * decay + 0.1) / (2.0 * decay + 1.0), 1e-12);
  s.update(4.0, {updated(0.01, true)}, 0.0);  // off
  EXPECT_DOUBLE_EQ(s.scale(), 1.0);
  CovarianceScaler calm;
  calm.update(0.0, {updated(0.2, true)}, 2.0);
  EXPECT_DOUBLE_EQ(calm.scale(), 1.0);  // never below 1
}

TEST(Health, DivergedOnNonFiniteOrExplodedEstimates)
{
  const Eigen::Vector4d x(1.0, 2.0, 0.0, 0.0);
  EXPECT_FALSE(diverged(x, Eigen::Matrix4d::Identity(), 10.0));
  EXPECT_TRUE(diverged(x, Eigen::Matrix4d::Identity() * 6.0, 10.0));  // 6 + 6 > 10
  EXPECT_TRUE(diverged(Eigen::Vector4d(kNaN, 0, 0, 0), Eigen::Matrix4d::Identity(), 10.0));
  Eigen::Matrix4d P = Eigen::Matrix4d::Identity();
  P(3, 2) = kNaN;
  EXPECT_TRUE(diverged(x, P, 10.0));
}

TEST(MotionModels, ConstantVelocityUntilEngagedThenTheOdometryPredicts)
{
  PipelineCounters counters;
  const PipelineParams params = odometryParams();
  MotionModels m(params.ekf, Eigen::Vector2d(0.3, 0.0));
  m.setParams(params.ekf, params.odometry_noise);
  m.reset(Eigen::Vector4d(1.0, 1.0, 0.5, 0.0), startCovariance());
  const OdometryPose o0{Pose2D{0.0, 0.0, 0.0}, 0.0};
  EXPECT_EQ(m.beginEpoch(0.1, o0, params, counters).motion, MotionModel::kConstantVelocity);
  m.predictOnly();
  EXPECT_NEAR(m.tagState()[0], 1.05, 1e-12);  // 0.5 m/s for 0.1 s
  EXPECT_EQ(m.beginEpoch(0.1, std::nullopt, params, counters).motion, MotionModel::kConstantVelocity);
  EXPECT_EQ(counters.odometry_missing, 1u);
  m.predictOnly();
  // Engaged facing +x: the base is the tag less the lever arm, and the tag stays where it was.
  const Eigen::Vector4d tag = m.tagState();
  m.engage(0.0, 0.01, OdometryPose{Pose2D{0.0, 0.0, 0.0}, 0.2}, 0.2, counters);
  EXPECT_TRUE(m.odometryActive());
  EXPECT_EQ(counters.odometry_engagements, 1u);
  EXPECT_NEAR((m.tagState().head<2>() - tag.head<2>()).norm(), 0.0, 1e-12);
  // The odometry says 0.1 m forward: the tag moves by exactly that.
  const EpochStart start = m.beginEpoch(0.1, OdometryPose{Pose2D{0.1, 0.0, 0.0}, 0.3}, params, counters);
  EXPECT_EQ(start.motion, MotionModel::kOdometry);
  EXPECT_FALSE(start.odometry_reset);
  m.predictOnly();
  EXPECT_NEAR(m.tagState()[0], tag[0] + 0.1, 1e-12);
  EXPECT_NEAR(m.tagState()[2], 1.0, 1e-12);  // 0.1 m in 0.1 s
  EXPECT_EQ(counters.odometry_epochs, 1u);
  EXPECT_EQ(m.heading().first, 0.0);
}

TEST(MotionModels, AnOdometryJumpFallsBackAndSaysTheFrameMoved)
{
  PipelineCounters counters;
  const PipelineParams params = odometryParams();
  MotionModels m(params.ekf, Eigen::Vector2d::Zero());
  m.setParams(params.ekf, params.odometry_noise);
  m.reset(Eigen::Vector4d(1.0, 1.0, 0.0, 0.0), startCovariance());
  m.engage(0.0, 0.01, OdometryPose{Pose2D{0.0, 0.0, 0.0}, 0.0}, 0.0, counters);
  const EpochStart start = m.beginEpoch(0.1, OdometryPose{Pose2D{50.0, 0.0, 0.0}, 0.1}, params, counters);
  EXPECT_TRUE(start.odometry_reset);  // 500 m/s: no ground robot
  EXPECT_EQ(start.motion, MotionModel::kConstantVelocity);
  EXPECT_FALSE(m.odometryActive());
  EXPECT_EQ(counters.odometry_fallbacks, 1u);
  // The velocity as uncertain as at an initialisation, predicted over the epoch's 0.1 s.
  const double v0 = params.init_velocity_stddev * params.init_velocity_stddev;
  EXPECT_NEAR(m.tagCovariance()(2, 2), v0 + params.ekf.accel_noise_density * 0.1, 1e-12);
}

TEST(MotionModels, APredictionOnACopyLeavesTheFiltersAlone)
{
  PipelineParams params;
  MotionModels m(params.ekf, Eigen::Vector2d::Zero());
  m.setParams(params.ekf, params.odometry_noise);
  m.reset(Eigen::Vector4d(1.0, 1.0, 1.0, 0.0), startCovariance());
  const Eigen::Vector4d x0 = m.tagState();
  const Eigen::Matrix4d P0 = m.tagCovariance();
  MotionModels preview = m;
  EXPECT_FALSE(preview.predictAhead(2.0, std::nullopt));
  EXPECT_NEAR(preview.tagState()[0], 3.0, 1e-12);  // 1 m/s for 2 s
  EXPECT_GT(preview.tagCovariance()(0, 0), P0(0, 0));
  EXPECT_EQ(m.tagState(), x0);  // to the bit
  EXPECT_EQ(m.tagCovariance(), P0);
  // The original goes on as if there had been no prediction.
  PipelineCounters counters;
  m.beginEpoch(0.1, std::nullopt, params, counters);
  m.predictOnly();
  EXPECT_NEAR(m.tagState()[0], 1.1, 1e-12);
}

TEST(BaseTracker, WithoutOdometryTheBaseIsTheTagAndNothingEngages)
{
  PipelineCounters counters;
  const PipelineParams params = odometryParams();
  BaseFrameParams bp;
  bp.tag_offset = Eigen::Vector2d(0.3, 0.0);
  BaseTracker base(bp);
  MotionModels m(params.ekf, bp.tag_offset);
  m.reset(Eigen::Vector4d(2.0, 1.0, 0.0, 0.0), startCovariance());
  PipelineOutput out;
  out.stamp = 1.0;
  out.outcome = MessageOutcome::kUpdated;
  out.state = m.tagState();
  out.covariance = m.tagCovariance();
  base.update(out, m, 1.0, std::nullopt, std::nullopt);
  EXPECT_FALSE(out.base.heading_known);
  EXPECT_NEAR((out.base.position - Eigen::Vector2d(2.0, 1.0)).norm(), 0.0, 1e-12);  // the arm needs a heading
  base.engageWhenReady(m, params, out, std::nullopt, counters);
  EXPECT_FALSE(m.odometryActive());
  EXPECT_THROW(base.setTagOffset(Eigen::Vector2d(kNaN, 0.0)), ConfigError);
}

TEST(PipelineStatistics, CountsPerCauseAndPerAnchor)
{
  const Config cfg = test::testConfig();
  const AnchorSet anchors(cfg.anchors);
  PipelineStatistics s(anchors.size());
  std::vector<RangeOutcome> rejected;
  RangeIntake::rejectAll({{"A1", 2.0}, {"nope", 2.0}}, RangeRejection::kStaleStamp, rejected);
  s.countRejectedMessage(anchors, rejected);
  EXPECT_EQ(s.counters().rejected[static_cast<std::size_t>(RangeRejection::kStaleStamp)], 2u);
  EXPECT_EQ(s.anchors()[1].received, 1u);
  EXPECT_EQ(s.anchors()[1].rejected[static_cast<std::size_t>(RangeRejection::kStaleStamp)], 1u);

  RangeIntake intake(anchors.size());
  std::vector<RangeOutcome> out;
  intake.validate(anchors, {{"A0", 3.0}, {"A2", kNaN}, {"A3", 2.0}}, 100.0, out);
  out[0].used = true;
  out[0].score = 0.2;
  out[2].rejection = RangeRejection::kGated;  // updated, but gated
  out[2].score = 0.4;
  s.record(7.0, out, intake.anchorOfRange(), PipelineParams{});
  EXPECT_EQ(s.anchors()[0].used, 1u);
  EXPECT_DOUBLE_EQ(s.anchors()[0].last_stamp, 7.0);
  EXPECT_EQ(s.anchors()[2].rejected[static_cast<std::size_t>(RangeRejection::kNonFinite)], 1u);
  EXPECT_FALSE(s.anchors()[2].has_range);
  EXPECT_TRUE(s.anchors()[3].has_range);  // a gated range was still a range
  EXPECT_DOUBLE_EQ(s.anchors()[3].score_sum, 0.4);
  EXPECT_EQ(s.counters().rejected[static_cast<std::size_t>(RangeRejection::kGated)], 1u);
}
