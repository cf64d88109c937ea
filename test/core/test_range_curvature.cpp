// The ranges' curvature in the reported covariance (RangeCurvature): the curved spread
// of the positions that fit the ranges, seen from far off a compact array, is inside the
// inflated 95 % ellipse about 95 % of the time and far less without it; negligible in a
// room; off, unused or old ranges add nothing; through the pipeline the estimates are
// unchanged and only the reported covariance grows. The range error model's undetermined
// combinations (range_model_uncertainty): a compact array's common offset widens the
// ellipse along the line to the array by what that offset does to a fix of the ranges.
#include "uwb_novelty_ekf/pipeline/pipeline.h"
#include "uwb_novelty_ekf/pipeline/range_curvature.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <cmath>
#include <functional>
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

// Feeds two pipelines the same ranges of a tag following `path` (every 0.2 s for
// `seconds`, plus `noise(t)`), checks that they initialise together with the same
// estimates, and hands each initialised pair of outputs to `check`. Returns their number.
int sideBySide(NoveltyPipeline& a, NoveltyPipeline& b, const AnchorSet& anchors, double seconds,
               const std::function<Eigen::Vector2d(double)>& path, const std::function<double(double)>& noise,
               const std::function<void(double, const PipelineOutput&, const PipelineOutput&)>& check)
{
  int compared = 0;
  for (double t = 0.0; t < seconds; t += 0.2)
  {
    const Eigen::Vector2d p = path(t);
    std::vector<RangeInput> ranges;
    for (const Anchor& anchor : anchors.anchors())
      ranges.push_back({anchor.id, (Eigen::Vector3d(p.x(), p.y(), kTagHeight) - anchor.position).norm() + noise(t)});
    const PipelineOutput& oa = a.process(1000.0 + t, ranges);
    const PipelineOutput& ob = b.process(1000.0 + t, ranges);
    EXPECT_EQ(oa.initialised, ob.initialised) << "at " << t;
    if (!oa.initialised || !ob.initialised)
      continue;
    ++compared;
    EXPECT_EQ(oa.state, ob.state) << "at " << t;
    check(t, oa, ob);
  }
  return compared;
}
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
  // 25 m out, across the masts' line and back (where the bearing is weakest); a first fix
  // from exact ranges.
  const int compared = sideBySide(
      a, b, anchors, 60.0, [](double t) { return Eigen::Vector2d(25.0, 6.0 * std::sin(0.1 * t)); },
      [&](double t) { return t == 0.0 ? 0.0 : noise(rng); },
      [&](double, const PipelineOutput& oa, const PipelineOutput& ob) {
        const Eigen::Matrix2d extra = oa.covariance.topLeftCorner<2, 2>() - ob.covariance.topLeftCorner<2, 2>();
        EXPECT_GE(Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(extra).eigenvalues().minCoeff(), -1e-12);
        EXPECT_TRUE((oa.base.covariance.topLeftCorner<2, 2>() - ob.base.covariance.topLeftCorner<2, 2>())
                        .isApprox(extra, 1e-9) || extra.norm() < 1e-15);
        const double across_b =
            Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(ob.covariance.topLeftCorner<2, 2>()).eigenvalues()[0];
        largest_ratio = std::max(largest_ratio, 1.0 + extra.norm() / across_b);
      });
  EXPECT_GT(compared, 200);
  EXPECT_GT(largest_ratio, 2.0);  // somewhere on that path the ellipse at least doubles across
}

// A fix of the ranges (Gauss-Newton on the plane, the tag's height known) from `p`.
Eigen::Vector2d fixOf(const AnchorSet& anchors, const std::vector<double>& ranges, Eigen::Vector2d p)
{
  for (int iteration = 0; iteration < 50; ++iteration)
  {
    Eigen::Matrix2d JtJ = Eigen::Matrix2d::Zero();
    Eigen::Vector2d Jtr = Eigen::Vector2d::Zero();
    for (std::size_t a = 0; a < anchors.size(); ++a)
    {
      const Eigen::Vector3d d = Eigen::Vector3d(p.x(), p.y(), kTagHeight) - anchors[a].position;
      const Eigen::Vector2d g = d.head<2>() / d.norm();
      JtJ += g * g.transpose();
      Jtr += g * (ranges[a] - d.norm());
    }
    p += JtJ.ldlt().solve(Jtr);
  }
  return p;
}

