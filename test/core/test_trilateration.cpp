#include "uwb_novelty_ekf/geometry/trilateration.h"
#include "uwb_novelty_ekf/errors.h"
#include "uwb_novelty_ekf/geometry/least_squares_fix.h"

#include <Eigen/LU>

#include <gtest/gtest.h>

#include <random>

using namespace uwb_novelty_ekf;

namespace
{
const std::vector<Eigen::Vector3d> kAnchors = {{0, 0, 1.5}, {6, 0, 1.6}, {6, 3, 1.5}, {0, 3, 1.7}};
constexpr double kTagHeight = 0.3;

std::vector<double> exactRanges(const Eigen::Vector2d& p)
{
  std::vector<double> r;
  for (const auto& a : kAnchors)
    r.push_back((Eigen::Vector3d(p.x(), p.y(), kTagHeight) - a).norm());
  return r;
}
}  // namespace

TEST(Trilateration, ExactRangesGiveTheExactPosition)
{
  const Eigen::Vector2d truth(4.2, 0.7);
  const auto fix = trilaterate(kAnchors, exactRanges(truth), std::vector<double>(4, 0.01), kTagHeight, {3.0, 1.5});
  ASSERT_TRUE(fix.ok);
  EXPECT_NEAR(fix.position.x(), truth.x(), 1e-9);
  EXPECT_NEAR(fix.position.y(), truth.y(), 1e-9);
  EXPECT_LT(fix.rms_residual, 1e-9);
  EXPECT_GT(fix.covariance.determinant(), 0.0);
}

TEST(Trilateration, NoisyRangesGiveAFixWithinTheNoise)
{
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.05);
  const Eigen::Vector2d truth(1.0, 2.5);
  auto r = exactRanges(truth);
  for (double& v : r)
    v += noise(rng);
  const auto fix = trilaterate(kAnchors, r, std::vector<double>(4, 0.0025), kTagHeight, {3.0, 1.5});
  ASSERT_TRUE(fix.ok);
  EXPECT_LT((fix.position - truth).norm(), 0.15);
  // The reported covariance is of the order of the noise (sigma 5 cm).
  EXPECT_GT(std::sqrt(fix.covariance.trace()), 0.02);
  EXPECT_LT(std::sqrt(fix.covariance.trace()), 0.2);
}

TEST(Trilateration, ThreeAnchorsSuffice)
{
  const std::vector<Eigen::Vector3d> three(kAnchors.begin(), kAnchors.begin() + 3);
  const Eigen::Vector2d truth(2.0, 1.0);
  auto r = exactRanges(truth);
  r.resize(3);
  const auto fix = trilaterate(three, r, {0.01, 0.01, 0.01}, kTagHeight, {4.0, 1.0});
  ASSERT_TRUE(fix.ok);
  EXPECT_NEAR((fix.position - truth).norm(), 0.0, 1e-8);
}

TEST(Trilateration, RefusesUnderdeterminedInput)
{
  EXPECT_FALSE(trilaterate({kAnchors[0], kAnchors[1]}, {1.0, 2.0}, {0.01, 0.01}, kTagHeight, {3, 1}).ok);
  EXPECT_FALSE(trilaterate(kAnchors, {1.0, 2.0, 3.0}, {0.01, 0.01, 0.01, 0.01}, kTagHeight, {3, 1}).ok);
}


// The per-epoch least-squares baseline: one anchor per message (asynchronous driver), the
// latest range of each anchor within the window, corrected by anchor_bias.
TEST(LeastSquaresFix, SolvesFromEachAnchorsLatestRangeWithItsBiasRemoved)
{
  using namespace uwb_novelty_ekf;
  const std::vector<Anchor> anchors = {{"A", {0, 0, 1}}, {"B", {5, 0, 1}}, {"C", {5, 4, 1}}, {"D", {0, 4, 1}}};
  PipelineParams params;
  params.ekf.tag_height = 0.2;
  params.anchor_bias = {0.1, 0.2, 0.0, -0.1};
  LeastSquaresFix fix(AnchorSet(anchors), params);
  const Eigen::Vector3d tag(2.0, 1.5, 0.2);
  int solved = 0;
  for (int k = 0; k < 12; ++k)
  {
    const std::size_t i = k % 4;
    const double r = (tag - anchors[i].position).norm() + params.anchor_bias[i];
    const TrilaterationResult& out = fix.process(0.1 * k, {{anchors[i].id, r}});
    EXPECT_EQ(out.ok, k >= 2) << k;
    if (k >= 3)
    {
      EXPECT_LT((out.position - tag.head<2>()).norm(), 1e-6);
      ++solved;
    }
  }
  EXPECT_EQ(solved, 9);
  // Stale ranges fall out of the window.
  EXPECT_FALSE(fix.process(100.0, {{"A", 2.0}}).ok);
  params.anchor_bias = {0.1};
  EXPECT_THROW(LeastSquaresFix(AnchorSet(anchors), params), ConfigError);
}

