#include "uwb_novelty_ekf/pipeline/pipeline.h"
#include "uwb_novelty_ekf/filters/range_ekf.h"
#include "uwb_novelty_ekf/errors.h"

#include "test_helpers.h"

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include <limits>
#include <random>

using namespace uwb_novelty_ekf;

namespace
{
const std::vector<Eigen::Vector3d>& kAnchors = test::kFilterTestAnchors;
EkfParams params(double gate = 0.0, double robust = 0.0) { return test::filterTestParams(gate, robust); }
using test::trueRange;
}  // namespace

// 60 s of a figure-8 at 10 Hz, 6 anchors, 5 cm Gaussian range noise, starting 1 m off.
TEST(RangeEkf, ConvergesOnASyntheticTrajectoryToWithinTheNoiseLevel)
{
  constexpr double kSigma = 0.05;
  RangeEkf ekf(params());
  Eigen::Matrix4d P0 = Eigen::Matrix4d::Identity();
  ekf.reset(Eigen::Vector4d(test::figureEight(0).x() + 0.8, test::figureEight(0).y() - 0.6, 0, 0), P0);
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, kSigma);
  double sum_sq = 0.0;
  int n = 0;
  for (int k = 1; k <= 600; ++k)
  {
    const double t = 0.1 * k;
    const Eigen::Vector2d truth = test::figureEight(t);
    ekf.beginEpoch(0.1);
    for (const auto& a : kAnchors)
      ASSERT_TRUE(ekf.update(a, trueRange(truth, a) + noise(rng), kSigma * kSigma).applied);
    if (t > 5.0)  // after convergence
    {
      sum_sq += (ekf.state().head<2>() - truth).squaredNorm();
      ++n;
    }
  }
  const double rmse = std::sqrt(sum_sq / n);
  // Tolerance: the position RMSE stays below the range noise itself (6 anchors average it
  // down; the constant-velocity model lags a little in the turns).
  EXPECT_LT(rmse, kSigma) << "position RMSE " << rmse << " m";
  const Eigen::Matrix4d P = ekf.covariance();
  EXPECT_LT(std::sqrt(P(0, 0) + P(1, 1)), kSigma);
  EXPECT_TRUE((P - P.transpose()).cwiseAbs().maxCoeff() == 0.0);
  EXPECT_EQ(P.llt().info(), Eigen::Success);
}

TEST(RangeEkf, GatesAFiveMetreOutlierAndKeepsTheState)
{
  RangeEkf ekf(params(/*gate=*/9.0));
  const Eigen::Vector2d truth(2.0, 1.0);
  ekf.reset(Eigen::Vector4d(truth.x(), truth.y(), 0, 0), Eigen::Matrix4d::Identity() * 0.01);
  ekf.beginEpoch(0.1);
  const Eigen::Vector4d before = ekf.state();
  const RangeUpdate u = ekf.update(kAnchors[2], trueRange(truth, kAnchors[2]) + 5.0, 0.01);
  EXPECT_FALSE(u.applied);
  EXPECT_GT(u.nis, 100.0);
  EXPECT_NEAR(u.innovation, 5.0, 1e-9);
  ekf.predictOnly();
  EXPECT_LT((ekf.state() - before).norm(), 1e-12);
  // A consistent range right after passes the same gate.
  EXPECT_TRUE(ekf.update(kAnchors[2], trueRange(truth, kAnchors[2]) + 0.05, 0.01).applied);
}

TEST(RangeEkf, WithoutGateTheOutlierIsApplied)
{
  RangeEkf ekf(params(/*gate=*/0.0));
  ekf.reset(Eigen::Vector4d(2.0, 1.0, 0, 0), Eigen::Matrix4d::Identity() * 0.01);
  ekf.beginEpoch(0.1);
  EXPECT_TRUE(ekf.update(kAnchors[2], trueRange({2.0, 1.0}, kAnchors[2]) + 5.0, 0.01).applied);
}

