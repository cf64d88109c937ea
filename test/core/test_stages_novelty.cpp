// The novelty and weighting stages on their own: the scorer (the autoencoder's input
// vector, sharing, smoothing) against the bare autoencoder, and the weighting (the maps per
// mode, the anchor offsets, the agreement's memory).
#include "uwb_novelty_ekf/pipeline/novelty_scorer.h"
#include "uwb_novelty_ekf/pipeline/range_intake.h"
#include "uwb_novelty_ekf/pipeline/range_weighting.h"

#include "uwb_novelty_ekf/errors.h"

#include "test_helpers.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

using namespace uwb_novelty_ekf;

namespace
{
const std::string kOnnx = test::dataPath("test_autoencoder.onnx");

struct Epoch
{
  std::vector<RangeOutcome> outcomes;
  std::vector<int> range_of_anchor;
  std::vector<double> truth;  // per anchor, m
};

/// Every anchor's range from `p` (+`bias_a2` on A2), validated; anchors in `skip` send none.
Epoch epochAt(const Config& cfg, const Eigen::Vector2d& p, double bias_a2 = 0.0, std::vector<std::string> skip = {})
{
  std::vector<RangeInput> ranges;
  Epoch e;
  for (const Anchor& a : cfg.anchors)
  {
    const double d = (Eigen::Vector3d(p.x(), p.y(), cfg.params.ekf.tag_height) - a.position).norm();
    e.truth.push_back(d);
    if (std::find(skip.begin(), skip.end(), a.id) == skip.end())
      ranges.push_back({a.id, d + (a.id == "A2" ? bias_a2 : 0.0)});
  }
  RangeIntake intake(cfg.anchors.size());
  intake.validate(AnchorSet(cfg.anchors), ranges, 100.0, e.outcomes);
  e.range_of_anchor = intake.rangeOfAnchor();
  return e;
}

PipelineParams paramsOf(const Config& cfg, double smoothing, double sharing)
{
  PipelineParams p = cfg.params;
  p.mapping.score_smoothing = smoothing;
  p.mapping.score_sharing = sharing;
  return p;
}
}  // namespace

TEST(NoveltyScorer, ScoresAreTheAutoencodersWithAPredictedRangeForASilentAnchor)
{
  const Config cfg = test::testConfig();
  const AnchorSet anchors(cfg.anchors);
  NoveltyScorer scorer(Autoencoder::load(kOnnx), anchors);
  Autoencoder reference = Autoencoder::load(kOnnx);
  const Eigen::Vector2d p(2.0, 1.5);
  Epoch e = epochAt(cfg, p, 0.0, {"A3"});  // A3 silent: its input is the predicted range
  int predicted_calls = 0;
  int tag_calls = 0;
  scorer.score(
      anchors, paramsOf(cfg, 0.0, 0.0), e.range_of_anchor, e.outcomes, 1.0,
      [&](std::size_t a) {
        ++predicted_calls;
        return e.truth[a];
      },
      [&] {
        ++tag_calls;
        return p;
      });
  EXPECT_EQ(tag_calls, 0);  // only sharing needs the tag
  EXPECT_EQ(predicted_calls, 1);
  std::vector<double> recon(6), scores(6);
  reference.run(e.truth.data(), recon.data(), scores.data());
  for (std::size_t a = 0; a < 6; ++a)
  {
    if (e.range_of_anchor[a] < 0)
      continue;
    const RangeOutcome& r = e.outcomes[static_cast<std::size_t>(e.range_of_anchor[a])];
    EXPECT_DOUBLE_EQ(r.score, scores[a]) << a;
    EXPECT_DOUBLE_EQ(r.reconstructed, recon[a]) << a;
    EXPECT_DOUBLE_EQ(r.effective_score, r.score) << a;  // no smoothing, no sharing
  }
  const AnchorSet others({{"A0", {0, 0, 0}}, {"A1", {5, 0, 0}}, {"A2", {0, 5, 0}}});
  EXPECT_THROW(NoveltyScorer(Autoencoder::load(kOnnx), others), ModelError);
}

