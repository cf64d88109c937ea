#include "uwb_novelty_ekf/errors.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"

#include "test_helpers.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <limits>

using namespace uwb_novelty_ekf;

namespace
{
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

std::size_t count(const NoveltyPipeline& p, RangeRejection cause)
{
  return p.counters().rejected[static_cast<std::size_t>(cause)];
}

bool finite(const PipelineOutput& out) { return out.state.allFinite() && out.covariance.allFinite(); }

/// A pipeline in `mode`, run for `seconds` along the figure-8 with 2 cm noise.
struct Tracking
{
  explicit Tracking(FilterMode mode, double seconds = 5.0)
    : cfg(test::testConfig()), pipeline([&] {
        cfg.params.mode = mode;
        return makePipeline(cfg);
      }())
  {
    for (; t < seconds; t += 0.1)
      pipeline.process(t, test::rangesAt(cfg, test::figureEight(t), rng, 0.02, 0.1));
  }
  Config cfg;
  NoveltyPipeline pipeline;
  std::mt19937 rng{5};
  double t = 0.0;
};
}  // namespace

TEST(Pipeline, InitialisesFromTheFirstCompleteMessageAndTracks)
{
  Tracking run(FilterMode::kNoveltyFull, 0.0);
  const auto& first = run.pipeline.process(0.0, test::rangesAt(run.cfg, test::figureEight(0.0), run.rng, 0.02, 0.1));
  EXPECT_EQ(first.outcome, MessageOutcome::kInitialised);
  EXPECT_TRUE(first.initialised);
  EXPECT_LT((first.state.head<2>() - test::figureEight(0.0)).norm(), 0.1);
  double sum_sq = 0.0;
  int n = 0;
  for (double t = 0.1; t < 30.0; t += 0.1)
  {
    const auto& out = run.pipeline.process(t, test::rangesAt(run.cfg, test::figureEight(t), run.rng, 0.02, 0.1));
    ASSERT_EQ(out.outcome, MessageOutcome::kUpdated);
    sum_sq += (out.state.head<2>() - test::figureEight(t)).squaredNorm();
    ++n;
  }
  EXPECT_LT(std::sqrt(sum_sq / n), 0.05);
  EXPECT_EQ(run.pipeline.counters().initialisations, 1u);
  EXPECT_EQ(run.pipeline.counters().internal_errors, 0u);
}

TEST(Pipeline, OutputCarriesEverythingNoveltyScoresNeeds)
{
  Tracking run(FilterMode::kNoveltyFull);
  auto ranges = test::rangesAt(run.cfg, test::figureEight(run.t), run.rng, 0.02, 0.1);
  const auto& out = run.pipeline.process(run.t, ranges);
  ASSERT_EQ(out.ranges.size(), 6u);
  const auto& p = run.cfg.params.mapping;
  for (std::size_t i = 0; i < 6; ++i)
  {
    const RangeOutcome& r = out.ranges[i];
    EXPECT_EQ(r.anchor_id, ranges[i].anchor_id);
    EXPECT_DOUBLE_EQ(r.range, ranges[i].range);
    EXPECT_TRUE(r.used);
    EXPECT_NEAR(r.reconstructed, r.range, 0.5);
    EXPECT_GE(r.score, 0.0);
    EXPECT_DOUBLE_EQ(r.variance, varianceFromScore(p, r.score));
    EXPECT_DOUBLE_EQ(r.bias, biasFromScore(p, r.score));
    EXPECT_TRUE(std::isfinite(r.nis));
  }
}

TEST(Pipeline, ModesApplyVarianceAndBiasAsDocumented)
{
  {
    Tracking run(FilterMode::kStatic);
    const auto& out = run.pipeline.process(run.t, test::rangesAt(run.cfg, test::figureEight(run.t), run.rng, 0.02));
    for (const auto& r : out.ranges)
    {
      EXPECT_DOUBLE_EQ(r.variance, 0.01);
      EXPECT_DOUBLE_EQ(r.bias, 0.0);
      EXPECT_TRUE(std::isnan(r.score));  // no autoencoder in static mode
    }
  }
  {
    Tracking run(FilterMode::kNoveltyCov);
    const auto& out = run.pipeline.process(run.t, test::rangesAt(run.cfg, test::figureEight(run.t), run.rng, 0.02));
    for (const auto& r : out.ranges)
    {
      EXPECT_DOUBLE_EQ(r.bias, 0.0);
      EXPECT_DOUBLE_EQ(r.variance, varianceFromScore(run.cfg.params.mapping, r.score));
    }
  }
}

TEST(Pipeline, AnNlosAnchorGetsAHigherScoreAndVariance)
{
  Tracking run(FilterMode::kNoveltyFull);
  auto ranges = test::rangesAt(run.cfg, test::figureEight(run.t), run.rng, 0.0, 0.1);
  ranges[4].range += 0.9;  // a metal plate in front of A4
  const auto& out = run.pipeline.process(run.t, ranges);
  for (std::size_t i = 0; i < 6; ++i)
    if (i != 4)
    {
      EXPECT_GT(out.ranges[4].score, out.ranges[i].score);
      EXPECT_GE(out.ranges[4].variance, out.ranges[i].variance);
    }
  EXPECT_GT(out.ranges[4].bias, biasFromScore(run.cfg.params.mapping, 0.0));
}

