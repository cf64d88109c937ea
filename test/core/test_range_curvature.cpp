// The ranges' curvature in the reported covariance (RangeCurvature): the curved spread
// of the positions that fit the ranges, seen from far off a compact array, is inside the
// inflated 95 % ellipse about 95 % of the time and far less without it; negligible in a
// room; off, unused or old ranges add nothing; through the pipeline the estimates are
// unchanged and only the reported covariance grows.
#include "uwb_novelty_ekf/pipeline/pipeline.h"
#include "uwb_novelty_ekf/pipeline/range_curvature.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <cmath>
#include <random>

using namespace uwb_novelty_ekf;

namespace
{
// cfg/scenarios/compact_array: two masts 2 m apart, nearly collinear in plan.
AnchorSet compactArray()
{
  return AnchorSet({{"C0", {0.0, 0.0, 0.5}}, {"C1", {0.0, 0.3, 2.0}}, {"C2", {2.0, 0.0, 0.5}}, {"C3", {2.0, 0.3, 2.0}}});
}

AnchorSet room()
{
  return AnchorSet({{"A0", {0.0, 0.0, 2.0}}, {"A1", {7.0, 0.0, 2.0}}, {"A2", {7.0, 6.0, 2.0}}, {"A3", {0.0, 6.0, 2.0}}});
}

std::vector<RangeOutcome> usedRanges(std::size_t n, double variance)
{
  std::vector<RangeOutcome> r(n);
  for (RangeOutcome& o : r)
  {
    o.used = true;
    o.variance = variance;
  }
  return r;
}

std::vector<std::size_t> identity(std::size_t n)
{
  std::vector<std::size_t> a(n);
  for (std::size_t i = 0; i < n; ++i)
    a[i] = i;
  return a;
}

double nees(const Eigen::Matrix2d& P, const Eigen::Vector2d& e) { return e.dot(P.inverse() * e); }

constexpr double kTagHeight = 0.5;
constexpr double kChi2_95 = 5.991;
}  // namespace

TEST(RangeCurvature, TheInflatedEllipseHoldsTheCurvedSpreadFarFromACompactArray)
{
  const AnchorSet anchors = compactArray();
  const Eigen::Vector2d estimate(25.0, 3.0);
  // A linearised filter's covariance there: 2 m along the bearing's normal, 5 cm across.
  const Eigen::Vector2d radial = (estimate - Eigen::Vector2d(1.0, 0.15)).normalized();
  const Eigen::Vector2d tangent(-radial.y(), radial.x());
  const Eigen::Matrix2d P = 4.0 * tangent * tangent.transpose() + 0.0025 * radial * radial.transpose();
  RangeCurvature curvature;
  curvature.configure(anchors, kTagHeight, 1.0);
  curvature.record(100.0, usedRanges(anchors.size(), 0.01), identity(anchors.size()));
  const Eigen::Matrix2d added = curvature.addition(P, estimate, kTagHeight, anchors, 2.0);
  // Where the ranges put the truth: s along the long axis, then across it back onto the
  // anchors' circles (the ranges of the estimate, least squares), plus the across noise.
  auto rangeMisfit = [&](const Eigen::Vector2d& p) {
    double sum_r = 0.0;
    for (std::size_t a = 0; a < anchors.size(); ++a)
    {
      const Eigen::Vector3d at(p.x(), p.y(), kTagHeight), est(estimate.x(), estimate.y(), kTagHeight);
      sum_r += (at - anchors[a].position).norm() - (est - anchors[a].position).norm();
    }
    return sum_r / anchors.size();
  };
  std::mt19937 rng(5);
  std::normal_distribution<double> along(0.0, 2.0), across(0.0, 0.05);
  int inside_linear = 0, inside_inflated = 0;
  const int n = 20000;
  for (int i = 0; i < n; ++i)
  {
    Eigen::Vector2d p = estimate + along(rng) * tangent;
    for (int k = 0; k < 3; ++k)
      p -= rangeMisfit(p) * radial;  // the ranges' gradient is the radial direction
    const Eigen::Vector2d e = p + across(rng) * radial - estimate;
    inside_linear += nees(P, e) <= kChi2_95;
    inside_inflated += nees(P + added, e) <= kChi2_95;
  }
  EXPECT_LT(inside_linear, 0.80 * n);
  EXPECT_GT(inside_inflated, 0.93 * n);
  EXPECT_LT(inside_inflated, 0.985 * n);  // covered, not blown up
  // Across the long axis only: the long axis keeps its variance.
  EXPECT_NEAR(tangent.dot(added * tangent), 0.0, 1e-3);
  EXPECT_GT(radial.dot(added * radial), 0.02);
}

