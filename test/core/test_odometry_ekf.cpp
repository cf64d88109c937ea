#include "uwb_novelty_ekf/filters/odometry_ekf.h"
#include "uwb_novelty_ekf/errors.h"

#include "test_helpers.h"

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

using namespace uwb_novelty_ekf;

namespace
{
const std::vector<Eigen::Vector3d> kAnchors = {{0, 0, 1.5}, {6, 0, 1.6}, {6, 3, 1.5}, {0, 3, 1.7}};
constexpr double kTagHeight = 0.3;

EkfParams rangeParams()
{
  EkfParams p;
  p.tag_height = kTagHeight;
  return p;
}

// The figure-8 of the other tests, driven by a non-holonomic robot: it faces where it goes.
Eigen::Vector3d poseAt(double t)
{
  const Eigen::Vector2d p = test::figureEight(t);
  return {p.x(), p.y(), std::atan2(0.5 * std::cos(0.5 * t), 0.5 * std::cos(0.25 * t))};
}

double angleError(double a, double b)
{
  return std::abs(std::remainder(a - b, 2.0 * M_PI));
}

// The protected model functions, to compare them with numerical derivatives.
struct ExposedOdometryEkf : OdometryEkf
{
  using OdometryEkf::OdometryEkf;
  using OdometryEkf::move;
  using OdometryEkf::moveJacobian;
  using OdometryEkf::moveNoise;
  using OdometryEkf::rangeAndJacobian;
};
}  // namespace

TEST(OdometryEkf, IncrementIsTheMotionInTheFirstPosesFrame)
{
  const OdometryIncrement u = odometryIncrement(1.0, 2.0, M_PI / 2, 1.0, 3.0, M_PI / 2 + 0.1);
  EXPECT_NEAR(u.dx, 1.0, 1e-12);  // facing +y, moved +y: forward
  EXPECT_NEAR(u.dy, 0.0, 1e-12);
  EXPECT_NEAR(u.dyaw, 0.1, 1e-12);
  EXPECT_NEAR(odometryIncrement(0, 0, 3.1, 0, 0, -3.1).dyaw, 2 * M_PI - 6.2, 1e-12);  // across +-pi
}

// Without ranges the state follows the composed increments exactly, and the heading's
// variance grows by the model's terms: per radian turned and per metre driven.
TEST(OdometryEkf, PredictionComposesTheIncrementsAndGrowsTheVarianceWithTheMotion)
{
  OdometryNoise noise;
  OdometryEkf ekf(rangeParams(), noise, Eigen::Vector2d::Zero());
  const Eigen::Matrix3d P0 = Eigen::Vector3d(0.01, 0.01, 0.02).asDiagonal();
  ekf.reset(Eigen::Vector3d(1.0, 2.0, M_PI / 2), P0);
  Eigen::Vector3d expected(1.0, 2.0, M_PI / 2);
  double travel = 0.0, turn = 0.0;
  for (int k = 0; k < 40; ++k)
  {
    const OdometryIncrement u{0.05, 0.002, 0.08};
    expected = Eigen::Vector3d(expected[0] + std::cos(expected[2]) * u.dx - std::sin(expected[2]) * u.dy,
                               expected[1] + std::sin(expected[2]) * u.dx + std::cos(expected[2]) * u.dy,
                               expected[2] + u.dyaw);
    travel += std::hypot(u.dx, u.dy);
    turn += u.dyaw;
    ekf.beginEpoch(u);
    ekf.predictOnly();
  }
  EXPECT_NEAR(ekf.state()[0], expected[0], 1e-12);
  EXPECT_NEAR(ekf.state()[1], expected[1], 1e-12);
  EXPECT_LT(angleError(ekf.state()[2], expected[2]), 1e-12);
  // The heading's variance is independent of x, y: initial + both terms (+ the floors).
  EXPECT_NEAR(ekf.covariance()(2, 2),
              0.02 + noise.heading_per_turn * turn + noise.heading_per_metre * travel + 40 * noise.floor, 1e-12);
  const double position_variance = ekf.covariance().topLeftCorner<2, 2>().trace();
  EXPECT_GT(position_variance, 0.02 + noise.along * travel);
}