TEST(Pipeline, BadRangesAreCountedByCauseAndNeverCorruptTheState)
{
  Tracking run(FilterMode::kNoveltyFull);
  const Eigen::Vector2d truth = test::figureEight(run.t);
  std::vector<RangeInput> bad = {
      {"A0", kNaN}, {"A1", kInf}, {"A2", -1.0}, {"A3", 0.0}, {"A4", 1e6}, {"Z9", 3.0},
  };
  auto good = test::rangesAt(run.cfg, truth, run.rng, 0.02, 0.1);
  bad.push_back(good[5]);
  bad.push_back(good[5]);  // duplicate of A5 in the same message
  const PipelineOutput out = run.pipeline.process(run.t, bad);
  ASSERT_EQ(out.ranges.size(), 8u);
  EXPECT_EQ(out.ranges[0].rejection, RangeRejection::kNonFinite);
  EXPECT_EQ(out.ranges[1].rejection, RangeRejection::kNonFinite);
  EXPECT_EQ(out.ranges[2].rejection, RangeRejection::kNonPositive);
  EXPECT_EQ(out.ranges[3].rejection, RangeRejection::kNonPositive);
  EXPECT_EQ(out.ranges[4].rejection, RangeRejection::kAboveMaxRange);
  EXPECT_EQ(out.ranges[5].rejection, RangeRejection::kUnknownAnchor);
  EXPECT_EQ(out.ranges[6].rejection, RangeRejection::kNone);
  EXPECT_TRUE(out.ranges[6].used);
  EXPECT_EQ(out.ranges[7].rejection, RangeRejection::kDuplicateAnchor);
  for (std::size_t i : {0u, 1u, 2u, 3u, 4u, 5u, 7u})
    EXPECT_FALSE(out.ranges[i].used);
  EXPECT_TRUE(finite(out));
  EXPECT_LT((out.state.head<2>() - truth).norm(), 0.15);

  EXPECT_EQ(count(run.pipeline, RangeRejection::kNonFinite), 2u);
  EXPECT_EQ(count(run.pipeline, RangeRejection::kNonPositive), 2u);
  EXPECT_EQ(count(run.pipeline, RangeRejection::kAboveMaxRange), 1u);
  EXPECT_EQ(count(run.pipeline, RangeRejection::kUnknownAnchor), 1u);
  EXPECT_EQ(count(run.pipeline, RangeRejection::kDuplicateAnchor), 1u);
  const auto& a0 = run.pipeline.anchorStatistics()[0];
  EXPECT_EQ(a0.rejected[static_cast<std::size_t>(RangeRejection::kNonFinite)], 1u);
  const auto& a5 = run.pipeline.anchorStatistics()[5];
  EXPECT_EQ(a5.rejected[static_cast<std::size_t>(RangeRejection::kDuplicateAnchor)], 1u);
}

TEST(Pipeline, EmptyStaleAndInvalidStampedMessagesLeaveTheFilterAlone)
{
  Tracking run(FilterMode::kNoveltyFull);
  const double last = run.t - 0.1;
  const Eigen::Vector4d before = run.pipeline.state();
  const auto ranges = test::rangesAt(run.cfg, test::figureEight(run.t), run.rng, 0.02, 0.1);

  EXPECT_EQ(run.pipeline.process(run.t, {}).outcome, MessageOutcome::kEmpty);
  const auto& stale = run.pipeline.process(last - 0.5, ranges);
  EXPECT_EQ(stale.outcome, MessageOutcome::kStaleStamp);
  for (const auto& r : stale.ranges)
    EXPECT_EQ(r.rejection, RangeRejection::kStaleStamp);
  EXPECT_EQ(run.pipeline.process(kNaN, ranges).outcome, MessageOutcome::kInvalidStamp);
  EXPECT_EQ(run.pipeline.process(-kInf, ranges).outcome, MessageOutcome::kInvalidStamp);
  EXPECT_EQ((run.pipeline.state() - before).norm(), 0.0);

  EXPECT_EQ(run.pipeline.counters().empty_messages, 1u);
  EXPECT_EQ(run.pipeline.counters().stale_messages, 1u);
  EXPECT_EQ(run.pipeline.counters().invalid_stamp_messages, 2u);
  EXPECT_EQ(count(run.pipeline, RangeRejection::kStaleStamp), 6u);
  EXPECT_EQ(count(run.pipeline, RangeRejection::kInvalidStamp), 12u);
  EXPECT_EQ(run.pipeline.process(run.t, ranges).outcome, MessageOutcome::kUpdated);
}

TEST(Pipeline, ABackwardsJumpResetsAndReinitialises)
{
  Tracking run(FilterMode::kNoveltyFull, 20.0);
  const auto& out = run.pipeline.process(0.0, test::rangesAt(run.cfg, test::figureEight(0.0), run.rng, 0.02, 0.1));
  EXPECT_TRUE(out.reset_by_time_jump);
  EXPECT_EQ(out.outcome, MessageOutcome::kInitialised);
  EXPECT_LT((out.state.head<2>() - test::figureEight(0.0)).norm(), 0.1);
  EXPECT_EQ(run.pipeline.counters().time_jump_resets, 1u);
  EXPECT_EQ(run.pipeline.counters().initialisations, 2u);
}

TEST(Pipeline, InitialisesFromAsynchronousOneAnchorMessages)
{
  Config cfg = test::testConfig();
  NoveltyPipeline pipeline = makePipeline(cfg);
  const Eigen::Vector2d p(2.0, 1.0);
  std::mt19937 rng(1);
  const auto all = test::rangesAt(cfg, p, rng, 0.0, 0.115);
  EXPECT_EQ(pipeline.process(0.00, {all[0]}).outcome, MessageOutcome::kAwaitingInitialisation);
  EXPECT_EQ(pipeline.process(0.02, {all[1]}).outcome, MessageOutcome::kAwaitingInitialisation);
  const auto& out = pipeline.process(0.04, {all[2]});
  EXPECT_EQ(out.outcome, MessageOutcome::kInitialised);
  EXPECT_LT((out.state.head<2>() - p).norm(), 0.05);
  // A range older than init_window does not count towards initialisation.
  NoveltyPipeline slow = makePipeline(cfg);
  slow.process(0.0, {all[0]});
  slow.process(2.0, {all[1]});
  EXPECT_EQ(slow.process(2.1, {all[2]}).outcome, MessageOutcome::kAwaitingInitialisation);
  EXPECT_EQ(slow.process(2.2, {all[3]}).outcome, MessageOutcome::kInitialised);
}

