// Range error states (EkfParams::range_error_sigma): each anchor's persistent range error as
// an MRPT feature of the range filters, against a dense EKF over the augmented state, and
// through MotionModels' hand-overs.
#include "uwb_novelty_ekf/configuration/config_file.h"
#include "uwb_novelty_ekf/filters/odometry_ekf.h"
#include "uwb_novelty_ekf/filters/range_ekf.h"
#include "uwb_novelty_ekf/pipeline/initialiser.h"
#include "uwb_novelty_ekf/pipeline/motion_models.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"

#include "test_helpers.h"

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

using namespace uwb_novelty_ekf;

namespace
{
const std::vector<Eigen::Vector3d>& kAnchors = test::kFilterTestAnchors;

EkfParams params(double sigma, double tau)
{
  EkfParams p = test::filterTestParams();  // every range applied: the reference is a plain EKF
  p.innovation_agreement = 0.0;
  p.consistency_threshold = 0.0;
  p.range_error_sigma = sigma;
  p.range_error_time_constant = tau;
  return p;
}

double distance(const Eigen::Vector2d& p, const Eigen::Vector3d& a) { return test::trueRange(p, a); }

/// The test configuration in static mode (no model) with `white` m of range noise and
/// range error states of prior `sigma` m (constant errors).
Config staticWithErrorStates(double white, double sigma)
{
  Config cfg = test::testConfig();
  cfg.model.clear();
  cfg.params.mode = FilterMode::kStatic;
  cfg.params.static_variance = white * white;
  cfg.params.ekf.range_error_sigma = sigma;
  return cfg;
}

/// The ranges along test::figureEight at `t`: each anchor's constant `error` and 2 cm of
/// white noise.
std::vector<RangeInput> figureEightRanges(const Config& cfg, double t, const std::vector<double>& error,
                                          std::mt19937& rng)
{
  std::normal_distribution<double> noise(0.0, 0.02);
  std::vector<RangeInput> out;
  const Eigen::Vector2d p = test::figureEight(t);
  for (std::size_t a = 0; a < cfg.anchors.size(); ++a)
    out.push_back({cfg.anchors[a].id,
                   (Eigen::Vector3d(p.x(), p.y(), cfg.params.ekf.tag_height) - cfg.anchors[a].position).norm() +
                       error[a] + noise(rng)});
  return out;
}

/// A dense EKF over [x, y, vx, vy, e_0 .. e_5]: the reference the feature filter must equal.
struct DenseReference
{
  Eigen::VectorXd x;
  Eigen::MatrixXd P;

  void predict(double dt, const EkfParams& p)
  {
    const int n = static_cast<int>(x.size());
    Eigen::MatrixXd F = Eigen::MatrixXd::Identity(n, n), Q = Eigen::MatrixXd::Zero(n, n);
    F(0, 2) = F(1, 3) = dt;
    const double q = p.accel_noise_density;
    for (int axis = 0; axis < 2; ++axis)
    {
      Q(axis, axis) = q * dt * dt * dt / 3;
      Q(axis, axis + 2) = Q(axis + 2, axis) = q * dt * dt / 2;
      Q(axis + 2, axis + 2) = q * dt;
    }
    const double phi = std::exp(-dt / p.range_error_time_constant);
    for (int i = 4; i < n; ++i)
    {
      F(i, i) = phi;
      Q(i, i) = p.range_error_sigma * p.range_error_sigma * (1 - phi * phi);
    }
    x = F * x;
    P = F * P * F.transpose() + Q;
  }
  /// The batch update of one epoch's ranges, each linearised at the predicted state.
  void update(const std::vector<double>& z, const std::vector<double>& variance, const EkfParams& p)
  {
    const int m = static_cast<int>(z.size()), n = static_cast<int>(x.size());
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(m, n), R = Eigen::MatrixXd::Zero(m, m);
    Eigen::VectorXd y(m);
    for (int i = 0; i < m; ++i)
    {
      const Eigen::Vector3d d(x[0] - kAnchors[i].x(), x[1] - kAnchors[i].y(), p.tag_height - kAnchors[i].z());
      H(i, 0) = d.x() / d.norm();
      H(i, 1) = d.y() / d.norm();
      H(i, 4 + i) = 1.0;
      y(i) = z[i] - (d.norm() + x[4 + i]);
      R(i, i) = variance[i];
    }
    const Eigen::MatrixXd S = H * P * H.transpose() + R;
    const Eigen::MatrixXd K = P * H.transpose() * S.inverse();
    x += K * y;
    P = (Eigen::MatrixXd::Identity(n, n) - K * H) * P;
    P = (0.5 * (P + P.transpose())).eval();
  }
};
}  // namespace