// Sequential scalar updates (one MRPT iteration per range) against a batch EKF update with
// a diagonal R, written out with Eigen.
// Sequential scalar updates (one MRPT iteration per range) against a batch EKF update with
// a diagonal R, written out with Eigen.
TEST(RangeEkf, SequentialUpdatesEqualOneBatchUpdate)
{
  const EkfParams p = params();
  const Eigen::Vector4d x0(2.3, 1.1, 0.4, -0.2);
  const Eigen::Matrix4d P0 = test::filterTestCovariance();
  const double dt = 0.1;
  const std::vector<double> z = {2.95, 2.35, 3.80, 4.35, 3.10, 2.70};
  const std::vector<double> var = {0.001, 0.01, 0.05, 0.002, 0.1, 0.02};

  RangeEkf ekf(p);
  ekf.reset(x0, P0);
  ekf.beginEpoch(dt);
  for (std::size_t i = 0; i < kAnchors.size(); ++i)
    ASSERT_TRUE(ekf.update(kAnchors[i], z[i], var[i]).applied);

  // Reference: predict, then the batch EKF update.
  Eigen::Matrix4d F = Eigen::Matrix4d::Identity();
  F(0, 2) = F(1, 3) = dt;
  const double q = p.accel_noise_density;
  Eigen::Matrix4d Q = Eigen::Matrix4d::Zero();
  for (int axis = 0; axis < 2; ++axis)
  {
    Q(axis, axis) = q * dt * dt * dt / 3;
    Q(axis, axis + 2) = Q(axis + 2, axis) = q * dt * dt / 2;
    Q(axis + 2, axis + 2) = q * dt;
  }
  const Eigen::Vector4d xp = F * x0;
  const Eigen::Matrix4d Pp = F * P0 * F.transpose() + Q;
  const int m = static_cast<int>(kAnchors.size());
  Eigen::MatrixXd H(m, 4);
  Eigen::VectorXd y(m);
  Eigen::MatrixXd R = Eigen::MatrixXd::Zero(m, m);
  for (int i = 0; i < m; ++i)
  {
    const Eigen::Vector3d d(xp.x() - kAnchors[i].x(), xp.y() - kAnchors[i].y(), p.tag_height - kAnchors[i].z());
    H.row(i) << d.x() / d.norm(), d.y() / d.norm(), 0, 0;
    y(i) = z[i] - d.norm();
    R(i, i) = var[i];
  }
  const Eigen::MatrixXd S = H * Pp * H.transpose() + R;
  const Eigen::MatrixXd K = Pp * H.transpose() * S.inverse();
  const Eigen::Vector4d x_ref = xp + K * y;
  Eigen::Matrix4d P_ref = (Eigen::Matrix4d::Identity() - K * H) * Pp;
  P_ref = 0.5 * (P_ref + P_ref.transpose()).eval();

  EXPECT_LT((ekf.state() - x_ref).cwiseAbs().maxCoeff(), 1e-9) << ekf.state().transpose() << "\n" << x_ref.transpose();
  EXPECT_LT((ekf.covariance() - P_ref).cwiseAbs().maxCoeff(), 1e-9);
  // And the update moved the state (the test is not vacuous).
  EXPECT_GT((x_ref - xp).norm(), 0.05);
}

TEST(RangeEkf, PredictOnlyGrowsTheCovarianceAndMovesWithTheVelocity)
{
  RangeEkf ekf(params());
  ekf.reset(Eigen::Vector4d(1, 1, 0.5, -0.5), Eigen::Matrix4d::Identity() * 0.01);
  ekf.beginEpoch(2.0);
  ekf.predictOnly();
  EXPECT_NEAR(ekf.state().x(), 2.0, 1e-12);
  EXPECT_NEAR(ekf.state().y(), 0.0, 1e-12);
  // 0.01 + dt^2 * 0.01 + q dt^3 / 3
  EXPECT_NEAR(ekf.covariance()(0, 0), 0.01 + 4 * 0.01 + 0.5 * 8 / 3, 1e-12);
}

TEST(RangeEkf, ResetRepairsANonPositiveDefiniteCovariance)
{
  RangeEkf ekf(params());
  Eigen::Matrix4d bad = Eigen::Matrix4d::Identity();
  bad(0, 1) = bad(1, 0) = 2.0;  // indefinite
  ekf.reset(Eigen::Vector4d::Zero(), bad);
  EXPECT_EQ(ekf.covariance().llt().info(), Eigen::Success);
}