TEST(Pipeline, AllRangesInvalidMeansPredictionOnly)
{
  Tracking run(FilterMode::kNoveltyFull);
  const Eigen::Matrix4d P0 = run.pipeline.covariance();
  const auto& out = run.pipeline.process(run.t + 1.0, {{"A0", kNaN}, {"A1", -3.0}});
  EXPECT_EQ(out.outcome, MessageOutcome::kUpdated);
  EXPECT_TRUE(finite(out));
  EXPECT_GT(out.covariance(0, 0), P0(0, 0));
}

TEST(Pipeline, PredictToGrowsTheCovarianceWithoutRanges)
{
  Tracking run(FilterMode::kNoveltyFull);
  const double last = run.t - 0.1;  // the last message of the run
  const std::uint64_t messages = run.pipeline.counters().messages;
  const double p0 = run.pipeline.covariance()(0, 0);
  const auto& a = run.pipeline.predictTo(last + 1.0);
  EXPECT_EQ(a.outcome, MessageOutcome::kUpdated);
  const double p1 = a.covariance(0, 0);
  const double p2 = run.pipeline.predictTo(last + 2.0).covariance(0, 0);
  EXPECT_GT(p1, p0);
  EXPECT_GT(p2, p1);
  EXPECT_EQ(run.pipeline.predictTo(last - 0.5).outcome, MessageOutcome::kEmpty);  // not after the last message
  EXPECT_EQ(run.pipeline.counters().messages, messages);  // predictions are not messages
  // Ranges after the silence are taken, even if stamped before the last prediction: 1.9 s
  // of prediction is too uncertain for one linearised update here (the gap rule), so they
  // re-initialise the filter instead of updating it.
  const PipelineOutput& after =
      run.pipeline.process(last + 1.9, test::rangesAt(run.cfg, test::figureEight(last + 1.9), run.rng, 0.02, 0.1));
  EXPECT_EQ(after.outcome, MessageOutcome::kInitialised);
  EXPECT_TRUE(after.reset_by_gap);
  EXPECT_LT((after.state.head<2>() - test::figureEight(last + 1.9)).norm(), 0.3);
}

TEST(Pipeline, GateRejectsAGrossOutlierWhenEnabled)
{
  Config cfg = test::testConfig();
  cfg.params.mode = FilterMode::kStatic;
  cfg.params.ekf.gate_threshold = 9.0;
  NoveltyPipeline pipeline = makePipeline(cfg);
  std::mt19937 rng(2);
  double t = 0.0;
  for (; t < 5.0; t += 0.1)
    pipeline.process(t, test::rangesAt(cfg, test::figureEight(t), rng, 0.02));
  auto ranges = test::rangesAt(cfg, test::figureEight(t), rng, 0.02);
  ranges[1].range += 5.0;
  const auto& out = pipeline.process(t, ranges);
  EXPECT_EQ(out.ranges[1].rejection, RangeRejection::kGated);
  EXPECT_FALSE(out.ranges[1].used);
  EXPECT_GT(out.ranges[1].nis, 9.0);
  EXPECT_LT((out.state.head<2>() - test::figureEight(t)).norm(), 0.1);
  EXPECT_EQ(count(pipeline, RangeRejection::kGated), 1u);
}

TEST(Pipeline, ResetToPoseAndReset)
{
  Tracking run(FilterMode::kNoveltyFull);
  run.pipeline.resetToPose(run.t, {1.0, 2.0}, Eigen::Matrix2d::Identity() * 0.04);
  EXPECT_TRUE(run.pipeline.initialised());
  EXPECT_NEAR(run.pipeline.state().x(), 1.0, 1e-12);
  EXPECT_NEAR(run.pipeline.covariance()(1, 1), 0.04, 1e-12);
  EXPECT_THROW(run.pipeline.resetToPose(run.t, {kNaN, 0.0}, Eigen::Matrix2d::Identity()), ConfigError);
  EXPECT_THROW(run.pipeline.resetToPose(run.t, {0.0, 0.0}, -Eigen::Matrix2d::Identity()), ConfigError);
  EXPECT_THROW(run.pipeline.resetToPose(run.t, {-1.5e308, 0.0}, Eigen::Matrix2d::Identity()), ConfigError);
  EXPECT_THROW(run.pipeline.resetToPose(run.t, {0.0, 0.0}, Eigen::Matrix2d::Identity() * 1e308), ConfigError);
  run.pipeline.reset();
  EXPECT_FALSE(run.pipeline.initialised());
}

TEST(Pipeline, ParameterChangesApplyFromTheNextMessageAndAreValidated)
{
  Tracking run(FilterMode::kNoveltyFull);
  PipelineParams p = run.pipeline.params();
  p.mode = FilterMode::kStatic;
  p.static_variance = 0.02;
  run.pipeline.setParams(p);
  const auto& out = run.pipeline.process(run.t, test::rangesAt(run.cfg, test::figureEight(run.t), run.rng, 0.02));
  EXPECT_DOUBLE_EQ(out.ranges[0].variance, 0.02);
  p.static_variance = -1.0;
  EXPECT_THROW(run.pipeline.setParams(p), ConfigError);
  EXPECT_DOUBLE_EQ(run.pipeline.params().static_variance, 0.02);  // unchanged on error
}