TEST(RangeCurvature, NegligibleForARoundCovarianceInARoomAndTheShortcutAgrees)
{
  const AnchorSet anchors = room();
  const Eigen::Matrix2d P = Eigen::Vector2d(4e-4, 6e-4).asDiagonal();
  const Eigen::Vector2d tag(3.0, 2.5);
  // Tag 1.8 m below the anchors: addition()'s bound applies and skips the sum.
  RangeCurvature below;
  below.configure(anchors, 0.2, 1.0);
  below.record(10.0, usedRanges(anchors.size(), 0.0014), identity(anchors.size()));
  EXPECT_EQ(below.addition(P, tag, 0.2, anchors, 2.0), Eigen::Matrix2d::Zero());
  // Told the tag is at the anchors' height, the bound cannot apply (a range could be 0):
  // the full sum, at the real height, is as negligible as the shortcut said.
  RangeCurvature full;
  full.configure(anchors, 2.0, 1.0);
  full.record(10.0, usedRanges(anchors.size(), 0.0014), identity(anchors.size()));
  const Eigen::Matrix2d added = full.addition(P, tag, 0.2, anchors, 2.0);
  EXPECT_GT(added.norm(), 0.0);
  EXPECT_LT(added.norm(), 1e-3 * 4e-4);
}

TEST(RangeCurvature, NothingWhenOffOrWithoutAUsedRangeAndOnlyTheRecentAnchorsCount)
{
  const AnchorSet anchors = compactArray();
  const Eigen::Matrix2d P = Eigen::Vector2d(0.0025, 4.0).asDiagonal();
  const Eigen::Vector2d tag(25.0, 0.15);
  RangeCurvature curvature;
  curvature.configure(anchors, kTagHeight, 1.0);
  EXPECT_EQ(curvature.addition(P, tag, kTagHeight, anchors, 2.0), Eigen::Matrix2d::Zero());  // none yet
  std::vector<RangeOutcome> unused = usedRanges(anchors.size(), 0.01);
  for (RangeOutcome& o : unused)
    o.used = false;
  curvature.record(100.0, unused, identity(anchors.size()));
  EXPECT_EQ(curvature.addition(P, tag, kTagHeight, anchors, 2.0), Eigen::Matrix2d::Zero());
  curvature.record(100.0, usedRanges(anchors.size(), 0.01), identity(anchors.size()));
  const Eigen::Matrix2d all_four = curvature.addition(P, tag, kTagHeight, anchors, 2.0);
  EXPECT_GT(all_four(0, 0), 0.01);
  EXPECT_EQ(curvature.addition(P, tag, kTagHeight, anchors, 0.0), Eigen::Matrix2d::Zero());  // off
  // C2 ranges again 1.5 s later: the other three are out of the window, only C2's circle
  // (2 m nearer, more curved) counts; the same as a history of C2 alone.
  curvature.record(101.5, usedRanges(1, 0.01), {2});
  RangeCurvature only_c2;
  only_c2.configure(anchors, kTagHeight, 1.0);
  only_c2.record(101.5, usedRanges(1, 0.01), {2});
  const Eigen::Matrix2d c2 = curvature.addition(P, tag, kTagHeight, anchors, 2.0);
  EXPECT_EQ(c2, only_c2.addition(P, tag, kTagHeight, anchors, 2.0));
  EXPECT_GT(c2(0, 0), all_four(0, 0));
}

TEST(RangeCurvature, ThePipelineReportsItWithoutChangingTheEstimates)
{
  PipelineParams with;
  with.mode = FilterMode::kStatic;
  with.static_variance = 0.01;
  with.ekf.tag_height = kTagHeight;
  PipelineParams without = with;
  without.curvature_inflation = 0.0;
  const AnchorSet anchors = compactArray();
  NoveltyPipeline a(anchors, with, std::nullopt), b(anchors, without, std::nullopt);
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, 0.1);
  double largest_ratio = 1.0;
  int compared = 0;
  for (double t = 0.0; t < 60.0; t += 0.2)
  {
    // 25 m out, across the masts' line and back (where the bearing is weakest).
    const Eigen::Vector2d p(25.0, 6.0 * std::sin(0.1 * t));
    std::vector<RangeInput> ranges;
    for (const Anchor& anchor : anchors.anchors())
      ranges.push_back({anchor.id, (Eigen::Vector3d(p.x(), p.y(), kTagHeight) - anchor.position).norm() +
                                       (t == 0.0 ? 0.0 : noise(rng))});  // a first fix from exact ranges
    const PipelineOutput& oa = a.process(1000.0 + t, ranges);
    const PipelineOutput& ob = b.process(1000.0 + t, ranges);
    ASSERT_EQ(oa.initialised, ob.initialised);
    if (!oa.initialised)
      continue;
    ++compared;
    EXPECT_EQ(oa.state, ob.state) << "at " << t;
    const Eigen::Matrix2d extra = oa.covariance.topLeftCorner<2, 2>() - ob.covariance.topLeftCorner<2, 2>();
    EXPECT_GE(Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(extra).eigenvalues().minCoeff(), -1e-12);
    EXPECT_TRUE((oa.base.covariance.topLeftCorner<2, 2>() - ob.base.covariance.topLeftCorner<2, 2>())
                    .isApprox(extra, 1e-9) || extra.norm() < 1e-15);
    const double across_b = Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(ob.covariance.topLeftCorner<2, 2>())
                                .eigenvalues()[0];
    largest_ratio = std::max(largest_ratio, 1.0 + extra.norm() / across_b);
  }
  EXPECT_GT(compared, 200);
  EXPECT_GT(largest_ratio, 2.0);  // somewhere on that path the ellipse at least doubles across
}