// Huber weighting: a 4 m outlier on a converged filter. Without it the estimate is pulled
// by decimetres; with k = 2 the correction equals that of a 2-sigma innovation: bounded by
// k * sqrt(S) * |K| (here a few millimetres), and the range is reported down-weighted with
// the variance that was used.
TEST(RangeEkf, RobustWeightingBoundsTheCorrectionOfAGrossOutlier)
{
  const Eigen::Vector2d truth(3.0, 1.5);
  auto converged = [&](double robust) {
    RangeEkf ekf(params(0.0, robust));
    ekf.reset(Eigen::Vector4d(truth.x(), truth.y(), 0, 0), Eigen::Matrix4d::Identity() * 0.01);
    for (int k = 0; k < 50; ++k)
    {
      ekf.beginEpoch(0.1);
      for (const auto& a : kAnchors)
        ekf.update(a, trueRange(truth, a), 0.01);
    }
    return ekf;
  };
  RangeEkf plain = converged(0.0), robust = converged(2.0);
  const Eigen::Vector3d& a = kAnchors[0];
  const double outlier = trueRange(truth, a) + 4.0;
  plain.beginEpoch(0.0);
  robust.beginEpoch(0.0);
  const Eigen::Matrix4d P = robust.covariance();
  const RangeUpdate up = plain.update(a, outlier, 0.01);
  const RangeUpdate ur = robust.update(a, outlier, 0.01);
  EXPECT_FALSE(up.down_weighted);
  EXPECT_TRUE(ur.down_weighted);
  EXPECT_TRUE(ur.applied);
  EXPECT_NEAR(ur.innovation, 4.0, 1e-6);
  const double pulled_plain = (plain.state().head<2>() - truth).norm();
  const double pulled_robust = (robust.state().head<2>() - truth).norm();
  EXPECT_GT(pulled_plain, 0.1);
  // Bound: |K| * k * sqrt(S) with the gain of the range's own variance (the largest gain).
  const Eigen::Vector3d d(truth.x() - a.x(), truth.y() - a.y(), 0.3 - a.z());
  Eigen::Matrix<double, 1, 4> H;
  H << d.x() / d.norm(), d.y() / d.norm(), 0, 0;
  const double S = (H * P * H.transpose())(0, 0) + 0.01;
  const double bound = (P * H.transpose()).head<2>().norm() / S * 2.0 * std::sqrt(S);
  EXPECT_LE(pulled_robust, bound * 1.0001);
  EXPECT_LT(pulled_robust, 0.25 * pulled_plain);
  // The variance used: S * r / k - H P H^T, with r the innovation in standard deviations.
  const double r = 4.0 / std::sqrt(S);
  EXPECT_NEAR(ur.variance, S * r / 2.0 - (S - 0.01), 1e-9);
  // The reported NIS is that of the range's own variance.
  EXPECT_NEAR(ur.nis, 16.0 / S, 1e-6 * ur.nis);
}

// Below the Huber threshold nothing changes: the update equals the plain one exactly.
TEST(RangeEkf, RobustWeightingLeavesConsistentRangesAlone)
{
  const Eigen::Vector2d truth(2.0, 1.0);
  RangeEkf plain(params(0.0, 0.0)), robust(params(0.0, 2.0));
  for (RangeEkf* e : {&plain, &robust})
    e->reset(Eigen::Vector4d(truth.x() + 0.01, truth.y(), 0, 0), Eigen::Matrix4d::Identity() * 0.01);
  for (RangeEkf* e : {&plain, &robust})
  {
    e->beginEpoch(0.1);
    for (const auto& a : kAnchors)
      EXPECT_FALSE(e->update(a, trueRange(truth, a), 0.01).down_weighted);
  }
  EXPECT_LT((plain.state() - robust.state()).norm(), 1e-12);
  EXPECT_LT((plain.covariance() - robust.covariance()).norm(), 1e-12);
}

TEST(RangeEkf, RobustThresholdIsValidated)
{
  PipelineParams p;
  p.ekf = params();
  p.ekf.robust_threshold = -1.0;
  EXPECT_THROW(p.validate(), ConfigError);
  p.ekf.robust_threshold = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(p.validate(), ConfigError);
}