TEST(NoveltyScorer, SmoothingIsARunningMeanThatLetsASaturatedScoreThrough)
{
  const Config cfg = test::testConfig();
  const AnchorSet anchors(cfg.anchors);
  NoveltyScorer scorer(Autoencoder::load(kOnnx), anchors);
  const PipelineParams params = paramsOf(cfg, 1.0, 0.0);
  const auto predicted = [](std::size_t) { return 0.0; };
  const Eigen::Vector2d p(3.0, 1.0);
  const auto tag = [&] { return p; };
  Epoch first = epochAt(cfg, p);
  scorer.score(anchors, params, first.range_of_anchor, first.outcomes, 0.0, predicted, tag);
  Epoch second = epochAt(cfg, p, 0.8);  // A2 biased: a higher score
  scorer.score(anchors, params, second.range_of_anchor, second.outcomes, 0.1, predicted, tag);
  const RangeOutcome& a2_first = first.outcomes[2];
  const RangeOutcome& a2 = second.outcomes[2];
  ASSERT_LT(a2.score, params.mapping.score_saturation);
  const double w = 1.0 - std::exp(-0.1 / 1.0);
  const double s0 = std::min(a2_first.score, params.mapping.score_saturation);
  EXPECT_NEAR(a2.effective_score, s0 + w * (a2.score - s0), 1e-12);
  EXPECT_LT(a2.effective_score, a2.score);
  // A score at or above saturation counts in full at once.
  Epoch third = epochAt(cfg, p, 6.0);
  scorer.score(anchors, params, third.range_of_anchor, third.outcomes, 0.2, predicted, tag);
  ASSERT_GE(third.outcomes[2].score, params.mapping.score_saturation);
  EXPECT_DOUBLE_EQ(third.outcomes[2].effective_score, third.outcomes[2].score);
}

TEST(NoveltyScorer, SharingGivesConfoundedAnchorsPartOfAHighScore)
{
  const Config cfg = test::testConfig();
  const AnchorSet anchors(cfg.anchors);
  NoveltyScorer plain(Autoencoder::load(kOnnx), anchors), shared(Autoencoder::load(kOnnx), anchors);
  const auto predicted = [](std::size_t) { return 0.0; };
  const Eigen::Vector2d p(3.0, 1.5);
  const auto tag = [&] { return p; };
  Epoch a = epochAt(cfg, p, 0.8), b = epochAt(cfg, p, 0.8);
  plain.score(anchors, paramsOf(cfg, 0.0, 0.0), a.range_of_anchor, a.outcomes, 0.0, predicted, tag);
  shared.score(anchors, paramsOf(cfg, 0.0, 1.0), b.range_of_anchor, b.outcomes, 0.0, predicted, tag);
  int raised = 0;
  for (std::size_t i = 0; i < 6; ++i)
  {
    EXPECT_DOUBLE_EQ(a.outcomes[i].score, b.outcomes[i].score);  // the raw scores are the network's
    EXPECT_GE(b.outcomes[i].effective_score, a.outcomes[i].effective_score - 1e-15);
    raised += b.outcomes[i].effective_score > a.outcomes[i].effective_score + 1e-6;
  }
  EXPECT_GE(raised, 1);
  EXPECT_DOUBLE_EQ(b.outcomes[2].effective_score, b.outcomes[2].score);  // the highest keeps its own
}