TEST(Pipeline, NoveltyModesNeedAModel)
{
  Config cfg = test::testConfig();
  cfg.params.mode = FilterMode::kNoveltyCov;
  try
  {
    NoveltyPipeline p(AnchorSet(cfg.anchors), cfg.params, std::nullopt);
    FAIL() << "expected ConfigError";
  }
  catch (const ConfigError& e)
  {
    EXPECT_NE(std::string(e.what()).find("novelty_cov"), std::string::npos);
  }
  cfg.params.mode = FilterMode::kStatic;
  NoveltyPipeline without_model(AnchorSet(cfg.anchors), cfg.params, std::nullopt);
  PipelineParams p = cfg.params;
  p.mode = FilterMode::kNoveltyFull;
  EXPECT_THROW(without_model.setParams(p), ConfigError);
}

TEST(Pipeline, AModelForOtherAnchorsIsRefused)
{
  Config cfg = test::testConfig();
  auto anchors = cfg.anchors;
  std::swap(anchors[0], anchors[1]);
  EXPECT_THROW(NoveltyPipeline(AnchorSet(anchors), cfg.params, loadConfiguredModel(cfg)), ModelError);
}

TEST(Pipeline, DivergenceResetsTheFilter)
{
  Config cfg = test::testConfig();
  cfg.params.divergence_variance = 1.0;
  NoveltyPipeline pipeline = makePipeline(cfg);
  std::mt19937 rng(4);
  pipeline.process(0.0, test::rangesAt(cfg, test::figureEight(0.0), rng, 0.02, 0.1));
  ASSERT_TRUE(pipeline.initialised());
  // 60 s without a usable range: the covariance grows past 1 m^2.
  const auto& out = pipeline.process(60.0, {{"A0", kNaN}});
  EXPECT_TRUE(out.reset_by_divergence);
  EXPECT_FALSE(out.initialised);
  EXPECT_EQ(pipeline.counters().divergence_resets, 1u);
  EXPECT_EQ(pipeline.process(60.1, test::rangesAt(cfg, test::figureEight(0.0), rng, 0.02, 0.1)).outcome,
            MessageOutcome::kInitialised);
}

// Random garbage for a while: nothing throws, the state stays finite, and the filter
// tracks again once good data returns.
TEST(Pipeline, SurvivesRandomGarbage)
{
  Tracking run(FilterMode::kNoveltyFull);
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-1e3, 1e3);
  const std::vector<double> specials = {kNaN, kInf, -kInf, 0.0, -0.0, 1e308, -1e308, 5e-324};
  const std::vector<std::string> ids = {"A0", "A1", "A2", "A3", "A4", "A5", "", "A0 ", "\xff"};
  double t = run.t;
  for (int k = 0; k < 2000; ++k)
  {
    std::vector<RangeInput> msg(rng() % 12);
    for (auto& r : msg)
      r = {ids[rng() % ids.size()], (rng() % 3 == 0) ? specials[rng() % specials.size()] : u(rng)};
    t += (rng() % 10 == 0) ? u(rng) : 0.05;
    const auto& out = run.pipeline.process(t, msg);
    ASSERT_TRUE(finite(out)) << "message " << k;
  }
  EXPECT_EQ(run.pipeline.counters().internal_errors, 0u);
  double t_good = std::max(t, 0.0) + 100.0;
  for (int k = 0; k < 100; ++k, t_good += 0.1)
    run.pipeline.process(t_good, test::rangesAt(run.cfg, test::figureEight(t_good), run.rng, 0.02, 0.1));
  EXPECT_LT((run.pipeline.state().head<2>() - test::figureEight(t_good - 0.1)).norm(), 0.1);
}

namespace
{
/// The test configuration with the shipped defaults instead of the paper's.
Config defaultsConfig(FilterMode mode)
{
  Config cfg = test::testConfig();
  cfg.params.mode = mode;
  cfg.params.ekf.gate_threshold = 25.0;
  cfg.params.ekf.robust_threshold = 1.5;
  cfg.params.recovery_timeout = 2.0;
  return cfg;
}
}  // namespace

// A per-anchor constant offset (antenna delay) the configuration knows is removed in every
// mode: with offsets of -0.1..+0.25 m in the ranges and anchor_bias set to them, tracking
// is as good as without offsets; without anchor_bias it is clearly worse.
TEST(Pipeline, AnchorBiasRemovesEachAnchorsOwnOffsetInEveryMode)
{
  const std::vector<double> offsets = {0.25, -0.1, 0.15, 0.0, 0.2, -0.05};
  for (FilterMode mode : {FilterMode::kStatic, FilterMode::kNoveltyCov, FilterMode::kNoveltyFull})
  {
    double rmse[2];
    for (int with = 0; with < 2; ++with)
    {
      Config cfg = test::testConfig();
      cfg.params.mode = mode;
      cfg.params.mapping.bias_offset = 0.0;
      cfg.params.mapping.bias_slope = 0.0;
      if (with)
        cfg.params.anchor_bias = offsets;
      NoveltyPipeline p = makePipeline(cfg);
      std::mt19937 rng(3);
      double sum = 0.0;
      int n = 0;
      for (double t = 0.0; t < 20.0; t += 0.1)
      {
        auto ranges = test::rangesAt(cfg, test::figureEight(t), rng, 0.02);
        for (std::size_t i = 0; i < ranges.size(); ++i)
          ranges[i].range += offsets[i];
        const auto& out = p.process(t, ranges);
        if (t > 3.0)
        {
          sum += (out.state.head<2>() - test::figureEight(t)).squaredNorm();
          ++n;
        }
        if (with && t > 3.0)
          for (std::size_t i = 0; i < ranges.size(); ++i)
            ASSERT_NEAR(out.ranges[i].bias - (mode == FilterMode::kStatic ? cfg.params.static_bias : 0.0), offsets[i],
                        mode == FilterMode::kNoveltyFull ? 1e-9 + cfg.params.mapping.bias_slope : 1e-9);
      }
      rmse[with] = std::sqrt(sum / n);
    }
    EXPECT_LT(rmse[1], 0.03) << toString(mode);
    EXPECT_GT(rmse[0], 2.0 * rmse[1]) << toString(mode);
  }
}

