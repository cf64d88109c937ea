// The drift monitor: quiet on ranges that fit the calibration, an anchor whose ranges are
// offset flagged within its window, its limit in the site's units, restarts and off; and
// through the pipeline, the one anchor whose ranges changed.
#include "uwb_novelty_ekf/pipeline/drift_monitor.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"

#include "test_helpers.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

using namespace uwb_novelty_ekf;

namespace
{
PipelineParams noveltyParams()
{
  PipelineParams p;
  p.mode = FilterMode::kNoveltyFull;
  p.mapping.variance_min = 0.0014;  // sigma 3.7 cm: the lab's calibration
  return p;
}
}  // namespace

TEST(DriftMonitor, QuietOnConsistentRangesAndFlagsAnOffsetWithinItsWindow)
{
  const PipelineParams p = noveltyParams();
  DriftMonitor monitor(2);
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, std::sqrt(p.mapping.variance_min));
  double t = 1000.0;
  for (; t < 1120.0; t += 0.1)
  {
    monitor.record(0, t, noise(rng), 1.0, p);
    monitor.record(1, t, noise(rng), 1.0, p);
    EXPECT_FALSE(monitor.anchors()[0].drifting) << "at " << t;
    EXPECT_EQ(monitor.anchors()[0].judged, t - 1000.0 >= 0.5 * p.drift_window - 1e-9);
  }
  EXPECT_NEAR(monitor.anchors()[0].limit, 3.0 * std::sqrt(0.0014), 1e-12);
  EXPECT_LT(std::abs(monitor.anchors()[0].mean_innovation), 0.02);
  // Anchor 1's ranges 0.3 m longer from now on: the mean reaches the limit after about
  // -60 ln(1 - 0.112 / 0.3) = 28 s.
  const double change = t;
  for (; t < change + 60.0; t += 0.1)
  {
    monitor.record(0, t, noise(rng), 1.0, p);
    monitor.record(1, t, 0.3 + noise(rng), 10.0, p);
  }
  const AnchorDrift& d = monitor.anchors()[1];
  EXPECT_TRUE(d.drifting);
  EXPECT_EQ(d.alarms, 1u);
  EXPECT_NEAR(d.first_alarm - change, 28.0, 5.0);
  EXPECT_NEAR(d.mean_innovation, 0.3 * (1.0 - std::exp(-1.0)), 0.03);
  EXPECT_GT(d.mean_nis, 4.0);
  EXPECT_FALSE(monitor.anchors()[0].drifting);
  EXPECT_EQ(monitor.anchors()[0].alarms, 0u);
}

TEST(DriftMonitor, LimitInTheModesNominalUnitsRestartsOnAClockJumpAndOff)
{
  PipelineParams p = noveltyParams();
  p.mode = FilterMode::kStatic;
  p.static_variance = 0.25;  // a site with 0.5 m noise: its limit is 1.5 m, not the lab's
  DriftMonitor monitor(1);
  for (double t = 0.0; t < 40.0; t += 0.1)
    monitor.record(0, t, 1.0, 4.0, p);
  EXPECT_NEAR(monitor.anchors()[0].limit, 1.5, 1e-12);
  EXPECT_TRUE(monitor.anchors()[0].judged);
  EXPECT_FALSE(monitor.anchors()[0].drifting);
  p.drift_threshold = 1.0;  // limit 0.5 m
  monitor.record(0, 40.0, 1.0, 4.0, p);
  EXPECT_TRUE(monitor.anchors()[0].drifting);
  monitor.record(0, 5.0, 1.0, 4.0, p);  // back in time: a new stream, nothing judged yet
  EXPECT_FALSE(monitor.anchors()[0].judged);
  EXPECT_FALSE(monitor.anchors()[0].drifting);
  monitor.record(0, 6.0, std::nan(""), 1.0, p);  // ignored
  EXPECT_DOUBLE_EQ(monitor.anchors()[0].mean_innovation, 1.0);
  p.drift_threshold = 0.0;  // off: nothing recorded
  DriftMonitor off(1);
  for (double t = 0.0; t < 40.0; t += 0.1)
    off.record(0, t, 5.0, 25.0, p);
  EXPECT_FALSE(off.anchors()[0].judged);
  EXPECT_EQ(off.anchors()[0].alarms, 0u);
}