// The filter runs MRPT's scalar-at-a-time update (kfEKFAlaDavison: P - S K K^T, no
// dynamic-size matrices) instead of its generic one (kfEKFNaive: K = P H^T S^-1 and
// P = (I - K H) P with dynamic-size temporaries), which the filter used before and which
// costs three times as much per range. Both, side by side over 60 s with a gate, the
// Huber weighting, gross outliers, per-range variances and epochs without ranges, give the
// same decisions, state and covariance.
TEST(RangeEkf, ScalarUpdateEqualsMrptsGenericUpdate)
{
  RangeEkf fast(params(/*gate=*/25.0, /*robust=*/1.5));
  RangeEkf generic(params(/*gate=*/25.0, /*robust=*/1.5));
  ASSERT_EQ(fast.KF_options.method, mrpt::bayes::kfEKFAlaDavison);
  generic.KF_options.method = mrpt::bayes::kfEKFNaive;
  const Eigen::Vector4d x0(test::figureEight(0).x() + 0.5, test::figureEight(0).y() - 0.4, 0, 0);
  fast.reset(x0, Eigen::Matrix4d::Identity());
  generic.reset(x0, Eigen::Matrix4d::Identity());
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 0.05);
  int gated = 0, down_weighted = 0;
  double max_state = 0.0, max_cov = 0.0;
  for (int k = 1; k <= 600; ++k)
  {
    const Eigen::Vector2d truth = test::figureEight(0.1 * k);
    fast.beginEpoch(0.1);
    generic.beginEpoch(0.1);
    if (k % 17 == 0)  // an epoch without ranges
    {
      fast.predictOnly();
      generic.predictOnly();
    }
    else
      for (std::size_t i = 0; i < kAnchors.size(); ++i)
      {
        const double outlier = (k % 23 == 0 && i == 2) ? 3.0 : (k % 11 == 0 && i == 4) ? 0.4 : 0.0;
        const double z = trueRange(truth, kAnchors[i]) + noise(rng) + outlier;
        const double var = 0.0025 * (1.0 + static_cast<double>(i));
        const RangeUpdate a = fast.update(kAnchors[i], z, var);
        const RangeUpdate b = generic.update(kAnchors[i], z, var);
        ASSERT_EQ(a.applied, b.applied) << "epoch " << k << " range " << i;
        ASSERT_EQ(a.down_weighted, b.down_weighted) << "epoch " << k << " range " << i;
        EXPECT_NEAR(a.variance, b.variance, 1e-9);
        gated += !a.applied;
        down_weighted += a.down_weighted;
      }
    max_state = std::max(max_state, (fast.state() - generic.state()).cwiseAbs().maxCoeff());
    max_cov = std::max(max_cov, (fast.covariance() - generic.covariance()).cwiseAbs().maxCoeff());
  }
  EXPECT_LT(max_state, 1e-9);
  EXPECT_LT(max_cov, 1e-9);
  // Not vacuous: outliers were gated and down-weighted on the way.
  EXPECT_GT(gated, 10);
  EXPECT_GT(down_weighted, 10);
  EXPECT_LT((fast.state().head<2>() - test::figureEight(60.0)).norm(), 0.1);
}

// The innovation agreement: a raised (novelty) variance is kept only as far as the range's
// own innovation supports it. On a converged filter, a consistent range with a raised
// variance of 0.1 m^2 gets its nominal 0.001 m^2 back; a range 0.5 m off keeps the raised
// one (its innovation supports more); half the agreement gives half the reduction; without
// a nominal variance nothing changes.
TEST(RangeEkf, InnovationAgreementKeepsARaisedVarianceOnlyWhereTheInnovationSupportsIt)
{
  const Eigen::Vector2d truth(2.0, 1.0);
  auto converged = [&](double agreement) {
    EkfParams p = params();
    p.innovation_agreement = agreement;
    RangeEkf ekf(p);
    ekf.reset(Eigen::Vector4d(truth.x(), truth.y(), 0, 0), Eigen::Matrix4d::Identity() * 1e-4);
    ekf.beginEpoch(0.1);
    return ekf;
  };
  const double nominal = 0.001, raised = 0.1, r = trueRange(truth, kAnchors[2]);
  {
    RangeEkf ekf = converged(1.0);
    EXPECT_NEAR(ekf.update(kAnchors[2], r + 0.002, raised, nominal).variance, nominal, 1e-12);
  }
  {
    RangeEkf ekf = converged(1.0);
    EXPECT_NEAR(ekf.update(kAnchors[2], r + 0.5, raised, nominal).variance, raised, 1e-12);
  }
  {
    RangeEkf ekf = converged(0.5);
    EXPECT_NEAR(ekf.update(kAnchors[2], r + 0.002, raised, nominal).variance, 0.5 * (raised + nominal), 1e-12);
  }
  {
    RangeEkf ekf = converged(1.0);
    EXPECT_NEAR(ekf.update(kAnchors[2], r + 0.002, raised).variance, raised, 1e-12);
  }
  {
    RangeEkf ekf = converged(0.0);  // off: the default
    EXPECT_NEAR(ekf.update(kAnchors[2], r + 0.002, raised, nominal).variance, raised, 1e-12);
  }
}