// With range error states the fix's covariance holds their variance too: an epoch's fix
// cannot tell a persistent error from noise (issue 30).
TEST(LeastSquaresFix, ItsCovarianceHoldsTheRangeErrorStatesVariance)
{
  using namespace uwb_novelty_ekf;
  const std::vector<Anchor> anchors = {{"A", {0, 0, 1}}, {"B", {5, 0, 1}}, {"C", {5, 4, 1}}, {"D", {0, 4, 1}}};
  const Eigen::Vector3d tag(2.0, 1.5, 0.2);
  std::vector<RangeInput> ranges;
  for (const Anchor& a : anchors)
    ranges.push_back({a.id, (tag - a.position).norm()});
  PipelineParams params;
  params.ekf.tag_height = 0.2;
  params.static_variance = 0.01;
  const Eigen::Matrix2d white = LeastSquaresFix(AnchorSet(anchors), params).process(0.0, ranges).covariance;
  params.ekf.range_error_sigma = 0.3;
  params.ekf.range_error_time_constant = 10.0;
  const TrilaterationResult with_states = LeastSquaresFix(AnchorSet(anchors), params).process(0.0, ranges);
  ASSERT_TRUE(with_states.ok);
  EXPECT_NEAR(with_states.covariance.trace() / white.trace(), (0.01 + 0.09) / 0.01, 1e-6);
}

namespace
{
std::vector<double> rangesTo(const std::vector<Eigen::Vector3d>& anchors, const Eigen::Vector3d& tag)
{
  std::vector<double> r;
  for (const Eigen::Vector3d& a : anchors)
    r.push_back((tag - a).norm());
  return r;
}
}  // namespace

// Two poles 2 m apart, an anchor at 0.5 m and one at 2 m on each: collinear in plan, so the
// tag's mirror image across the poles' line has exactly its ranges. The check finds it from
// any guess; anchors around the robot have no such twin.
TEST(Trilateration, TheCheckFindsTheMirrorOfAnchorsCollinearInPlan)
{
  const std::vector<Eigen::Vector3d> poles = {{0, 0, 0.5}, {0, 0, 2.0}, {2, 0, 0.5}, {2, 0, 2.0}};
  const Eigen::Vector3d tag(6.0, 5.0, 0.3);
  const std::vector<double> variances(4, 0.01);
  for (const Eigen::Vector2d& guess : {Eigen::Vector2d(1.0, 0.0), Eigen::Vector2d(6.0, -5.0), Eigen::Vector2d(6.0, 5.0)})
  {
    const CheckedFix c = trilaterateChecked(poles, rangesTo(poles, tag), variances, 0.3, guess);
    ASSERT_TRUE(c.best.ok);
    ASSERT_TRUE(c.alternative.has_value());
    EXPECT_LT(std::abs(std::abs(c.best.position.y()) - 5.0), 1e-3);
    EXPECT_NEAR(c.alternative->position.y(), -c.best.position.y(), 1e-3);
    EXPECT_NEAR(c.alternative->chi2, c.best.chi2, 1e-6);
  }
  const std::vector<Eigen::Vector3d> around = {{0, 0, 2}, {8, 0, 2.5}, {8, 6, 1.5}, {0, 6, 2}};
  const CheckedFix c = trilaterateChecked(around, rangesTo(around, Eigen::Vector3d(3, 2, 0.3)), variances, 0.3,
                                          Eigen::Vector2d(4, 3));
  ASSERT_TRUE(c.best.ok);
  EXPECT_LT((c.best.position - Eigen::Vector2d(3, 2)).norm(), 1e-6);
  if (c.alternative)  // another local minimum, if any, explains the ranges far worse
    EXPECT_GT(c.alternative->chi2 - c.best.chi2, 100.0);
}
