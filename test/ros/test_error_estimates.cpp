// The error states' outputs without a master: the ErrorEstimates message, when it is
// published, the priors read from the parameter table, and the diagnostics' WARN rule (an
// estimated error outside its prior's 99 % bound), on its own and through a pipeline whose
// anchor A2 has a moved antenna.
#include "uwb_novelty_ekf/ros/diagnostics.h"
#include "uwb_novelty_ekf/ros/error_estimates.h"

#include <diagnostic_msgs/DiagnosticStatus.h>
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <random>

using namespace uwb_novelty_ekf;
using diagnostic_msgs::DiagnosticStatus;

namespace
{
const std::vector<Anchor> kLab = {{"A0", {-0.45, -0.45, 1.45}}, {"A1", {3.0, -0.95, 2.1}}, {"A2", {6.45, -0.45, 1.6}},
                                  {"A3", {6.45, 3.45, 2.35}},   {"A4", {3.0, 3.95, 1.75}},  {"A5", {-0.45, 3.45, 1.9}}};

RangeErrorEstimate estimate(double error, double variance)
{
  RangeErrorEstimate e;
  e.estimated = true;
  e.error = error;
  e.variance = variance;
  return e;
}

std::map<std::string, std::string> values(const diagnostic_updater::DiagnosticStatusWrapper& s)
{
  std::map<std::string, std::string> out;
  for (const auto& kv : s.values)
    out[kv.key] = kv.value;
  return out;
}

diagnostic_updater::DiagnosticStatusWrapper okStatus()
{
  diagnostic_updater::DiagnosticStatusWrapper s;
  s.summary(DiagnosticStatus::OK, "ranging");
  return s;
}
}  // namespace

TEST(ErrorEstimatesMessage, EveryAnchorInOrderWithItsSdAndNaNWithoutAState)
{
  const AnchorSet anchors({kLab[0], kLab[1], kLab[2]});
  PipelineOutput out;
  out.range_errors = {estimate(0.12, 4e-4), RangeErrorEstimate{}, estimate(-0.03, 9e-4)};
  std_msgs::Header header;
  header.stamp.fromSec(1012.5);
  header.frame_id = "map";
  const ErrorEstimates m = errorEstimatesMessage(header, anchors, out);
  EXPECT_EQ(m.header.stamp, header.stamp);
  EXPECT_EQ(m.header.frame_id, "map");
  ASSERT_EQ(m.anchor_ids, (std::vector<std::string>{"A0", "A1", "A2"}));
  ASSERT_EQ(m.range_error.size(), 3u);
  ASSERT_EQ(m.range_error_sd.size(), 3u);
  ASSERT_EQ(m.range_error_estimated.size(), 3u);
  EXPECT_DOUBLE_EQ(m.range_error[0], 0.12);
  EXPECT_DOUBLE_EQ(m.range_error_sd[0], 0.02);
  EXPECT_TRUE(m.range_error_estimated[0]);
  EXPECT_FALSE(m.range_error_estimated[1]);  // not heard yet: no state
  EXPECT_TRUE(std::isnan(m.range_error[1]));
  EXPECT_TRUE(std::isnan(m.range_error_sd[1]));
  EXPECT_DOUBLE_EQ(m.range_error[2], -0.03);
  EXPECT_DOUBLE_EQ(m.range_error_sd[2], 0.03);
  // The odometry's errors are not estimated: NaN.
  EXPECT_FALSE(m.odometry_errors_estimated);
  for (double v : {m.distance_scale, m.distance_scale_sd, m.turn_scale, m.turn_scale_sd, m.heading_drift,
                   m.heading_drift_sd})
    EXPECT_TRUE(std::isnan(v));

  // Estimated, without range error states: every anchor listed, none estimated.
  out.range_errors.clear();
  out.odometry_errors.estimated = true;
  out.odometry_errors.distance_scale = 0.02;
  out.odometry_errors.distance_scale_variance = 1e-6;
  out.odometry_errors.turn_scale = -0.01;
  out.odometry_errors.turn_scale_variance = 4e-6;
  out.odometry_errors.heading_drift = 1.7e-3;
  out.odometry_errors.heading_drift_variance = 9e-8;
  const ErrorEstimates o = errorEstimatesMessage(header, anchors, out);
  EXPECT_EQ(o.anchor_ids.size(), 3u);
  EXPECT_EQ(o.range_error_estimated, (std::vector<uint8_t>{false, false, false}));
  EXPECT_TRUE(o.odometry_errors_estimated);
  EXPECT_DOUBLE_EQ(o.distance_scale, 0.02);
  EXPECT_DOUBLE_EQ(o.distance_scale_sd, 1e-3);
  EXPECT_DOUBLE_EQ(o.turn_scale, -0.01);
  EXPECT_DOUBLE_EQ(o.turn_scale_sd, 2e-3);
  EXPECT_DOUBLE_EQ(o.heading_drift, 1.7e-3);
  EXPECT_DOUBLE_EQ(o.heading_drift_sd, 3e-4);

  // A component whose prior sd is 0 is a state known exactly (0, no variance): not
  // modelled, NaN, beside the others that are.
  out.odometry_errors.heading_drift = 0.0;
  out.odometry_errors.heading_drift_variance = 0.0;
  const ErrorEstimates d = errorEstimatesMessage(header, anchors, out);
  EXPECT_TRUE(std::isnan(d.heading_drift));
  EXPECT_TRUE(std::isnan(d.heading_drift_sd));
  EXPECT_DOUBLE_EQ(d.distance_scale, 0.02);
  EXPECT_DOUBLE_EQ(d.turn_scale_sd, 2e-3);
}