TEST(OdometryEkf, JacobiansMatchNumericalDerivatives)
{
  const Eigen::Vector2d offset(0.4, -0.15);
  ExposedOdometryEkf ekf(rangeParams(), OdometryNoise{}, offset);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> pos(0.5, 5.5), yaw(-M_PI, M_PI), step(-0.2, 0.2);
  constexpr double h = 1e-6;
  for (int trial = 0; trial < 20; ++trial)
  {
    const Eigen::Vector3d x(pos(rng), pos(rng) / 2, yaw(rng));
    const OdometryIncrement u{step(rng), step(rng), step(rng)};
    const Eigen::Matrix3d F = ExposedOdometryEkf::moveJacobian(x, u);
    Eigen::Matrix<double, 1, 3> H;
    const Eigen::Vector3d& anchor = kAnchors[static_cast<std::size_t>(trial) % kAnchors.size()];
    ekf.rangeAndJacobian(x, anchor, H);
    for (int i = 0; i < 3; ++i)
    {
      Eigen::Vector3d dx = Eigen::Vector3d::Zero();
      dx[i] = h;
      Eigen::Vector3d numeric = (ExposedOdometryEkf::move(x + dx, u) - ExposedOdometryEkf::move(x - dx, u)) / (2 * h);
      numeric[2] = std::remainder(numeric[2] * 2 * h, 2 * M_PI) / (2 * h);
      EXPECT_LT((numeric - F.col(i)).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial << ", column " << i;
      Eigen::Matrix<double, 1, 3> unused;
      const double dr = (ekf.rangeAndJacobian(x + dx, anchor, unused) - ekf.rangeAndJacobian(x - dx, anchor, unused)) /
                        (2 * h);
      EXPECT_NEAR(dr, H(0, i), 1e-7) << "trial " << trial << ", column " << i;
    }
    EXPECT_EQ(ekf.moveNoise(x, u).llt().info(), Eigen::Success);
  }
}

// The lever arm: the tag is offset from the base, the ranges are the tag's; with the
// heading known the filter's state is the base, not the tag (0.45 m apart here).
TEST(OdometryEkf, RangesOfAnOffsetTagLocateTheBase)
{
  const Eigen::Vector2d offset(0.4, 0.2);
  OdometryEkf ekf(rangeParams(), OdometryNoise{}, offset);
  const Eigen::Vector3d base(2.0, 1.5, 0.7);
  ekf.reset(base + Eigen::Vector3d(0.2, -0.2, 0.0), Eigen::Vector3d(0.1, 0.1, 1e-6).asDiagonal());
  const Eigen::Vector2d tag = ekf.tagPosition(base);
  EXPECT_NEAR((tag - base.head<2>()).norm(), offset.norm(), 1e-12);
  for (int epoch = 0; epoch < 30; ++epoch)
  {
    ekf.beginEpoch(OdometryIncrement{});
    for (const Eigen::Vector3d& a : kAnchors)
      ekf.update(a, (Eigen::Vector3d(tag.x(), tag.y(), kTagHeight) - a).norm(), 1e-4);
  }
  EXPECT_LT((ekf.state().head<2>() - base.head<2>()).norm(), 0.005);
  EXPECT_NEAR(ekf.predictedRange(kAnchors[1]), (Eigen::Vector3d(tag.x(), tag.y(), kTagHeight) - kAnchors[1]).norm(),
              0.005);
}

// The heading comes from the motion: a robot on the figure-8, its wheel odometry 1 %
// long and noisy, ranges from 4 anchors with 3 cm noise and no lever arm, the filter
// started 0.5 rad off with an honest 0.6 rad standard deviation. From 15 s on the heading
// is within 2 degrees rms (6 at worst), the position within the range noise, and the
// covariance holds both errors (>= 85 % inside their 95 % regions).
TEST(OdometryEkf, HeadingConvergesFromOdometryAndRanges)
{
  constexpr double kSigma = 0.03, kDt = 0.1;
  OdometryEkf ekf(rangeParams(), OdometryNoise{}, Eigen::Vector2d::Zero());
  Eigen::Vector3d start = poseAt(0.0);
  ekf.reset(Eigen::Vector3d(start[0] + 0.05, start[1] - 0.05, start[2] + 0.5),
            Eigen::Vector3d(0.01, 0.01, 0.36).asDiagonal());
  std::mt19937 rng(11);
  std::normal_distribution<double> range_noise(0.0, kSigma), odom_noise(0.0, 0.003);
  int inside = 0, heading_inside = 0, counted = 0;
  double sum_sq = 0.0, worst_heading = 0.0, heading_sum_sq = 0.0;
  for (double t = kDt; t < 60.0; t += kDt)
  {
    const Eigen::Vector3d from = poseAt(t - kDt), to = poseAt(t);
    OdometryIncrement u = odometryIncrement(from[0], from[1], from[2], to[0], to[1], to[2]);
    u.dx = 1.01 * u.dx + odom_noise(rng);
    u.dy += odom_noise(rng);
    u.dyaw += odom_noise(rng);
    ekf.beginEpoch(u);
    for (const Eigen::Vector3d& a : kAnchors)
      ekf.update(a, (Eigen::Vector3d(to[0], to[1], kTagHeight) - a).norm() + range_noise(rng), kSigma * kSigma);
    if (t < 15.0)
      continue;
    const Eigen::Vector2d e = ekf.state().head<2>() - to.head<2>();
    sum_sq += e.squaredNorm();
    inside += e.dot(ekf.covariance().topLeftCorner<2, 2>().inverse() * e) <= 5.991 ? 1 : 0;
    ++counted;
    const double heading_error = angleError(ekf.state()[2], to[2]);
    worst_heading = std::max(worst_heading, heading_error);
    heading_sum_sq += heading_error * heading_error;
    heading_inside += heading_error * heading_error <= 3.841 * ekf.covariance()(2, 2) ? 1 : 0;
  }
  std::printf("heading: rms %.2f deg, worst %.2f deg, %.0f %% inside its 95 %% interval; position rms %.1f cm, "
              "%.0f %% inside the 95 %% ellipse\n",
              std::sqrt(heading_sum_sq / counted) * 180 / M_PI, worst_heading * 180 / M_PI,
              100.0 * heading_inside / counted, 100 * std::sqrt(sum_sq / counted), 100.0 * inside / counted);
  EXPECT_LT(std::sqrt(heading_sum_sq / counted), 2.0 * M_PI / 180.0);
  EXPECT_LT(worst_heading, 6.0 * M_PI / 180.0);
  EXPECT_GE(static_cast<double>(heading_inside) / counted, 0.85);
  EXPECT_LT(std::sqrt(sum_sq / counted), kSigma);
  EXPECT_GE(static_cast<double>(inside) / counted, 0.85);
}

// The range weighting is RangeEkf's (weighRange): a 3 m outlier is gated and leaves the
// state where it was; bad noise terms are refused.
TEST(OdometryEkf, SharesTheGateAndRefusesBadNoise)
{
  EkfParams p = rangeParams();
  p.gate_threshold = 25.0;
  OdometryEkf ekf(p, OdometryNoise{}, Eigen::Vector2d::Zero());
  const Eigen::Vector3d base(2.0, 1.5, 0.0);
  ekf.reset(base, Eigen::Vector3d(1e-4, 1e-4, 1e-4).asDiagonal());
  ekf.beginEpoch(OdometryIncrement{});
  const RangeUpdate u = ekf.update(kAnchors[0], (Eigen::Vector3d(2.0, 1.5, kTagHeight) - kAnchors[0]).norm() + 3.0, 1e-3);
  EXPECT_FALSE(u.applied);
  EXPECT_LT((ekf.state() - base).norm(), 1e-12);
  OdometryNoise bad;
  bad.across = -1.0;
  EXPECT_THROW(OdometryEkf(p, bad, Eigen::Vector2d::Zero()), ConfigError);
  bad = OdometryNoise{};
  bad.heading_per_turn = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(OdometryEkf(p, bad, Eigen::Vector2d::Zero()), ConfigError);
}