// Three epochs: the errors added at their first ranges (prior sigma^2), Gauss-Markov
// predictions, ranges of different variances (novel ones raised).
TEST(RangeErrorStates, TheFeatureFilterEqualsADenseEkfOverTheAugmentedState)
{
  const EkfParams p = params(0.2, 5.0);
  const Eigen::Vector4d x0(2.3, 1.1, 0.4, -0.2);
  const Eigen::Matrix4d P0 = test::filterTestCovariance();
  RangeErrorEkf ekf(p);
  ekf.reset(x0, P0);
  DenseReference ref;
  ref.x = Eigen::VectorXd::Zero(10);
  ref.x.head<4>() = x0;
  ref.P = Eigen::MatrixXd::Zero(10, 10);
  ref.P.topLeftCorner<4, 4>() = P0;
  ref.P.bottomRightCorner<6, 6>() = Eigen::MatrixXd::Identity(6, 6) * p.range_error_sigma * p.range_error_sigma;

  const double nominal = 0.002;
  const std::vector<std::vector<double>> z = {{2.95, 2.35, 3.80, 4.35, 3.10, 2.70}, {3.05, 2.30, 3.70, 4.45, 3.00, 2.80},
                                              {3.20, 2.25, 3.60, 4.60, 2.95, 2.90}};
  const std::vector<std::vector<double>> raised = {{nominal, nominal, nominal, nominal, nominal, nominal},
                                                   {nominal, nominal, nominal, nominal, nominal, nominal},
                                                   {nominal, 0.05, nominal, nominal, 0.3, nominal}};
  const double dt[] = {0.1, 0.2, 0.1};
  for (int epoch = 0; epoch < 3; ++epoch)
  {
    ekf.beginEpoch(dt[epoch]);
    ref.predict(dt[epoch], p);
    for (std::size_t i = 0; i < kAnchors.size(); ++i)
      ASSERT_TRUE(ekf.update(kAnchors[i], z[epoch][i], raised[epoch][i], nominal, {}, i).applied);
    ref.update(z[epoch], raised[epoch], p);
    EXPECT_LT((ekf.state() - ref.x.head<4>()).cwiseAbs().maxCoeff(), 1e-9) << "epoch " << epoch;
    EXPECT_LT((ekf.covariance() - ref.P.topLeftCorner<4, 4>()).cwiseAbs().maxCoeff(), 1e-9) << "epoch " << epoch;
    for (std::size_t i = 0; i < kAnchors.size(); ++i)
    {
      const RangeErrorEstimate e = ekf.rangeError(i);
      ASSERT_TRUE(e.estimated);
      EXPECT_NEAR(e.error, ref.x[4 + i], 1e-9) << "epoch " << epoch << " anchor " << i;
      EXPECT_NEAR(e.variance, ref.P(4 + i, 4 + i), 1e-9) << "epoch " << epoch << " anchor " << i;
    }
  }
  // Not vacuous: the errors moved.
  EXPECT_GT(ref.x.tail<6>().cwiseAbs().maxCoeff(), 0.02);
  EXPECT_FALSE(ekf.rangeError(6).estimated);
}

