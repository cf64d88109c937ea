// Per-message cost of the pipeline (6 anchors) against the bare cv::dnn forward pass of
// the same model. Run: catkin_make uwb_novelty_ekf_benchmark, then
//   .ws/devel/lib/uwb_novelty_ekf/uwb_novelty_ekf_benchmark
// Targets: novelty_full median <= 2x the bare forward pass and < 20 us; single-threaded: novelty_full <= 1.5x the forward pass and <= 4 us, static <= 1.5 us;
// novelty_full with motion_model odometry <= 1.3x novelty_full; 20 anchors known, 4 heard
// per message (a campus) <= 1.5x novelty_full with 6.
#include "uwb_novelty_ekf/configuration/config_file.h"

#include <benchmark/benchmark.h>
#include <opencv2/dnn/dnn.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <opencv2/core/utility.hpp>
#include <optional>
#include <string>
#include <vector>

namespace
{
using namespace uwb_novelty_ekf;

const std::string kConfig = std::string(UWB_TEST_DATA_DIR) + "/test_config.yaml";

Eigen::Vector2d figureEight(double t) { return {3.0 + 2.0 * std::sin(0.25 * t), 1.5 + 1.0 * std::sin(0.5 * t)}; }

/// Uniform range noise of standard deviation `sd` from a fixed linear congruential
/// sequence: the same messages in every run and on every machine.
struct UniformNoise
{
  double sd;
  unsigned seed = 1;
  double operator()()
  {
    seed = seed * 1103515245u + 12345u;
    return sd * ((static_cast<double>((seed >> 8) & 0xffff) / 65535.0) - 0.5) * 3.46;  // sqrt(12)
  }
};

// A figure-8 at 0.5 m/s inside the anchors with 2 cm range noise, one message per 0.1 s.
std::vector<std::vector<RangeInput>> makeMessages(const Config& cfg, std::size_t count)
{
  std::vector<std::vector<RangeInput>> messages(count);
  UniformNoise noise{0.02};
  for (std::size_t k = 0; k < count; ++k)
  {
    const double t = 0.1 * static_cast<double>(k);
    const Eigen::Vector2d p = figureEight(t);
    const Eigen::Vector3d tag(p.x(), p.y(), cfg.params.ekf.tag_height);
    for (const Anchor& a : cfg.anchors)
      messages[k].push_back({a.id, (tag - a.position).norm() + 0.1 + noise()});
  }
  return messages;
}

// The robot's odometry along the same figure-8 (facing along its motion), one pose per
// message: motion_model odometry.
std::vector<OdometryPose> makeOdometry(std::size_t count)
{
  std::vector<OdometryPose> odometry(count);
  for (std::size_t k = 0; k < count; ++k)
  {
    const double t = 0.1 * static_cast<double>(k);
    const Eigen::Vector2d p = figureEight(t), v = figureEight(t + 1e-3) - figureEight(t - 1e-3);
    odometry[k] = {{p.x(), p.y(), std::atan2(v.y(), v.x())}, t};
  }
  return odometry;
}

void runPipeline(benchmark::State& state, FilterMode mode, MotionModel motion = MotionModel::kConstantVelocity)
{
  Config cfg = loadConfigFile(kConfig);
  cfg.params.mode = mode;
  cfg.params.motion_model = motion;
  // The shipped defaults (the test configuration runs the paper's filter): every key that
  // paper_defaults turns off and no calibration sets (gate, Huber weighting, innovation
  // agreement and its memory, recovery, covariance scaling, smoothed and shared scores),
  // read from the one table so that a new default is benchmarked too: what a user's
  // nodelet runs.
  for (const ScalarParameter& p : scalarParameters())
    if (p.isPaperConstant() && !p.calibrated)
      p.field(cfg.params) = p.defaultValue();
  NoveltyPipeline pipeline = makePipeline(cfg);
  const auto messages = makeMessages(cfg, 1000);
  auto odometry = makeOdometry(messages.size());
  const bool with_odometry = motion == MotionModel::kOdometry;
  std::size_t k = 0;
  double stamp = 0.0;
  for (auto _ : state)
  {
    // The trajectory restarts every 1000 messages: the odometry then jumps (an odometry
    // reset to the filter, which falls back and re-engages: 1 message in 1000).
    std::optional<OdometryPose> odom;
    if (with_odometry)
    {
      odometry[k].stamp = stamp;
      odom = odometry[k];
    }
    const PipelineOutput& out = pipeline.process(stamp, messages[k], odom);
    benchmark::DoNotOptimize(out.state.data());
    stamp += 0.1;
    k = (k + 1) % messages.size();
  }
  if (pipeline.counters().internal_errors != 0 || !pipeline.initialised())
    state.SkipWithError("the pipeline did not track the trajectory");
  const PipelineCounters& c = pipeline.counters();
  if (with_odometry)
    state.counters["odometry_share"] = static_cast<double>(c.odometry_epochs) / static_cast<double>(c.messages);
}

void BM_PipelineNoveltyFull(benchmark::State& state) { runPipeline(state, FilterMode::kNoveltyFull); }
void BM_PipelineStatic(benchmark::State& state) { runPipeline(state, FilterMode::kStatic); }
void BM_PipelineNoveltyFullOdometry(benchmark::State& state)
{
  runPipeline(state, FilterMode::kNoveltyFull, MotionModel::kOdometry);
}

// A site larger than one radio cell (issue 33): UWB_BENCH_WIDE_SITE, the configuration
// scripts/dev/benchmark writes (20 anchors on a 300 m grid, a 20-input model), a vehicle
// at 5 m/s on a 120 m circle hearing the 4 nearest anchors in each message, 0.1 m noise.
constexpr std::size_t kWideSiteHeard = 4;

std::vector<std::vector<RangeInput>> makeWideSiteMessages(const Config& cfg, std::size_t count)
{
  std::vector<std::vector<RangeInput>> messages(count);
  UniformNoise noise{0.1};
  std::vector<std::pair<double, std::size_t>> by_distance(cfg.anchors.size());
  for (std::size_t k = 0; k < count; ++k)
  {
    const double phase = 5.0 / 120.0 * 0.1 * static_cast<double>(k);
    const Eigen::Vector3d tag(150.0 + 120.0 * std::cos(phase), 150.0 + 120.0 * std::sin(phase), cfg.params.ekf.tag_height);
    for (std::size_t a = 0; a < cfg.anchors.size(); ++a)
      by_distance[a] = {(tag - cfg.anchors[a].position).norm(), a};
    std::partial_sort(by_distance.begin(), by_distance.begin() + kWideSiteHeard, by_distance.end());
    for (std::size_t i = 0; i < kWideSiteHeard; ++i)
      messages[k].push_back({cfg.anchors[by_distance[i].second].id, by_distance[i].first + 0.3 + noise()});
  }
  return messages;
}

/// The pipeline over the wide site's lap, the site's configuration read from the file the
/// environment variable `site_variable` names.
void runWideSite(benchmark::State& state, const char* site_variable)
{
  const char* site = std::getenv(site_variable);
  if (!site || !*site)
  {
    state.SkipWithError((std::string(site_variable) + " not set (scripts/dev/benchmark writes the site)").c_str());
    return;
  }
  const Config cfg = loadConfigFile(site);
  NoveltyPipeline pipeline = makePipeline(cfg);
  const auto messages = makeWideSiteMessages(cfg, 1508);  // one lap (754 m at 5 m/s)
  std::size_t k = 0;
  double stamp = 0.0;
  for (auto _ : state)
  {
    const PipelineOutput& out = pipeline.process(stamp, messages[k], std::nullopt);
    benchmark::DoNotOptimize(out.state.data());
    stamp += 0.1;
    k = (k + 1) % messages.size();
  }
  if (pipeline.counters().internal_errors != 0 || !pipeline.initialised())
    state.SkipWithError("the pipeline did not track the trajectory");
  state.counters["resets"] = static_cast<double>(pipeline.counters().gap_resets + pipeline.counters().divergence_resets);
}

void BM_PipelineNoveltyFullWideSite(benchmark::State& state) { runWideSite(state, "UWB_BENCH_WIDE_SITE"); }
// The same with range error states as the trainer calibrates them for a campus (2.5 m, 14 s),
// and the same site with 6 of its anchors known: what 20 known cost against 6 with the states.
void BM_PipelineNoveltyFullWideSiteErrorStates(benchmark::State& state)
{
  runWideSite(state, "UWB_BENCH_WIDE_SITE_STATES");
}
void BM_PipelineNoveltyFullSixAnchorSiteErrorStates(benchmark::State& state)
{
  runWideSite(state, "UWB_BENCH_SIX_SITE_STATES");
}

void BM_BareForwardPass(benchmark::State& state)
{
  const Config cfg = loadConfigFile(kConfig);
  cv::dnn::Net net = cv::dnn::readNetFromONNX(cfg.model);
  cv::Mat input(1, static_cast<int>(cfg.anchors.size()), CV_32F, cv::Scalar(0.5f));
  cv::Mat output;
  for (auto _ : state)
  {
    net.setInput(input);
    net.forward(output);
    benchmark::DoNotOptimize(output.data);
  }
}

BENCHMARK(BM_BareForwardPass)->Repetitions(15)->ReportAggregatesOnly(true)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PipelineNoveltyFull)->Repetitions(15)->ReportAggregatesOnly(true)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PipelineStatic)->Repetitions(15)->ReportAggregatesOnly(true)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PipelineNoveltyFullOdometry)->Repetitions(15)->ReportAggregatesOnly(true)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PipelineNoveltyFullWideSite)->Repetitions(15)->ReportAggregatesOnly(true)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PipelineNoveltyFullWideSiteErrorStates)->Repetitions(15)->ReportAggregatesOnly(true)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PipelineNoveltyFullSixAnchorSiteErrorStates)
    ->Repetitions(15)
    ->ReportAggregatesOnly(true)
    ->Unit(benchmark::kMicrosecond);
}  // namespace

int main(int argc, char** argv)
{
  // OpenCV's default thread pool is what a nodelet gets (cv::setNumThreads is process-wide,
  // so the library leaves it alone). UWB_CV_THREADS=1 measures the single-threaded
  // configuration that the offline replay tool uses.
  const char* threads = std::getenv("UWB_CV_THREADS");
  if (threads && *threads)
    cv::setNumThreads(std::atoi(threads));
  ::benchmark::Initialize(&argc, argv);
  ::benchmark::RunSpecifiedBenchmarks();
}