TEST(ErrorEstimatesMessage, PublishedOnlyWhenTheOutputCarriesAnErrorState)
{
  PipelineOutput out;  // every key at 0: no range errors, the odometry's not estimated
  EXPECT_FALSE(hasErrorStates(out));
  out.range_errors = {RangeErrorEstimate{}, RangeErrorEstimate{}};  // modelled, no anchor heard yet
  EXPECT_TRUE(hasErrorStates(out));
  out.range_errors.clear();
  out.odometry_errors.estimated = true;
  EXPECT_TRUE(hasErrorStates(out));
}

TEST(ErrorPriors, TheParametersInForceByKeyAndNoPriorForAKeyTheTableDoesNotHave)
{
  PipelineParams p;
  EXPECT_EQ(errorPriors(p).range_error, 0.0);
  p.ekf.range_error_sigma = 0.05;
  EXPECT_EQ(errorPriors(p).range_error, 0.05);
  // The odometry's priors: their keys' values once the table has them, 0 (no check) before.
  const std::pair<const char*, double ErrorPriors::*> keys[] = {{"odometry_scale_sigma", &ErrorPriors::distance_scale},
                                                                {"odometry_turn_scale_sigma", &ErrorPriors::turn_scale},
                                                                {"odometry_drift_sigma", &ErrorPriors::heading_drift}};
  double value = 0.01;
  for (const auto& [key, field] : keys)
  {
    SCOPED_TRACE(key);
    const ScalarParameter* parameter = findScalarParameter(key);
    if (parameter)
      parameter->field(p) = value;
    EXPECT_EQ(errorPriors(p).*field, parameter ? value : 0.0);
    value *= 2.0;
  }
}

TEST(ErrorDiagnostics, TheBoundIs2576PriorSdsAndNothingWithoutAPriorOrAnEstimate)
{
  EXPECT_FALSE(outsidePriorBound(0.128, 0.05));  // 2.576 x 0.05 = 0.1288
  EXPECT_TRUE(outsidePriorBound(0.129, 0.05));
  EXPECT_TRUE(outsidePriorBound(-0.129, 0.05));
  EXPECT_FALSE(outsidePriorBound(5.0, 0.0));  // not modelled
  EXPECT_FALSE(outsidePriorBound(std::nan(""), 0.05));
}

TEST(ErrorDiagnostics, ARangeErrorOutsideItsPriorsBoundWarnsNamingTheAnchor)
{
  auto inside = okStatus();
  NodeDiagnostics::addRangeError(estimate(0.12, 4e-4), "A2", 0.05, inside);
  EXPECT_EQ(inside.level, DiagnosticStatus::OK);
  EXPECT_EQ(inside.message, "ranging");
  auto v = values(inside);
  EXPECT_DOUBLE_EQ(std::stod(v.at("range error (m)")), 0.12);
  EXPECT_DOUBLE_EQ(std::stod(v.at("range error sd (m)")), 0.02);
  EXPECT_NEAR(std::stod(v.at("range error 99 % bound (m)")), 0.1288, 1e-9);

  for (double error : {0.14, -0.14})
  {
    auto outside = okStatus();
    NodeDiagnostics::addRangeError(estimate(error, 4e-4), "A2", 0.05, outside);
    EXPECT_EQ(outside.level, DiagnosticStatus::WARN) << error;
    EXPECT_EQ(outside.message.rfind(error > 0 ? "A2: range error +0.14 m outside its prior's 99 % bound"
                                              : "A2: range error -0.14 m outside its prior's 99 % bound", 0),
              0u) << outside.message;
  }
  // No state yet: NaN, no WARN whatever the (unset) values say.
  RangeErrorEstimate none;
  none.error = 1.0;
  auto unheard = okStatus();
  NodeDiagnostics::addRangeError(none, "A2", 0.05, unheard);
  EXPECT_EQ(unheard.level, DiagnosticStatus::OK);
  EXPECT_EQ(values(unheard).at("range error (m)"), "nan");
}