// Without ranges an error forgets what the ranges said: its mean decays by exp(-t / tau)
// and its variance returns to sigma^2; with tau = 0 it is a constant (no decay, no noise).
TEST(RangeErrorStates, GaussMarkovPredictionReturnsToThePrior)
{
  RangeErrorEkf ekf(params(0.1, 2.0));
  ekf.reset(Eigen::Vector4d(3.0, 1.0, 0.0, 0.0), Eigen::Matrix4d::Identity() * 1e-4);
  ekf.beginEpoch(0.1);
  ekf.update(kAnchors[0], distance({3.0, 1.0}, kAnchors[0]) + 0.08, 1e-4, 0.0, {}, 0);
  const RangeErrorEstimate after = ekf.rangeError(0);
  ASSERT_GT(after.error, 0.03);
  ASSERT_LT(after.variance, 0.5 * 0.01);
  for (int k = 0; k < 20; ++k)  // 2 s = tau
  {
    ekf.beginEpoch(0.1);
    ekf.predictOnly();
  }
  EXPECT_NEAR(ekf.rangeError(0).error, after.error * std::exp(-1.0), 1e-12);
  EXPECT_NEAR(ekf.rangeError(0).variance, 0.01 + (after.variance - 0.01) * std::exp(-2.0), 1e-12);

  RangeErrorEkf constant(params(0.1, 0.0));
  constant.reset(Eigen::Vector4d(3.0, 1.0, 0.0, 0.0), Eigen::Matrix4d::Identity() * 1e-4);
  constant.beginEpoch(0.1);
  constant.update(kAnchors[0], distance({3.0, 1.0}, kAnchors[0]) + 0.08, 1e-4, 0.0, {}, 0);
  const RangeErrorEstimate c = constant.rangeError(0);
  constant.beginEpoch(100.0);
  constant.predictOnly();
  EXPECT_EQ(constant.rangeError(0).error, c.error);
  EXPECT_EQ(constant.rangeError(0).variance, c.variance);
}