TEST(Pipeline, AnchorBiasNeedsOneValuePerAnchor)
{
  Config cfg = test::testConfig();
  cfg.params.anchor_bias = {0.1, 0.2};
  EXPECT_THROW(makePipeline(cfg), ConfigError);
  cfg.params.anchor_bias = {0.1, 0.2, 0.1, 0.2, 0.1, kNaN};
  EXPECT_THROW(makePipeline(cfg), ConfigError);
}

// range = (1 + scale) x distance + offset: with anchor_scale and anchor_bias the filter
// measures the distance again, in every mode (innovations in the range's own units).
TEST(Pipeline, AnchorScaleRemovesEachAnchorsScaleErrorInEveryMode)
{
  const std::vector<double> scales = {0.06, -0.04, 0.08, 0.03, 0.05, -0.07};
  const std::vector<double> offsets = {0.1, 0.0, -0.05, 0.2, 0.0, 0.05};
  for (FilterMode mode : {FilterMode::kStatic, FilterMode::kNoveltyCov, FilterMode::kNoveltyFull})
  {
    double rmse[2], worst_innovation = 0.0;
    for (int with = 0; with < 2; ++with)
    {
      Config cfg = test::testConfig();
      cfg.params.mode = mode;
      cfg.params.mapping.bias_offset = 0.0;
      cfg.params.mapping.bias_slope = 0.0;
      cfg.params.anchor_bias = offsets;
      if (with)
        cfg.params.anchor_scale = scales;
      NoveltyPipeline p = makePipeline(cfg);
      std::mt19937 rng(3);
      double sum = 0.0;
      int n = 0;
      for (double t = 0.0; t < 20.0; t += 0.1)
      {
        const Eigen::Vector2d truth = test::figureEight(t);
        auto ranges = test::rangesAt(cfg, truth, rng, 0.0);
        for (std::size_t i = 0; i < ranges.size(); ++i)
          ranges[i].range = (1.0 + scales[i]) * ranges[i].range + offsets[i];
        const auto& out = p.process(t, ranges);
        if (t > 3.0)
        {
          sum += (out.state.head<2>() - truth).squaredNorm();
          ++n;
          if (with)
            for (const RangeOutcome& r : out.ranges)
              worst_innovation = std::max(worst_innovation, std::abs(r.innovation));
        }
      }
      rmse[with] = std::sqrt(sum / n);
    }
    EXPECT_LT(rmse[1], 0.01) << toString(mode);
    EXPECT_GT(rmse[0], 5.0 * rmse[1]) << toString(mode);
    EXPECT_LT(worst_innovation, 0.02) << toString(mode);  // noise-free ranges: the model predicts them
  }
}

TEST(Pipeline, AnchorScaleNeedsOneBoundedValuePerAnchor)
{
  Config cfg = test::testConfig();
  cfg.params.anchor_scale = {0.01, 0.02};
  EXPECT_THROW(makePipeline(cfg), ConfigError);
  cfg.params.anchor_scale = {0.0, 0.0, 0.0, 0.0, 0.0, kMaxAnchorScale + 0.01};
  try
  {
    makePipeline(cfg);
    FAIL() << "no error";
  }
  catch (const ConfigError& e)
  {
    EXPECT_NE(std::string(e.what()).find("anchor_scale[5]"), std::string::npos) << e.what();
  }
  cfg.params.anchor_scale = {0.0, 0.0, 0.0, 0.0, 0.0, -kMaxAnchorScale};
  EXPECT_NO_THROW(makePipeline(cfg));
}

// The recovery rule: a filter confidently 3 m off (a wrong reset pose, a jump the gate
// cannot follow) gates every range. Without the rule it stays locked out; with it, it
// re-initialises by trilateration after recovery_timeout, counts it and reports it once.
TEST(Pipeline, RecoveryReinitialisesAFilterThatEveryAnchorDisagreesWith)
{
  for (double timeout : {0.0, 2.0})
  {
    Config cfg = defaultsConfig(FilterMode::kStatic);
    cfg.params.recovery_timeout = timeout;
    NoveltyPipeline p = makePipeline(cfg);
    std::mt19937 rng(9);
    for (double t = 0.0; t < 3.0; t += 0.1)
      p.process(t, test::rangesAt(cfg, test::figureEight(t), rng, 0.02));
    p.resetToPose(3.0, test::figureEight(3.0) + Eigen::Vector2d(3.0, 0.0), Eigen::Matrix2d::Identity() * 1e-4);
    int reported = 0;
    double recovered_at = -1.0;
    for (double t = 3.1; t < 9.0; t += 0.1)
    {
      const auto& out = p.process(t, test::rangesAt(cfg, test::figureEight(t), rng, 0.02));
      reported += out.reset_by_recovery;
      if (out.reset_by_recovery)
        recovered_at = t;
    }
    const double error = (p.state().head<2>() - test::figureEight(8.9)).norm();
    if (timeout > 0.0)
    {
      EXPECT_EQ(p.counters().recovery_resets, 1u);
      EXPECT_EQ(reported, 1);
      EXPECT_GT(recovered_at, 3.0 + timeout);
      EXPECT_LT(recovered_at, 3.0 + timeout + 0.5);
      EXPECT_LT(error, 0.05);
    }
    else
    {
      EXPECT_EQ(p.counters().recovery_resets, 0u);
      EXPECT_GT(error, 1.0);  // locked out: the gate rejects every range
    }
  }
}