TEST(RangeWeighting, VarianceAndBiasPerModeWithTheAnchorOffsetOnTop)
{
  const Config cfg = test::testConfig();
  Epoch e = epochAt(cfg, Eigen::Vector2d(2.0, 1.0));
  for (RangeOutcome& r : e.outcomes)
    r.effective_score = 0.5 * (cfg.params.mapping.score_nominal + cfg.params.mapping.score_saturation);
  PipelineParams p = cfg.params;
  p.anchor_bias = {0.0, 0.1, 0.2, 0.0, 0.0, -0.1};
  p.mode = FilterMode::kStatic;
  p.static_variance = 0.04;
  p.static_bias = 0.05;
  RangeWeighting::assign(p, e.range_of_anchor, e.outcomes);
  EXPECT_DOUBLE_EQ(e.outcomes[0].variance, 0.04);
  EXPECT_DOUBLE_EQ(e.outcomes[2].bias, 0.25);
  EXPECT_DOUBLE_EQ(RangeWeighting::nominalVariance(p), 0.0);  // no agreement in static mode
  p.mode = FilterMode::kNoveltyCov;
  RangeWeighting::assign(p, e.range_of_anchor, e.outcomes);
  EXPECT_DOUBLE_EQ(e.outcomes[1].variance, varianceFromScore(p.mapping, e.outcomes[1].effective_score));
  EXPECT_DOUBLE_EQ(e.outcomes[1].bias, 0.1);
  EXPECT_GT(e.outcomes[1].variance, p.mapping.variance_min);
  p.mode = FilterMode::kNoveltyFull;
  RangeWeighting::assign(p, e.range_of_anchor, e.outcomes);
  EXPECT_DOUBLE_EQ(e.outcomes[5].bias, biasFromScore(p.mapping, e.outcomes[5].effective_score) - 0.1);
  EXPECT_DOUBLE_EQ(RangeWeighting::nominalVariance(p), p.mapping.variance_min);
}

TEST(RangeWeighting, TheMemoriesStartAtAgreesAndRestart)
{
  RangeWeighting w(3);
  PipelineParams p;
  p.agreement_memory = 0.0;
  p.consistency_window = 0.0;
  InnovationMemory none = w.memories(0, 0.0, p, 0.001);
  EXPECT_EQ(none.excess, nullptr);  // agreement_memory 0: no memory
  EXPECT_EQ(none.nis, nullptr);     // consistency_window 0: no check
  p.agreement_memory = 1.0;
  p.consistency_window = 20.0;
  EXPECT_EQ(w.memories(0, 0.0, p, 0.0).excess, nullptr);  // no nominal variance (static): no agreement
  InnovationMemory m = w.memories(1, 0.0, p, 0.001);
  ASSERT_NE(m.excess, nullptr);
  ASSERT_NE(m.nis, nullptr);
  EXPECT_DOUBLE_EQ(*m.excess, 0.0);
  EXPECT_DOUBLE_EQ(*m.nis, 1.0);  // "consistent"
  EXPECT_DOUBLE_EQ(m.excess_weight, 0.0);  // fresh memories
  EXPECT_DOUBLE_EQ(m.nis_weight, 0.0);
  *m.excess = 0.5;
  *m.nis = 4.0;
  m = w.memories(1, 0.5, p, 0.001);
  EXPECT_DOUBLE_EQ(*m.excess, 0.5);
  EXPECT_DOUBLE_EQ(*m.nis, 4.0);
  EXPECT_NEAR(m.excess_weight, 1.0 - std::exp(-0.5), 1e-15);
  EXPECT_NEAR(m.nis_weight, 2.0 / 21.0, 1e-15);  // a count: the same at any rate
  m = w.memories(1, 30.0, p, 0.001);  // a silence of more than 10 tau restarts the agreement's
  EXPECT_DOUBLE_EQ(*m.excess, 0.0);
  EXPECT_DOUBLE_EQ(*m.nis, 4.0);  // the NIS memory holds its ranges, however far apart
  m = w.memories(1, 29.0, p, 0.001);  // a clock jump restarts both
  EXPECT_DOUBLE_EQ(*m.nis, 1.0);
  *m.excess = 0.5;
  *m.nis = 4.0;
  w.restart();
  m = w.memories(1, 29.1, p, 0.001);
  EXPECT_DOUBLE_EQ(*m.excess, 0.0);
  EXPECT_DOUBLE_EQ(*m.nis, 1.0);
  EXPECT_DOUBLE_EQ(m.nis_weight, 0.0);
}