TEST(ErrorDiagnostics, TheOdometrysErrorsInPercentAndDegreesPerMinuteEachCheckedAgainstItsPrior)
{
  OdometryErrorEstimate e;
  e.distance_scale = 0.03;  // 3 %: outside 2.576 x 1 %
  e.distance_scale_variance = 1e-6;
  e.turn_scale = 0.01;      // 1 %: inside 2.576 x 0.5 %
  e.turn_scale_variance = 4e-6;
  e.heading_drift = 0.1 * M_PI / 180.0;  // 0.1 deg/s = 6 deg/min
  e.heading_drift_variance = std::pow(0.01 * M_PI / 180.0, 2);
  ErrorPriors priors;
  priors.distance_scale = 0.01;
  priors.turn_scale = 0.005;
  priors.heading_drift = 0.0;  // no prior: not checked

  auto not_estimated = okStatus();
  NodeDiagnostics::addOdometryErrors(e, priors, not_estimated);
  EXPECT_EQ(not_estimated.level, DiagnosticStatus::OK);
  EXPECT_TRUE(not_estimated.values.empty());

  e.estimated = true;
  auto s = okStatus();
  NodeDiagnostics::addOdometryErrors(e, priors, s);
  EXPECT_EQ(s.level, DiagnosticStatus::WARN);
  EXPECT_NE(s.message.find("odometry distance scale +3.00 % outside its prior's 99 % bound (+-2.58 %"),
            std::string::npos) << s.message;
  EXPECT_EQ(s.message.find("turn scale"), std::string::npos) << s.message;
  EXPECT_EQ(s.message.find("heading drift"), std::string::npos) << s.message;
  const auto v = values(s);
  EXPECT_DOUBLE_EQ(std::stod(v.at("odometry distance scale (%)")), 3.0);
  EXPECT_DOUBLE_EQ(std::stod(v.at("odometry distance scale sd (%)")), 0.1);
  EXPECT_DOUBLE_EQ(std::stod(v.at("odometry turn scale (%)")), 1.0);
  EXPECT_NEAR(std::stod(v.at("odometry heading drift (deg/min)")), 6.0, 1e-9);
  EXPECT_NEAR(std::stod(v.at("odometry heading drift sd (deg/min)")), 0.6, 1e-9);

  priors.heading_drift = 0.02 * M_PI / 180.0;  // 0.1 deg/s is outside 2.576 x 0.02 deg/s
  auto drift = okStatus();
  NodeDiagnostics::addOdometryErrors(e, priors, drift);
  EXPECT_NE(drift.message.find("odometry heading drift +6.00 deg/min outside"), std::string::npos) << drift.message;
}

// Through the pipeline: a tag circling the lab, A2's antenna moved so that its ranges are
// 0.3 m long; with range_error_sigma 0.05 m its error state leaves the 0.13 m bound and the
// diagnostics name A2 (its status and the filter's), no other anchor; without error states
// the statuses have no range error at all.
TEST(ErrorDiagnostics, AMovedAntennaIsNamedInItsAnchorsAndTheFiltersStatus)
{
  for (const double sigma : {0.05, 0.0})
  {
    SCOPED_TRACE(sigma);
    Config config;
    config.anchors = kLab;
    config.params.mode = FilterMode::kStatic;
    config.params.ekf.range_error_sigma = sigma;
    NoveltyPipeline pipeline(AnchorSet(config.anchors), config.params, std::nullopt);
    NodeDiagnostics diagnostics(config, pipeline);
    std::mt19937 rng(7);
    std::normal_distribution<double> noise(0.0, 0.03);
    for (int k = 0; k < 300; ++k)  // 30 s at 10 Hz
    {
      const double t = 0.1 * k;
      const Eigen::Vector3d tag(3.0 + 1.5 * std::cos(0.3 * t), 1.5 + 1.5 * std::sin(0.3 * t), config.params.ekf.tag_height);
      std::vector<RangeInput> ranges;
      for (const Anchor& a : kLab)
        ranges.push_back({a.id, (a.position - tag).norm() + (a.id == "A2" ? 0.3 : 0.0) + noise(rng)});
      diagnostics.recordMessage(pipeline.process(1000.0 + t, ranges), ros::WallTime::now(), ros::Time(1000.0 + t));
    }
    ASSERT_TRUE(pipeline.initialised());
    for (std::size_t a = 0; a < kLab.size(); ++a)
    {
      SCOPED_TRACE(kLab[a].id);
      diagnostic_updater::DiagnosticStatusWrapper s;
      diagnostics.reportAnchor(a, s);
      const bool named = s.message.find(kLab[a].id + ": range error") != std::string::npos;
      EXPECT_EQ(named, sigma > 0.0 && kLab[a].id == "A2") << s.message;
      EXPECT_EQ(values(s).count("range error (m)"), sigma > 0.0 ? 1u : 0u);
      if (named)
      {
        EXPECT_GE(s.level, DiagnosticStatus::WARN);
      }
    }
    diagnostic_updater::DiagnosticStatusWrapper filter;
    diagnostics.reportFilter(filter, "", FrameStatus{}, StreamStatus{});
    const auto v = values(filter);
    if (sigma > 0.0)
    {
      EXPECT_EQ(v.at("anchors whose range error is outside its prior's 99 % bound"), "A2");
      EXPECT_NE(filter.message.find("range error outside its prior's 99 % bound: A2"), std::string::npos)
          << filter.message;
      EXPECT_GE(filter.level, DiagnosticStatus::WARN);
    }
    else
      EXPECT_EQ(v.count("anchors whose range error is outside its prior's 99 % bound"), 0u);
  }
}