// One anchor blocked (NLoS, +0.3..0.6 m) for a while must not trigger the recovery: the
// other anchors agree with the estimate.
TEST(Pipeline, RecoveryIgnoresOneBlockedAnchor)
{
  Config cfg = defaultsConfig(FilterMode::kStatic);
  NoveltyPipeline p = makePipeline(cfg);
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> nlos(0.3, 0.6);
  for (double t = 0.0; t < 20.0; t += 0.1)
  {
    auto ranges = test::rangesAt(cfg, test::figureEight(t), rng, 0.02);
    if (t > 5.0 && t < 15.0)
      ranges[2].range += nlos(rng);
    p.process(t, ranges);
  }
  EXPECT_EQ(p.counters().recovery_resets, 0u);
  EXPECT_LT((p.state().head<2>() - test::figureEight(19.9)).norm(), 0.05);
}

// With score_smoothing the maps read each anchor's smoothed score: a constant score s
// gives an effective score that converges to s (clipped at score_saturation), and a single
// isolated high score below saturation barely moves it.
TEST(Pipeline, SmoothedScoreFollowsAPersistentScoreAndIgnoresASingleSpike)
{
  Config cfg = test::testConfig();
  cfg.params.mapping.score_smoothing = 1.0;
  NoveltyPipeline p = makePipeline(cfg);
  std::mt19937 rng(2);
  for (double t = 0.0; t < 10.0; t += 0.1)
  {
    const auto& out = p.process(t, test::rangesAt(cfg, test::figureEight(t), rng, 0.01));
    if (t > 3.0 && out.outcome == MessageOutcome::kUpdated)
      for (const RangeOutcome& r : out.ranges)
      {
        ASSERT_LE(r.effective_score, std::max(cfg.params.mapping.score_saturation, r.score) + 1e-12);
        ASSERT_DOUBLE_EQ(r.variance, varianceFromScore(cfg.params.mapping, r.effective_score));
      }
  }
  // The smoothed score of a nominal anchor is less spread than its single scores.
  std::vector<double> single, smooth;
  for (double t = 10.0; t < 30.0; t += 0.1)
  {
    const auto& out = p.process(t, test::rangesAt(cfg, test::figureEight(t), rng, 0.01));
    single.push_back(out.ranges[0].score);
    smooth.push_back(out.ranges[0].effective_score);
  }
  auto spread = [](std::vector<double> v) {
    double m = 0.0, s = 0.0;
    for (double x : v) m += x / v.size();
    for (double x : v) s += (x - m) * (x - m) / v.size();
    return std::sqrt(s);
  };
  EXPECT_LT(spread(smooth), 0.7 * spread(single));
}

namespace
{
/// Share of estimates whose position error lies inside their own 95 % ellipse.
struct Consistency
{
  int inside = 0, total = 0;
  void add(const PipelineOutput& out, const Eigen::Vector2d& truth)
  {
    const Eigen::Vector2d e = out.state.head<2>() - truth;
    inside += e.dot(out.covariance.topLeftCorner<2, 2>().inverse() * e) <= 5.991;
    ++total;
  }
  double share() const { return static_cast<double>(inside) / total; }
};
}  // namespace

// covariance_scaling: for 10 s the ranges are three times noisier (6 cm) than their variance
// says (2 cm): the filter's own covariance is too small by about that factor squared, and
// the recent mean NIS estimates it, so the reported covariance contains the error again.
// The estimate itself is the same with and without the scaling; back in nominal noise the
// scale is exactly 1 again, and a single gross outlier raises it by little (each NIS is
// clipped at 25).
TEST(Pipeline, CovarianceScalingWidensTheReportedCovarianceWhenRangesDisagree)
{
  Config scaled_cfg = defaultsConfig(FilterMode::kStatic);
  scaled_cfg.params.static_variance = 0.02 * 0.02;
  scaled_cfg.params.covariance_scaling = 2.0;
  Config plain_cfg = scaled_cfg;
  plain_cfg.params.covariance_scaling = 0.0;
  NoveltyPipeline scaled = makePipeline(scaled_cfg), plain = makePipeline(plain_cfg);
  std::mt19937 rng(21);
  Consistency with, without;
  std::vector<double> noisy_scales;
  double los_scale = 0.0, outlier_scale = 0.0;
  for (double t = 0.0; t < 40.0; t += 0.1)
  {
    const bool noisy = t > 10.0 && t < 20.0;
    auto ranges = test::rangesAt(scaled_cfg, test::figureEight(t), rng, noisy ? 0.06 : 0.02);
    if (std::abs(t - 35.0) < 0.05)
      ranges[4].range += 5.0;
    const PipelineOutput& a = scaled.process(t, ranges);
    const PipelineOutput& b = plain.process(t, ranges);
    ASSERT_LT((a.state - b.state).cwiseAbs().maxCoeff(), 1e-12);
    ASSERT_GE(a.covariance_scale, 1.0);
    ASSERT_EQ(b.covariance_scale, 1.0);
    ASSERT_LT((a.covariance - b.covariance * a.covariance_scale).cwiseAbs().maxCoeff(), 1e-15);
    ASSERT_LT((scaled.covariance() - a.covariance).cwiseAbs().maxCoeff(), 1e-15);
    if (noisy && t > 14.0)
    {
      with.add(a, test::figureEight(t));
      without.add(b, test::figureEight(t));
      noisy_scales.push_back(a.covariance_scale);
    }
    if (std::abs(t - 34.0) < 0.05)
      los_scale = a.covariance_scale;
    if (t > 35.0 && t < 37.0)
      outlier_scale = std::max(outlier_scale, a.covariance_scale);
  }
  std::sort(noisy_scales.begin(), noisy_scales.end());
  const double median_scale = noisy_scales[noisy_scales.size() / 2];
  EXPECT_LT(without.share(), 0.7) << "the test needs a filter that is overconfident without the scaling";
  EXPECT_GT(with.share(), 0.9);
  EXPECT_GT(median_scale, 4.0);  // at most (6 / 2)^2 = 9: S also holds H P H^T
  EXPECT_LT(median_scale, 12.0);
  EXPECT_EQ(los_scale, 1.0);
  EXPECT_LT(outlier_scale, 1.5);
}