// The agreement's memory: update() compares the raised variance with the anchor's running
// mean of its innovation excess (innovation^2 - S_nominal), moved towards this range's by
// the weight, instead of this range's alone. A range 0.5 m off on an anchor whose recent
// innovations agreed (memory 0) gets nominal + weight * excess, not the raised variance;
// one whose innovations have been off for a while (memory 0.2 m^2) keeps the raised one;
// a NaN range leaves the memory as it was.
TEST(RangeEkf, InnovationAgreementWithAMemoryReadsTheAnchorsRecentInnovations)
{
  const Eigen::Vector2d truth(2.0, 1.0);
  auto converged = [&] {
    EkfParams p = params();
    p.innovation_agreement = 1.0;
    RangeEkf ekf(p);
    ekf.reset(Eigen::Vector4d(truth.x(), truth.y(), 0, 0), Eigen::Matrix4d::Identity() * 1e-4);
    ekf.beginEpoch(0.1);
    return ekf;
  };
  const double nominal = 0.001, raised = 0.1, weight = 0.1, r = trueRange(truth, kAnchors[2]);
  {
    RangeEkf ekf = converged();
    double memory = 0.0;
    const RangeUpdate u = ekf.update(kAnchors[2], r + 0.5, raised, nominal, {&memory, weight});
    EXPECT_NEAR(u.variance, nominal + memory, 1e-12);
    EXPECT_GT(memory, weight * (0.25 - 0.01));  // S_nominal < 0.01 m^2 on this converged filter
    EXPECT_LT(memory, weight * 0.25);
    RangeEkf without = converged();
    EXPECT_NEAR(without.update(kAnchors[2], r + 0.5, raised, nominal).variance, raised, 1e-12);
  }
  {
    RangeEkf ekf = converged();
    double memory = 0.2;
    EXPECT_NEAR(ekf.update(kAnchors[2], r + 0.5, raised, nominal, {&memory, weight}).variance, raised, 1e-12);
    EXPECT_GT(memory, 0.2);
    EXPECT_LT(memory, 0.25);
  }
  {
    RangeEkf ekf = converged();
    double memory = 0.05;
    ekf.update(kAnchors[2], std::numeric_limits<double>::quiet_NaN(), raised, nominal, {&memory, weight});
    EXPECT_EQ(memory, 0.05);
  }
}

// The consistency check reads the anchor's NIS at its nominal variance where it has one
// (the novelty modes) and raises the variance to nominal + (mean NIS - threshold) x S
// unless the novelty's variance is larger already, and reports the range's NIS at its
// variance before the raise; below the threshold it does nothing; a NaN innovation leaves
// the memory as it was.
TEST(RangeEkf, ConsistencyCheckRaisesTheVarianceToWhatTheAnchorsInnovationsCallFor)
{
  const Eigen::Vector2d truth(2.0, 1.0);
  auto converged = [&] {
    EkfParams p = params();
    p.consistency_threshold = 3.0;
    p.innovation_agreement = 0.0;  // the novelty's variance as given
    RangeEkf ekf(p);
    ekf.reset(Eigen::Vector4d(truth.x(), truth.y(), 0, 0), Eigen::Matrix4d::Identity() * 1e-6);
    ekf.beginEpoch(0.0);
    return ekf;
  };
  const double nominal = 0.01, r = trueRange(truth, kAnchors[2]);
  {
    RangeEkf ekf = converged();
    double nis = 10.0;
    const RangeUpdate u = ekf.update(kAnchors[2], r + 0.3, nominal, nominal, {nullptr, 1.0, &nis, 0.5});
    // this range's NIS is 0.09 / (0.01 + H P H^T) ~ 9: the memory moves half way to it
    EXPECT_NEAR(nis, 0.5 * (10.0 + 9.0), 0.1);
    EXPECT_TRUE(u.inconsistent);
    EXPECT_NEAR(u.variance, nominal + (nis - 3.0) * (nominal + 1e-6 * 2), 1e-4);
    // the reported NIS (read by the covariance scaling) is the one before the raise
    EXPECT_GT(u.nis, 8.5);
  }
  {
    RangeEkf ekf = converged();
    double nis = 10.0;
    const double raised = 1.0;  // the novelty's variance is larger than what the check calls for
    const RangeUpdate u = ekf.update(kAnchors[2], r + 0.3, raised, nominal, {nullptr, 1.0, &nis, 0.5});
    EXPECT_FALSE(u.inconsistent);
    EXPECT_NEAR(u.variance, raised, 1e-12);
  }
  {
    RangeEkf ekf = converged();
    double nis = 1.0;
    const RangeUpdate u = ekf.update(kAnchors[2], r + 0.05, nominal, nominal, {nullptr, 1.0, &nis, 0.1});
    EXPECT_FALSE(u.inconsistent);
    EXPECT_NEAR(u.variance, nominal, 1e-12);
    EXPECT_LT(nis, 1.2);
  }
  {
    RangeEkf ekf = converged();
    double nis = 5.0;
    ekf.update(kAnchors[2], std::numeric_limits<double>::quiet_NaN(), nominal, nominal, {nullptr, 1.0, &nis, 0.5});
    EXPECT_EQ(nis, 5.0);
  }
}