TEST(RangeCurvature, AnUndeterminedCommonOffsetWidensTheEllipseAlongTheLineToACompactArray)
{
  const AnchorSet anchors = compactArray();
  const Eigen::Vector2d tag(25.0, 3.0);
  RangeCurvature used;
  used.configure(anchors, kTagHeight, 1.0);
  used.record(100.0, usedRanges(anchors.size(), 0.01), identity(anchors.size()));
  // One standard error of the common offset: 0.8 m on every anchor, no scale (the trainer's
  // held combination on cfg/scenarios/compact_array).
  const std::vector<double> common = {0.8, 0.8, 0.8, 0.8, 0.0, 0.0, 0.0, 0.0};
  const Eigen::Matrix2d added = used.modelUncertainty(tag, kTagHeight, anchors, common);
  // What that offset does to a fix of exact ranges: the position it moves to.
  std::vector<double> exact, offset;
  for (const Anchor& anchor : anchors.anchors())
  {
    exact.push_back((Eigen::Vector3d(tag.x(), tag.y(), kTagHeight) - anchor.position).norm());
    offset.push_back(exact.back() + 0.8);
  }
  const Eigen::Vector2d move = fixOf(anchors, offset, tag) - fixOf(anchors, exact, tag);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> axes(added);
  EXPECT_NEAR(std::sqrt(axes.eigenvalues()[1]), move.norm(), 0.05 * move.norm());
  EXPECT_GT(std::abs(axes.eigenvectors().col(1).dot(move.normalized())), std::cos(2.0 * M_PI / 180.0));
  EXPECT_LT(axes.eigenvalues()[0], 1e-9);  // one combination: one direction
  // Along the line to the array's centre, about the offset itself.
  const Eigen::Vector2d radial = (tag - Eigen::Vector2d(1.0, 0.15)).normalized();
  EXPECT_NEAR(std::sqrt(radial.dot(added * radial)), 0.8, 0.08);
  // A combination with scales: offset + scale x distance on each range.
  const std::vector<double> scaled = {0.0, 0.0, 0.0, 0.0, 0.01, 0.01, 0.01, 0.01};
  EXPECT_NEAR(std::sqrt(radial.dot(used.modelUncertainty(tag, kTagHeight, anchors, scaled) * radial)),
              0.01 * exact[0], 0.05 * 0.01 * exact[0]);
}

TEST(RangeCurvature, NoModelUncertaintyWithoutACombinationOrTwoDirectionsOfSight)
{
  const AnchorSet anchors = compactArray();
  const Eigen::Vector2d tag(25.0, 3.0);
  const std::vector<double> common = {0.8, 0.8, 0.8, 0.8, 0.0, 0.0, 0.0, 0.0};
  RangeCurvature used;
  used.configure(anchors, kTagHeight, 1.0);
  EXPECT_EQ(used.modelUncertainty(tag, kTagHeight, anchors, common), Eigen::Matrix2d::Zero());  // no range yet
  used.record(100.0, usedRanges(1, 0.01), {1});  // one anchor: one direction
  EXPECT_EQ(used.modelUncertainty(tag, kTagHeight, anchors, common), Eigen::Matrix2d::Zero());
  used.record(100.2, usedRanges(anchors.size(), 0.01), identity(anchors.size()));
  EXPECT_EQ(used.modelUncertainty(tag, kTagHeight, anchors, {}), Eigen::Matrix2d::Zero());
  EXPECT_EQ(used.modelUncertainty(tag, kTagHeight, anchors, {0.8, 0.8, 0.8}), Eigen::Matrix2d::Zero());  // not whole
  EXPECT_GT(used.modelUncertainty(tag, kTagHeight, anchors, common).trace(), 0.5);
}

TEST(RangeCurvature, ThePipelineReportsTheModelUncertaintyWithoutChangingTheEstimates)
{
  PipelineParams with;
  with.mode = FilterMode::kStatic;
  with.static_variance = 0.01;
  with.ekf.tag_height = kTagHeight;
  with.curvature_inflation = 0.0;
  PipelineParams without = with;
  with.range_model_uncertainty = {0.8, 0.8, 0.8, 0.8, 0.0, 0.0, 0.0, 0.0};
  const AnchorSet anchors = compactArray();
  NoveltyPipeline a(anchors, with, std::nullopt), b(anchors, without, std::nullopt);
  const int compared = sideBySide(
      a, b, anchors, 20.0, [](double t) { return Eigen::Vector2d(25.0, 3.0 + 0.1 * t); }, [](double) { return 0.0; },
      [](double t, const PipelineOutput& oa, const PipelineOutput& ob) {
        const Eigen::Vector2d radial = (oa.state.head<2>() - Eigen::Vector2d(1.0, 0.15)).normalized();
        const double extra = radial.dot((oa.covariance - ob.covariance).topLeftCorner<2, 2>() * radial);
        EXPECT_NEAR(std::sqrt(extra), 0.8, 0.08) << "at " << t;
      });
  EXPECT_GT(compared, 90);
}