/// The test site in static mode along the figure-8, A3's antenna delay 0.4 m longer from
/// 60 s of stamps on.
struct OffsetAnchorSite
{
  OffsetAnchorSite()
    : cfg([] {
        Config c = test::testConfig();
        c.params.mode = FilterMode::kStatic;
        c.params.static_variance = 0.02 * 0.02;
        // The robust defaults' consistency check (the test configuration is the paper's): it
        // lets the offset anchor go instead of spreading its offset over the others.
        c.params.ekf.consistency_threshold = PipelineParams{}.ekf.consistency_threshold;
        c.params.consistency_window = PipelineParams{}.consistency_window;
        return c;
      }())
    , pipeline(makePipeline(cfg))
  {
  }
  void run(double from, double to)
  {
    for (double t = from; t < to; t += 0.1)
    {
      auto ranges = test::rangesAt(cfg, test::figureEight(t), rng, 0.02);
      if (t >= 60.0)
        ranges[3].range += 0.4;
      pipeline.process(t, ranges);
    }
  }
  Config cfg;
  NoveltyPipeline pipeline;
  std::mt19937 rng{7};
};

TEST(DriftMonitor, ThePipelineFlagsTheAnchorWhoseRangesChanged)
{
  OffsetAnchorSite site;
  site.run(0.0, 150.0);
  const auto& drift = site.pipeline.anchorDrift();
  ASSERT_EQ(drift.size(), 6u);
  for (std::size_t a = 0; a < drift.size(); ++a)
  {
    SCOPED_TRACE(site.cfg.anchors[a].id);
    EXPECT_EQ(drift[a].drifting, a == 3) << drift[a].mean_innovation << " m, limit " << drift[a].limit;
    EXPECT_EQ(drift[a].alarms, a == 3 ? 1u : 0u);
  }
  EXPECT_LT(drift[3].first_alarm - 60.0, 30.0);
  EXPECT_GT(drift[3].mean_innovation, 0.2);
}

TEST(DriftMonitor, ACalibrationThatFixesTheAnchorRestartsItsWindowAndNoOther)
{
  OffsetAnchorSite site;
  NoveltyPipeline& pipeline = site.pipeline;
  site.run(0.0, 120.0);
  ASSERT_TRUE(pipeline.anchorDrift()[3].drifting);
  // The recalibrated offset (a model swap's sidecar, or a reconfigure): A3's window starts
  // again, so its WARN ends now instead of a window later; the others keep theirs.
  PipelineParams fixed = pipeline.params();
  fixed.anchor_bias.assign(site.cfg.anchors.size(), 0.0);
  fixed.anchor_bias[3] = 0.4;
  pipeline.setParams(fixed);
  EXPECT_FALSE(pipeline.anchorDrift()[3].drifting);
  EXPECT_FALSE(pipeline.anchorDrift()[3].judged);
  EXPECT_EQ(pipeline.anchorDrift()[3].alarms, 1u);  // its history stays
  for (std::size_t a = 0; a < site.cfg.anchors.size(); ++a)
    if (a != 3)
      EXPECT_TRUE(pipeline.anchorDrift()[a].judged) << a;
  site.run(120.0, 200.0);
  EXPECT_TRUE(pipeline.anchorDrift()[3].judged);
  EXPECT_FALSE(pipeline.anchorDrift()[3].drifting) << pipeline.anchorDrift()[3].mean_innovation;
  EXPECT_EQ(pipeline.anchorDrift()[3].alarms, 1u);
  // What every anchor is measured against (the nominal sigma): every window restarts.
  PipelineParams wider = pipeline.params();
  wider.static_variance *= 4.0;
  pipeline.setParams(wider);
  for (const AnchorDrift& d : pipeline.anchorDrift())
    EXPECT_FALSE(d.judged);
}