// score_sharing: with the single scores (no smoothing), each anchor's effective score is
// max(s_i, max_j c_ij^2 s_j), c_ij the correlation of the single-fault tests of anchors i
// and j at the predicted position (computed here from the geometry on its own), blended
// by the weight; 0 leaves each anchor its own score.
TEST(Pipeline, ScoreSharingGivesEachAnchorTheScoresOfAnchorsConfoundedWithIt)
{
  for (double weight : {0.0, 0.5, 1.0})
  {
    Config cfg = test::testConfig();
    cfg.params.mapping.score_smoothing = 0.0;
    cfg.params.mapping.score_sharing = weight;
    NoveltyPipeline p = makePipeline(cfg);
    std::mt19937 rng(4);
    for (double t = 0.0; t < 3.0; t += 0.1)
      p.process(t, test::rangesAt(cfg, test::figureEight(t), rng, 0.02));
    auto ranges = test::rangesAt(cfg, test::figureEight(3.0), rng, 0.02);
    ranges[2].range += 2.0;  // one blocked anchor: scores on it and on others
    const Eigen::Vector2d predicted = p.state().head<2>() + 0.1 * p.state().tail<2>();
    const PipelineOutput& out = p.process(3.0, ranges);
    const std::size_t n = cfg.anchors.size();
    Eigen::MatrixX2d H(n, 2);
    for (std::size_t a = 0; a < n; ++a)
    {
      const Eigen::Vector3d d = Eigen::Vector3d(predicted.x(), predicted.y(), cfg.params.ekf.tag_height) -
                                cfg.anchors[a].position;
      H.row(static_cast<Eigen::Index>(a)) = d.head<2>().transpose() / d.norm();
    }
    const Eigen::MatrixXd R = Eigen::MatrixXd::Identity(n, n) - H * (H.transpose() * H).inverse() * H.transpose();
    bool any_raised = false;
    for (std::size_t i = 0; i < n; ++i)
    {
      double shared = out.ranges[i].score;
      for (std::size_t j = 0; j < n; ++j)
        if (j != i)
          shared = std::max(shared, R(i, j) * R(i, j) / (R(i, i) * R(j, j)) * out.ranges[j].score);
      const double expected = out.ranges[i].score + weight * (shared - out.ranges[i].score);
      EXPECT_NEAR(out.ranges[i].effective_score, expected, 1e-9) << "anchor " << i << ", weight " << weight;
      any_raised |= out.ranges[i].effective_score > out.ranges[i].score + 1e-6;
    }
    EXPECT_EQ(any_raised, weight > 0.0);
  }
}

// The innovation agreement's memory (agreement_memory) and score_sharing decide how far a
// novelty variance is raised, so they must leave the static mode (the baselines the
// evaluation compares with) exactly as it is, and change the novelty mode's estimate when a
// blocked anchor's ranges are 0.4 m long for 3 s.
TEST(Pipeline, AgreementMemoryAndScoreSharingChangeOnlyTheNoveltyModes)
{
  for (FilterMode mode : {FilterMode::kStatic, FilterMode::kNoveltyFull})
  {
    Config on_cfg = defaultsConfig(mode);
    on_cfg.params.agreement_memory = 1.0;
    on_cfg.params.mapping.score_sharing = 1.0;
    Config off_cfg = on_cfg;
    off_cfg.params.agreement_memory = 0.0;
    off_cfg.params.mapping.score_sharing = 0.0;
    NoveltyPipeline on = makePipeline(on_cfg), off = makePipeline(off_cfg);
    std::mt19937 rng(17);
    double largest_difference = 0.0;
    for (double t = 0.0; t < 10.0; t += 0.1)
    {
      auto ranges = test::rangesAt(on_cfg, test::figureEight(t), rng, 0.02);
      if (t > 4.0 && t < 7.0)
        ranges[2].range += 0.4;
      largest_difference =
          std::max(largest_difference, (on.process(t, ranges).state - off.process(t, ranges).state).norm());
    }
    if (mode == FilterMode::kStatic)
      EXPECT_EQ(largest_difference, 0.0);
    else
      EXPECT_GT(largest_difference, 1e-4);
  }
}

// Poles in a pipeline: the first fix is held back (counted) instead of published
// as certain on the wrong side; anchors around the robot initialise at once.
TEST(Pipeline, AnAmbiguousFirstFixIsHeldBackAndCounted)
{
  Config cfg = test::testConfig();
  cfg.params.mode = FilterMode::kStatic;
  // Nearly collinear in plan (exactly collinear anchors are refused at start-up).
  cfg.anchors = {{"P0", {0, 0, 0.5}}, {"P1", {0, 0.2, 2.0}}, {"P2", {2, 0, 0.5}}, {"P3", {2, 0.2, 2.0}}};
  cfg.model.clear();  // static mode: the test model is for other anchors
  NoveltyPipeline p = makePipeline(cfg);
  const Eigen::Vector3d tag(6.0, 5.0, cfg.params.ekf.tag_height);
  std::vector<RangeInput> ranges;
  for (const Anchor& a : cfg.anchors)
    ranges.push_back({a.id, (tag - a.position).norm()});
  for (int k = 0; k < 5; ++k)
  {
    const PipelineOutput& out = p.process(0.1 * k, ranges);
    EXPECT_EQ(out.outcome, MessageOutcome::kAwaitingInitialisation) << k;
    EXPECT_FALSE(out.initialised);
  }
  EXPECT_EQ(p.counters().ambiguous_fixes, 5u);
  EXPECT_EQ(p.counters().initialisations, 0u);
  Tracking around(FilterMode::kStatic, 1.0);
  EXPECT_EQ(around.pipeline.counters().ambiguous_fixes, 0u);
  EXPECT_EQ(around.pipeline.counters().initialisations, 1u);
}