// An anchor unheard for range_error_retire_after time constants leaves the state: the rest
// then evolve exactly as in a filter that keeps it (marginalisation; the ranges heard do not
// observe it and its process is its own), and heard again it comes back at its prior, close
// to the kept one (which has forgotten all but exp(-5) of what it knew). tau = 0: never.
TEST(RangeErrorStates, AnAnchorUnheardForFiveTimeConstantsLeavesTheStateAndComesBackAtItsPrior)
{
  const EkfParams p = params(0.2, 1.0);
  EkfParams keep = p;
  keep.range_error_retire_after = std::numeric_limits<double>::infinity();
  RangeErrorEkf retiring(p), kept(keep);
  const Eigen::Vector2d at(3.0, 1.0);
  for (RangeErrorEkf* f : {&retiring, &kept})
    f->reset(Eigen::Vector4d(at.x(), at.y(), 0.0, 0.0), Eigen::Matrix4d::Identity() * 0.01);
  // Anchors 1 and 4 fall silent: features in the middle of the state leave, the others
  // move to new indices.
  const auto epoch = [&](bool all) {
    for (RangeErrorEkf* f : {&retiring, &kept})
    {
      f->beginEpoch(0.1);
      for (std::size_t i = 0; i < kAnchors.size(); ++i)
        if (all || (i != 1 && i != 4))
          f->update(kAnchors[i], distance(at, kAnchors[i]) + 0.05 * static_cast<double>(i) - 0.1, 1e-3, 0.0, {}, i);
    }
  };
  for (int k = 0; k < 10; ++k)
    epoch(true);
  ASSERT_GT(std::abs(kept.rangeError(4).error), 0.01);
  for (int k = 0; k < 49; ++k)  // 4.9 s unheard: still there
    epoch(false);
  EXPECT_EQ(retiring.errorStateCount(), 6u);
  for (int k = 0; k < 2; ++k)  // past 5 s: anchors 1 and 4 leave
    epoch(false);
  EXPECT_EQ(retiring.errorStateCount(), 4u);
  EXPECT_EQ(kept.errorStateCount(), 6u);
  EXPECT_FALSE(retiring.rangeError(1).estimated);
  EXPECT_FALSE(retiring.rangeError(4).estimated);
  for (int k = 0; k < 30; ++k)
    epoch(false);
  for (RangeErrorEkf* f : {&retiring, &kept})  // an epoch without ranges after the retirement
  {
    f->beginEpoch(0.1);
    f->predictOnly();
  }
  EXPECT_LT((retiring.state() - kept.state()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((retiring.covariance() - kept.covariance()).cwiseAbs().maxCoeff(), 1e-12);
  for (std::size_t i : {0u, 2u, 3u, 5u})
  {
    EXPECT_NEAR(retiring.rangeError(i).error, kept.rangeError(i).error, 1e-12) << "anchor " << i;
    EXPECT_NEAR(retiring.rangeError(i).variance, kept.rangeError(i).variance, 1e-12) << "anchor " << i;
  }
  // Heard again: back at its prior, the kept one within exp(-5) of it.
  EXPECT_LT(std::abs(kept.rangeError(4).error), 0.01 * 0.2);
  epoch(true);
  EXPECT_EQ(retiring.errorStateCount(), 6u);
  EXPECT_NEAR(retiring.rangeError(4).error, kept.rangeError(4).error, 1e-3);
  EXPECT_LT((retiring.state() - kept.state()).head<2>().norm(), 1e-3);

  RangeErrorEkf constant(params(0.2, 0.0));  // tau = 0: a constant per anchor, never forgotten
  constant.reset(Eigen::Vector4d(at.x(), at.y(), 0.0, 0.0), Eigen::Matrix4d::Identity() * 0.01);
  constant.beginEpoch(0.1);
  for (std::size_t i = 0; i < kAnchors.size(); ++i)
    constant.update(kAnchors[i], distance(at, kAnchors[i]), 1e-3, 0.0, {}, i);
  constant.beginEpoch(1000.0);
  constant.update(kAnchors[0], distance(at, kAnchors[0]), 1e-3, 0.0, {}, 0);
  EXPECT_EQ(constant.errorStateCount(), 6u);
}

// A tag driving a circle, one anchor 0.3 m long: the error state of that anchor finds the
// offset, the others stay near 0, and the position is better than without error states.
TEST(RangeErrorStates, APersistentOffsetOfOneAnchorIsEstimatedAndStopsBiasingThePosition)
{
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.03);
  EkfParams with = params(0.5, 0.0), without = params(0.0, 0.0);
  RangeErrorEkf ekf(with);
  RangeEkf plain(without);
  const auto truth = [](double t) {
    return Eigen::Vector4d(3 + 1.5 * std::cos(0.3 * t), 1.5 + 1.5 * std::sin(0.3 * t), -0.45 * std::sin(0.3 * t),
                           0.45 * std::cos(0.3 * t));
  };
  ekf.reset(truth(0), Eigen::Matrix4d::Identity() * 0.01);
  plain.reset(truth(0), Eigen::Matrix4d::Identity() * 0.01);
  double se_with = 0, se_without = 0;
  int n = 0;
  for (int k = 1; k <= 600; ++k)  // 60 s at 10 Hz
  {
    const double t = 0.1 * k;
    const Eigen::Vector4d x = truth(t);
    ekf.beginEpoch(0.1);
    plain.beginEpoch(0.1);
    for (std::size_t i = 0; i < kAnchors.size(); ++i)
    {
      const double z = distance(x.head<2>(), kAnchors[i]) + (i == 2 ? 0.3 : 0.0) + noise(rng);
      ekf.update(kAnchors[i], z, 0.03 * 0.03, 0.0, {}, i);
      plain.update(kAnchors[i], z, 0.03 * 0.03, 0.0, {}, i);
    }
    if (t > 30)
    {
      se_with += (ekf.state().head<2>() - x.head<2>()).squaredNorm();
      se_without += (plain.state().head<2>() - x.head<2>()).squaredNorm();
      ++n;
    }
  }
  EXPECT_NEAR(ekf.rangeError(2).error, 0.3, 0.05);
  for (std::size_t i : {0u, 1u, 3u, 4u, 5u})
    EXPECT_LT(std::abs(ekf.rangeError(i).error), 0.06) << "anchor " << i;
  const double rmse_with = std::sqrt(se_with / n), rmse_without = std::sqrt(se_without / n);
  EXPECT_LT(rmse_with, 0.7 * rmse_without) << rmse_with << " vs " << rmse_without;
}

// The constant-velocity and odometry filters hand the error states to each other (engage,
// fall back, re-initialisation, an initial fix's for its anchors); a changed range error
// model forgets them; with the keys at 0 there are none.
TEST(RangeErrorStates, MotionModelsHandTheErrorStatesOverAndForgetThemOnRequest)
{
  PipelineParams pp;
  pp.ekf = params(0.2, 0.0);
  pp.motion_model = MotionModel::kOdometry;
  PipelineCounters counters;
  MotionModels motion(pp.ekf, Eigen::Vector2d(0.1, 0.0));
  motion.setParams(pp.ekf, pp.odometry_noise);
  motion.reset(Eigen::Vector4d(3.0, 1.0, 0.0, 0.0), Eigen::Matrix4d::Identity() * 0.01);
  motion.beginEpoch(0.1, std::nullopt, pp, counters);
  for (std::size_t i = 0; i < kAnchors.size(); ++i)
    motion.update(i, kAnchors[i], distance({3.0, 1.0}, kAnchors[i]) + (i == 1 ? 0.1 : 0.0), 1e-3, 0.0, {});
  const RangeErrorEstimate before = motion.rangeError(1);
  ASSERT_TRUE(before.estimated);
  ASSERT_GT(before.error, 0.01);

  OdometryPose odom;
  odom.stamp = 0.1;
  motion.engage(0.0, 0.01, odom, 0.1, counters);
  ASSERT_TRUE(motion.odometryActive());
  EXPECT_DOUBLE_EQ(motion.rangeError(1).error, before.error);
  EXPECT_DOUBLE_EQ(motion.rangeError(1).variance, before.variance);
  motion.fallBack(1.0, counters);
  EXPECT_DOUBLE_EQ(motion.rangeError(1).error, before.error);
  motion.reset(Eigen::Vector4d(3.0, 1.0, 0.0, 0.0), Eigen::Matrix4d::Identity() * 0.01);
  EXPECT_DOUBLE_EQ(motion.rangeError(1).error, before.error);
  // An initial fix's states (Initialiser::fix: every state, correlated with the new
  // position) replace them, their covariance with the position included.
  RangeErrorStates fix = motion.rangeErrorStates();
  const Eigen::Index one = std::find(fix.anchors.begin(), fix.anchors.end(), 1u) - fix.anchors.begin();
  ASSERT_LT(one, fix.mean.size());
  fix.mean[one] += 0.05;
  fix.covariance(one, one) += 0.03;
  fix.position_cross = Eigen::Matrix<double, 2, Eigen::Dynamic>::Constant(2, fix.mean.size(), -1e-4);
  motion.reset(Eigen::Vector4d(3.0, 1.0, 0.0, 0.0), Eigen::Matrix4d::Identity() * 0.01, fix);
  EXPECT_DOUBLE_EQ(motion.rangeError(1).error, before.error + 0.05);
  EXPECT_DOUBLE_EQ(motion.rangeError(1).variance, fix.covariance(one, one));
  EXPECT_LT((motion.rangeErrorStates().position_cross - fix.position_cross).norm(), 1e-12);
  motion.restartRangeErrors();
  EXPECT_FALSE(motion.rangeError(1).estimated);

  // Switched off at run time: no error states, the estimate kept.
  const Eigen::Vector4d tag = motion.tagState();
  EkfParams off = pp.ekf;
  off.range_error_sigma = 0.0;
  motion.setParams(off, pp.odometry_noise);
  EXPECT_FALSE(motion.rangeError(1).estimated);
  EXPECT_EQ(motion.tagState(), tag);
}

// The first fix is made from ranges that carry the errors the states model, so its error
// is the fix's gain times them: the states must start correlated with it, or every later
// range counts what the fix knew of the errors a second time. The test anchors around the
// tag, constant per-run errors of 0.1 m (the states' prior) and 2 cm of white noise, the
// tag standing still (nothing can then tell a common error from the position): the
// reported covariance must hold the errors' share, mean NEES 2 over the runs (measured
// 2.1; 5.0 when the states started independent of the fix). Seen from outside a compact
// array the EKF's relinearisation at each epoch's estimate takes information about the
// unobservable direction as well (doc/results.md).
TEST(RangeErrorStates, TheFirstFixStartsTheStatesCorrelatedWithItsPosition)
{
  constexpr double kWhite = 0.02;  // m
  Config cfg = staticWithErrorStates(kWhite, 0.1);
  cfg.params.covariance_scaling = 0.0;
  cfg.params.ekf.range_error_time_constant = 0.0;  // constant errors
  const Eigen::Vector3d tag(3.0, 1.5, cfg.params.ekf.tag_height);
  std::mt19937 rng(11);
  std::normal_distribution<double> unit(0.0, 1.0);
  double nees = 0.0;
  constexpr int kRuns = 200;
  for (int run = 0; run < kRuns; ++run)
  {
    NoveltyPipeline pipeline = makePipeline(cfg);
    std::vector<double> error;
    for (std::size_t a = 0; a < cfg.anchors.size(); ++a)
      error.push_back(0.1 * unit(rng));
    const PipelineOutput* out = nullptr;
    for (int k = 0; k < 20; ++k)
    {
      std::vector<RangeInput> ranges;
      for (std::size_t a = 0; a < cfg.anchors.size(); ++a)
        ranges.push_back({cfg.anchors[a].id, (tag - cfg.anchors[a].position).norm() + error[a] + kWhite * unit(rng)});
      out = &pipeline.process(0.1 * k, ranges);
    }
    ASSERT_TRUE(out->initialised);
    const Eigen::Vector2d e = out->state.head<2>() - tag.head<2>();
    nees += e.dot(out->covariance.topLeftCorner<2, 2>().inverse() * e) / kRuns;
  }
  EXPECT_GT(nees, 1.5);
  EXPECT_LT(nees, 2.6);
}

// The honest start of a compact array seen from 15 m (its variance across the bearing
// holds the states' prior) is linearisable against a range's whole nominal error, the
// white part and what its state does not know: not reset as after a gap at every epoch.
TEST(RangeErrorStates, AnHonestStartIsNotResetAsTooUncertainToLinearise)
{
  Config cfg = staticWithErrorStates(0.005, 0.1);
  cfg.anchors = {{"C0", {0, 0, 0.5}}, {"C1", {3, 0, 2.0}}, {"C2", {3, 2, 0.5}}, {"C3", {0, 2, 2.0}}};
  const Eigen::Vector3d tag(15.0, 8.0, cfg.params.ekf.tag_height);
  NoveltyPipeline pipeline = makePipeline(cfg);
  const std::vector<double> error = {0.1, -0.05, 0.08, -0.12};
  for (int k = 0; k < 20; ++k)
  {
    std::vector<RangeInput> ranges;
    for (std::size_t a = 0; a < cfg.anchors.size(); ++a)
      ranges.push_back({cfg.anchors[a].id, (tag - cfg.anchors[a].position).norm() + error[a]});
    pipeline.process(0.1 * k, ranges);
  }
  EXPECT_EQ(pipeline.counters().initialisations, 1u);
  EXPECT_EQ(pipeline.counters().gap_resets, 0u);
}

// After a gap the re-initialisation's fix uses what the states learnt of the errors (the
// ranges corrected by their means): errors that shift a fix by 0.21 m hardly move it.
TEST(RangeErrorStates, AfterAGapTheFixUsesWhatTheStatesLearnt)
{
  Config cfg = staticWithErrorStates(0.02, 0.2);
  const std::vector<double> error = {-0.15, 0.0, 0.15, 0.15, 0.0, -0.15};  // left short, right long
  std::mt19937 rng(2);
  const auto ranges = [&](double t) { return figureEightRanges(cfg, t, error, rng); };
  NoveltyPipeline pipeline = makePipeline(cfg);
  double t = 0.0;
  for (; t < 60.0; t += 0.1)
    pipeline.process(t, ranges(t));
  t += 3.0;  // silence: the prediction grows past what one linearised update can take
  const std::vector<RangeInput> after = ranges(t);
  const PipelineOutput& out = pipeline.process(t, after);
  ASSERT_EQ(pipeline.counters().gap_resets, 1u);
  ASSERT_EQ(out.outcome, MessageOutcome::kInitialised);
  // The same ranges fixed afresh, as without the states' knowledge.
  Initialiser fresh(cfg.anchors.size());
  std::vector<RangeOutcome> outcomes(after.size());
  std::vector<int> range_of_anchor;
  for (std::size_t a = 0; a < after.size(); ++a)
  {
    outcomes[a].range = after[a].range;
    range_of_anchor.push_back(static_cast<int>(a));
  }
  fresh.buffer(t, range_of_anchor, outcomes, 1.0);
  const auto fresh_fix = fresh.fix(AnchorSet(cfg.anchors), cfg.params);
  ASSERT_TRUE(fresh_fix);
  const double fresh_error = (fresh_fix->state.head<2>() - test::figureEight(t)).norm();
  const double error_after_gap = (out.state.head<2>() - test::figureEight(t)).norm();
  EXPECT_GT(fresh_error, 0.08);
  EXPECT_LT(error_after_gap, 0.3 * fresh_error) << error_after_gap << " vs " << fresh_error;
}

// Once the states know the errors, a range's nominal error is the white part and what its
// state does not know, not the states' prior (0.3 m here, which would hide it): after a
// 1.5 s gap the prediction is too uncertain for one linearised update.
TEST(RangeErrorStates, TheLinearisationCheckReadsWhatTheStatesKnow)
{
  Config cfg = staticWithErrorStates(0.02, 0.3);
  std::mt19937 rng(7);
  const std::vector<double> error = {-0.1, 0.1, -0.1, 0.1, -0.1, 0.1};
  const auto ranges = [&](double t) { return figureEightRanges(cfg, t, error, rng); };
  NoveltyPipeline pipeline = makePipeline(cfg);
  double t = 0.0;
  for (; t < 60.0; t += 0.1)
    pipeline.process(t, ranges(t));
  ASSERT_EQ(pipeline.counters().gap_resets, 0u);
  t += 1.5;  // reset from 1 s on; against the prior for every anchor only from 3 s (measured)
  pipeline.process(t, ranges(t));
  EXPECT_EQ(pipeline.counters().gap_resets, 1u);
}

// A NaN or infinite range is gated and leaves the error states as they were.
TEST(RangeErrorStates, BadRangesDoNotCorruptTheErrorStates)
{
  EkfParams p = params(0.2, 10.0);
  p.gate_threshold = 25.0;
  RangeErrorEkf ekf(p);
  ekf.reset(Eigen::Vector4d(3.0, 1.0, 0.0, 0.0), Eigen::Matrix4d::Identity() * 0.01);
  ekf.beginEpoch(0.1);
  ekf.update(kAnchors[0], distance({3.0, 1.0}, kAnchors[0]), 1e-3, 1e-3, {}, 0);
  const RangeErrorEstimate e = ekf.rangeError(0);
  for (double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()})
  {
    const RangeUpdate u = ekf.update(kAnchors[0], bad, 1e-3, 1e-3, {}, 0);
    EXPECT_FALSE(u.applied);
    EXPECT_EQ(ekf.rangeError(0).error, e.error);
    EXPECT_TRUE(std::isfinite(ekf.rangeError(0).variance));
    EXPECT_TRUE(ekf.state().allFinite());
  }
}