// The consistency check (consistency_threshold, consistency_window): one anchor's ranges
// biased by 5 sigma for 30 s (an NLoS path no score sees, static mode) pull the estimate
// far less than without the check, the check raises that anchor's variance for most of
// the episode and hardly ever another's, lets the anchor back once its ranges are right
// again, and a single 10-sigma outlier on a consistent anchor raises next to nothing.
TEST(Pipeline, ConsistencyCheckDeweightsAnAnchorWhoseRangesStayBiased)
{
  struct Run
  {
    double rms_during = 0.0;
    std::uint64_t inconsistent_during = 0, inconsistent_after = 0, inconsistent_outlier = 0;
    std::vector<AnchorStatistics> anchors;
  };
  auto run = [](double threshold) {
    Config cfg = defaultsConfig(FilterMode::kStatic);
    cfg.params.static_variance = 0.01;  // the ranges' true noise: 0.1 m
    cfg.params.ekf.consistency_threshold = threshold;
    cfg.params.consistency_window = 20.0;
    NoveltyPipeline p = makePipeline(cfg);
    std::mt19937 rng(11);
    Run r;
    double sum = 0.0;
    int n = 0;
    for (double t = 0.0; t < 60.0; t += 0.1)
    {
      auto ranges = test::rangesAt(cfg, test::figureEight(t), rng, 0.1);
      const bool biased = t > 10.0 && t < 40.0;
      if (biased)
        ranges[2].range += 0.5;
      const bool outlier = std::abs(t - 55.0) < 0.05;
      if (outlier)
        ranges[4].range += 1.0;
      const PipelineOutput& out = p.process(t, ranges);
      if (t > 15.0 && t < 40.0)
      {
        sum += (out.state.head<2>() - test::figureEight(t)).squaredNorm();
        ++n;
        r.inconsistent_during += out.ranges[2].inconsistent;
      }
      if (t > 47.0 && t < 54.0)
        r.inconsistent_after += out.ranges[2].inconsistent;
      if (t > 55.0)
        r.inconsistent_outlier += out.ranges[4].inconsistent;
    }
    r.rms_during = std::sqrt(sum / n);
    r.anchors = p.anchorStatistics();
    return r;
  };
  const Run on = run(3.0), off = run(0.0);
  EXPECT_LT(on.rms_during, 0.6 * off.rms_during) << on.rms_during << " vs " << off.rms_during;  // 7 vs 13 cm
  EXPECT_GT(on.inconsistent_during, 200u);  // of 250 ranges
  EXPECT_EQ(off.anchors[2].inconsistent, 0u);
  for (std::size_t a : {0u, 1u, 3u, 4u, 5u})
    EXPECT_LT(on.anchors[a].inconsistent, 30u) << "anchor " << a;  // of 600 ranges
  EXPECT_EQ(on.inconsistent_after, 0u);
  // One 10-sigma outlier (clipped at 25) lifts a consistent anchor's mean from 1 to
  // 1 + 24 x 2 / 21 = 3.29: just over the threshold for two ranges, a raise of 0.3 S.
  EXPECT_LE(on.inconsistent_outlier, 2u);
}

TEST(Pipeline, AnAbsentAnchorsAutoencoderInputIsTheRangeItsErrorModelWouldReport)
{
  // Every anchor's ranges carry its calibrated offset and scale error. A message with one
  // range gets, for the others, the ranges they would report (through the same model), so
  // that the reconstruction and the score of that one range are those it gets with every
  // range present: how a driver groups its ranges does not change a nominal score.
  const std::vector<double> offsets = {0.25, -0.1, 0.15, 0.3, 0.2, -0.05};
  const std::vector<double> scales = {0.02, -0.01, 0.03, 0.0, 0.015, 0.025};
  Config cfg = test::testConfig();
  cfg.params.mode = FilterMode::kNoveltyFull;
  cfg.params.mapping.bias_offset = 0.0;
  cfg.params.mapping.bias_slope = 0.0;
  cfg.params.anchor_bias = offsets;
  cfg.params.anchor_scale = scales;
  NoveltyPipeline p = makePipeline(cfg);
  std::mt19937 rng(3);
  const auto reported = [&](double t) {
    auto ranges = test::rangesAt(cfg, test::figureEight(t), rng, 0.0);
    for (std::size_t i = 0; i < ranges.size(); ++i)
      ranges[i].range = (1.0 + scales[i]) * ranges[i].range + offsets[i];
    return ranges;
  };
  double t = 0.0;
  for (; t < 10.0; t += 0.1)
    p.process(t, reported(t));
  const std::vector<RangeInput> all = reported(t);
  const PipelineOutput together = p.process(t, all);
  for (std::size_t i = 0; i < all.size(); ++i)
  {
    SCOPED_TRACE(all[i].anchor_id);
    const PipelineOutput alone = p.process(t, {all[i]});  // same stamp: the same predicted state
    ASSERT_EQ(alone.ranges.size(), 1u);
    EXPECT_NEAR(alone.ranges[0].reconstructed, together.ranges[i].reconstructed, 2e-3);
    EXPECT_NEAR(alone.ranges[0].score, together.ranges[i].score, 0.1 * together.ranges[i].score + 1e-4);
  }
}