namespace
{
struct ExposedOdometryErrorEkf : OdometryEkfT<1, false>
{
  using OdometryEkfT<1, false>::OdometryEkfT;
  using OdometryEkfT<1, false>::move;
  using OdometryEkfT<1, false>::moveJacobian;
  using OdometryEkfT<1, false>::moveNoise;
};
}  // namespace

// The odometry filter with range error states against a dense EKF over [x, y, yaw, e_0..e_5]
// (its own motion model, Jacobian and noise; the ranges linearised at the predicted state).
TEST(RangeErrorStates, TheOdometryFeatureFilterEqualsADenseEkfOverTheAugmentedState)
{
  const EkfParams p = params(0.2, 5.0);
  const Eigen::Vector2d offset(0.3, 0.1);
  ExposedOdometryErrorEkf ekf(p, OdometryNoise{}, offset);
  const Eigen::Vector3d x0(2.3, 1.1, 0.4);
  Eigen::Matrix3d P0;
  P0 << 0.20, 0.03, 0.01, 0.03, 0.15, 0.02, 0.01, 0.02, 0.05;
  ekf.reset(x0, P0);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(9);
  x.head<3>() = x0;
  Eigen::MatrixXd P = Eigen::MatrixXd::Zero(9, 9);
  P.topLeftCorner<3, 3>() = P0;
  P.bottomRightCorner<6, 6>() = Eigen::MatrixXd::Identity(6, 6) * p.range_error_sigma * p.range_error_sigma;
  const std::vector<double> z = {2.95, 2.35, 3.80, 4.35, 3.10, 2.70};
  const OdometryIncrement u[] = {{0.05, 0.0, 0.02}, {0.08, 0.01, -0.03}};
  const double dt = 0.1;
  for (int epoch = 0; epoch < 2; ++epoch)
  {
    // Reference prediction: the pose by the motion model, the errors by Gauss-Markov.
    Eigen::MatrixXd F = Eigen::MatrixXd::Identity(9, 9), Q = Eigen::MatrixXd::Zero(9, 9);
    F.topLeftCorner<3, 3>() = ExposedOdometryErrorEkf::moveJacobian(x.head<3>(), u[epoch]);
    Q.topLeftCorner<3, 3>() = ekf.moveNoise(x.head<3>(), u[epoch]);
    const double phi = std::exp(-dt / p.range_error_time_constant);
    for (int i = 3; i < 9; ++i)
    {
      F(i, i) = phi;
      Q(i, i) = p.range_error_sigma * p.range_error_sigma * (1 - phi * phi);
    }
    x.head<3>() = ExposedOdometryErrorEkf::move(x.head<3>(), u[epoch]);
    x.tail<6>() *= phi;
    P = F * P * F.transpose() + Q;
    ekf.beginEpoch(u[epoch], dt);
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(6, 9), R = Eigen::MatrixXd::Identity(6, 6) * 0.01;
    Eigen::VectorXd y(6);
    for (int i = 0; i < 6; ++i)
    {
      ASSERT_TRUE(ekf.update(kAnchors[i], z[i] + 0.05 * epoch, 0.01, 0.0, {}, i).applied);
      const Eigen::Vector2d tag = ekf.tagPosition(x.head<3>());
      const Eigen::Vector3d d(tag.x() - kAnchors[i].x(), tag.y() - kAnchors[i].y(), p.tag_height - kAnchors[i].z());
      const Eigen::Vector2d dyaw = ekf.tagPositionYawDerivative(x.head<3>());
      H(i, 0) = d.x() / d.norm();
      H(i, 1) = d.y() / d.norm();
      H(i, 2) = (d.x() * dyaw.x() + d.y() * dyaw.y()) / d.norm();
      H(i, 3 + i) = 1.0;
      y(i) = z[i] + 0.05 * epoch - (d.norm() + x[3 + i]);
    }
    const Eigen::MatrixXd K = P * H.transpose() * (H * P * H.transpose() + R).inverse();
    x += K * y;
    P = (Eigen::MatrixXd::Identity(9, 9) - K * H) * P;
    EXPECT_LT((ekf.state() - x.head<3>()).cwiseAbs().maxCoeff(), 1e-9) << "epoch " << epoch;
    EXPECT_LT((ekf.covariance() - P.topLeftCorner<3, 3>()).cwiseAbs().maxCoeff(), 1e-9) << "epoch " << epoch;
    for (int i = 0; i < 6; ++i)
    {
      EXPECT_NEAR(ekf.rangeError(i).error, x[3 + i], 1e-9) << "epoch " << epoch << " anchor " << i;
      EXPECT_NEAR(ekf.rangeError(i).variance, P(3 + i, 3 + i), 1e-9) << "epoch " << epoch << " anchor " << i;
    }
  }
  EXPECT_GT(x.tail<6>().cwiseAbs().maxCoeff(), 0.02);
}
