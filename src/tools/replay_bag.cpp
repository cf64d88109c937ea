// replay_bag: runs the filter of the nodelet (the core NoveltyPipeline) over every
// /uwb/ranges message of a bag as fast as it can, and writes one CSV row per message.
//
//   replay_bag --bag IN.bag --config CFG.yaml [--mode static|novelty_cov|novelty_full]
//              [--model PATH.onnx] --output OUT.csv [--novelty-output NOVELTY.csv]
//              [--set KEY=VALUE ...] [--topic /uwb/ranges] [--odom-topic /odom | --no-odom]
//              [--least-squares] [--quiet]
#include "uwb_novelty_ekf/config_file.h"
#include "uwb_novelty_ekf/least_squares_fix.h"
#include "uwb_novelty_ekf/errors.h"
#include "uwb_novelty_ekf/UwbRanges.h"

#include <nav_msgs/Odometry.h>
#include <opencv2/core/utility.hpp>
#include <rosbag/bag.h>
#include <rosbag/view.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

namespace
{
using namespace uwb_novelty_ekf;

const char* kUsage =
    "usage: replay_bag --bag IN.bag --config CFG.yaml [--mode static|novelty_cov|novelty_full]\n"
    "                  [--model PATH.onnx] --output OUT.csv [--novelty-output NOVELTY.csv]\n"
    "                  [--set KEY=VALUE ...] [--topic /uwb/ranges] [--odom-topic /odom | --no-odom]\n"
    "                  [--least-squares] [--quiet]\n"
    "\n"
    "Runs the nodelet's filter over every UwbRanges message of the bag (no real-time\n"
    "playback). OUT.csv: one row per message, after it was processed:\n"
    "  stamp,x,y,vx,vy,var_x,cov_xy,var_y,resets,yaw   (NaN until the filter is initialised;\n"
    "  resets: initialisations and resets so far, so a jump can be told from a reset;\n"
    "  yaw: the base's heading in the world frame, NaN while unknown)\n"
    "x, y, vx, vy are the base's, as the nodelet publishes them: when the bag has wheel\n"
    "odometry (nav_msgs/Odometry on --odom-topic, default /odom; --no-odom ignores it),\n"
    "its heading turns the configuration's tag_offset (the lever arm, e.g.\n"
    "--set tag_offset=[0.3,0]) as in the nodelet; without it, they are the tag's.\n"
    "NOVELTY.csv: one row per range: stamp,anchor_id,range,reconstructed,score,variance,\n"
    "  bias,nis,used,rejection,innovation,down_weighted,effective_score\n"
    "--set overrides a configuration key (e.g. --set gate_threshold=9); --mode and --model\n"
    "override those keys. The model's site calibration (its sidecar) applies in every mode\n"
    "unless the configuration sets a key itself or paper_defaults is true.\n"
    "--least-squares: no filter, a baseline: each row is the least-squares fix of every\n"
    "  anchor's latest range within init_window, corrected as in static mode.\n";

struct Options
{
  std::string bag, config, mode, model, output, novelty_output, topic = "/uwb/ranges", odom_topic = "/odom";
  std::vector<std::pair<std::string, std::string>> overrides;
  bool quiet = false, least_squares = false, no_odom = false;
};

[[noreturn]] void fail(const std::string& why, int code = 2)
{
  std::cerr << "replay_bag: error: " << why << "\n";
  if (code == 2)
    std::cerr << kUsage;
  std::exit(code);
}

Options parse(int argc, char** argv)
{
  Options o;
  for (int i = 1; i < argc; ++i)
  {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h")
    {
      std::cout << kUsage;
      std::exit(0);
    }
    if (a == "--quiet" || a == "--least-squares" || a == "--no-odom")
    {
      (a == "--quiet" ? o.quiet : a == "--no-odom" ? o.no_odom : o.least_squares) = true;
      continue;
    }
    if (i + 1 >= argc)
      fail("missing value after " + a);
    const std::string v = argv[++i];
    if (a == "--bag") o.bag = v;
    else if (a == "--config") o.config = v;
    else if (a == "--mode") o.mode = v;
    else if (a == "--model") o.model = v;
    else if (a == "--output") o.output = v;
    else if (a == "--novelty-output") o.novelty_output = v;
    else if (a == "--topic") o.topic = v;
    else if (a == "--odom-topic") o.odom_topic = v;
    else if (a == "--set")
    {
      const std::size_t eq = v.find('=');
      if (eq == std::string::npos || eq == 0)
        fail("--set needs KEY=VALUE, got '" + v + "'");
      o.overrides.emplace_back(v.substr(0, eq), v.substr(eq + 1));
    }
    else fail("unknown option " + a);
  }
  if (o.bag.empty() || o.config.empty() || o.output.empty())
    fail("--bag, --config and --output are required");
  return o;
}

struct File
{
  explicit File(const std::string& path) : f(std::fopen(path.c_str(), "w"))
  {
    if (!f)
      fail(path + ": cannot write", 1);
  }
  ~File() { std::fclose(f); }
  std::FILE* f;
};
}  // namespace

int main(int argc, char** argv)
{
  const Options opt = parse(argc, argv);
  // One sample per forward pass: OpenCV's thread pool only adds overhead here, and this
  // process is ours alone (a nodelet leaves the process-wide setting to its manager).
  cv::setNumThreads(1);

  std::unique_ptr<NoveltyPipeline> pipeline;
  std::unique_ptr<LeastSquaresFix> least_squares;
  std::unique_ptr<BaseFrameEstimator> base;
  double odom_max_age = 0.0;
  try
  {
    Config cfg = loadConfigFile(opt.config);
    if (!opt.mode.empty())
      applyConfigOverride(cfg, "mode", opt.mode);
    if (!opt.model.empty())
      cfg.model = opt.model;
    for (const auto& [key, value] : opt.overrides)
      applyConfigOverride(cfg, key, value);
    // Static mode and the least-squares baseline run no autoencoder: without a usable
    // network they still get the sidecar's site calibration (the baselines must be as
    // well calibrated as the Nov-EKF); a novelty mode without its model is an error.
    const bool needs_network = cfg.params.mode != FilterMode::kStatic && !opt.least_squares;
    if (opt.least_squares)
      cfg.params.mode = FilterMode::kStatic;
    AssembledPipeline assembled =
        assemblePipeline(cfg, needs_network ? ModelErrorPolicy::kRefuse : ModelErrorPolicy::kRunStatic);
    if (!assembled.model_error.empty() && !cfg.model.empty())
      std::cerr << "replay_bag: static mode without the model (" << assembled.model_error << ")"
                << (assembled.calibrated.empty() ? ", and without its calibration\n" : "; its sidecar's calibration applies\n");
    cfg = assembled.config;
    if (opt.least_squares)
      least_squares = std::make_unique<LeastSquaresFix>(AnchorSet(cfg.anchors), cfg.params);
    pipeline = std::make_unique<NoveltyPipeline>(std::move(assembled.pipeline));
    base = std::make_unique<BaseFrameEstimator>(cfg.base);
    odom_max_age = cfg.node.odom_max_age;
  }
  catch (const std::exception& e)
  {
    fail(e.what(), 1);
  }

  rosbag::Bag bag;
  try
  {
    bag.open(opt.bag, rosbag::bagmode::Read);
  }
  catch (const std::exception& e)
  {
    fail(opt.bag + ": cannot open bag (" + e.what() + ")", 1);
  }
  rosbag::View view(bag, rosbag::TopicQuery(opt.topic));
  if (view.size() == 0)
    fail(opt.bag + ": no messages on " + opt.topic, 1);
  // The robot's odometry, read first: the nodelet gets it from tf at each range's stamp,
  // interpolated; so does this tool, from the whole track.
  OdometryTrack odometry;
  if (!opt.no_odom && !opt.least_squares)
    for (const rosbag::MessageInstance& m : rosbag::View(bag, rosbag::TopicQuery(opt.odom_topic)))
      if (const nav_msgs::Odometry::ConstPtr o = m.instantiate<nav_msgs::Odometry>())
      {
        const auto& q = o->pose.pose.orientation;
        const double yaw = std::atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z));
        odometry.add(o->header.stamp.toSec(), Pose2D{o->pose.pose.position.x, o->pose.pose.position.y, yaw});
      }
  if (!opt.quiet && !odometry.empty())
    std::fprintf(stderr, "replay_bag: heading from %zu odometry messages on %s\n", odometry.size(),
                 opt.odom_topic.c_str());

  File out(opt.output);
  std::fputs("stamp,x,y,vx,vy,var_x,cov_xy,var_y,resets,yaw\n", out.f);
  std::unique_ptr<File> novelty;
  if (!opt.novelty_output.empty())
  {
    novelty = std::make_unique<File>(opt.novelty_output);
    std::fputs("stamp,anchor_id,range,reconstructed,score,variance,bias,nis,used,rejection,innovation,down_weighted,"
               "effective_score\n",
               novelty->f);
  }

  std::vector<RangeInput> ranges;
  std::size_t messages = 0;
  double first_stamp = 0.0, last_stamp = 0.0;
  const auto start = std::chrono::steady_clock::now();
  for (const rosbag::MessageInstance& m : view)
  {
    const UwbRanges::ConstPtr msg = m.instantiate<UwbRanges>();
    if (!msg)
      fail(opt.bag + ": " + opt.topic + " carries " + m.getDataType() + ", not uwb_novelty_ekf/UwbRanges", 1);
    const double stamp = msg->header.stamp.toSec();
    ranges.resize(msg->ranges.size());
    for (std::size_t i = 0; i < ranges.size(); ++i)
    {
      ranges[i].anchor_id = msg->ranges[i].anchor_id;
      ranges[i].range = msg->ranges[i].range;
    }
    if (least_squares)
    {
      const TrilaterationResult& f = least_squares->process(stamp, ranges);
      if (f.ok)
        std::fprintf(out.f, "%.6f,%.6f,%.6f,nan,nan,%.9g,%.9g,%.9g,0,nan\n", stamp, f.position.x(), f.position.y(),
                     f.covariance(0, 0), f.covariance(0, 1), f.covariance(1, 1));
      else
        std::fprintf(out.f, "%.6f,nan,nan,nan,nan,nan,nan,nan,0,nan\n", stamp);
      ++messages;
      last_stamp = stamp;
      if (messages == 1)
        first_stamp = stamp;
      continue;
    }
    const PipelineOutput& o = pipeline->process(stamp, ranges);
    const PipelineCounters& c = pipeline->counters();
    const unsigned long long resets =
        c.initialisations + c.time_jump_resets + c.divergence_resets + c.recovery_resets + c.internal_errors;
    if (o.reset_by_time_jump || o.reset_by_divergence)
      base->reset();  // as the nodelet does
    if (o.initialised)
    {
      std::optional<Pose2D> odom_base;
      double odom_stamp = stamp;
      if (const auto pose = odometry.at(stamp, odom_max_age))
      {
        odom_base = pose->first;
        odom_stamp = pose->second;
      }
      const BaseEstimate& b = base->update(stamp, o.state, o.covariance, odom_base, odom_stamp);
      std::fprintf(out.f, "%.6f,%.6f,%.6f,%.6f,%.6f,%.9g,%.9g,%.9g,%llu,%.6f\n", stamp, b.position.x(),
                   b.position.y(), b.velocity.x(), b.velocity.y(), b.covariance(0, 0), b.covariance(0, 1),
                   b.covariance(1, 1), resets, b.heading_known ? b.yaw : std::nan(""));
    }
    else
      std::fprintf(out.f, "%.6f,nan,nan,nan,nan,nan,nan,nan,%llu,nan\n", stamp, resets);
    if (novelty)
      for (const RangeOutcome& r : o.ranges)
        std::fprintf(novelty->f, "%.6f,%s,%.6f,%.6f,%.6g,%.6g,%.6f,%.6g,%d,%s,%.6g,%d,%.6g\n", stamp, r.anchor_id.c_str(),
                     r.range, r.reconstructed, r.score, r.variance, r.bias, r.nis, r.used ? 1 : 0,
                     toString(r.rejection), r.innovation, r.down_weighted ? 1 : 0, r.effective_score);
    if (messages == 0)
      first_stamp = stamp;
    last_stamp = stamp;
    ++messages;
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (!opt.quiet)
  {
    const PipelineCounters& c = pipeline->counters();
    const double span = last_stamp - first_stamp;
    std::fprintf(stderr,
                 "replay_bag: %zu messages, %.1f s of bag in %.3f s (%.0fx real time, %.2f us per message); "
                 "mode %s; initialisations %llu, resets %llu (time jump) %llu (divergence) %llu (recovery)\n",
                 messages, span, wall, wall > 0 ? span / wall : 0.0, 1e6 * wall / std::max<std::size_t>(messages, 1),
                 toString(pipeline->params().mode), static_cast<unsigned long long>(c.initialisations),
                 static_cast<unsigned long long>(c.time_jump_resets),
                 static_cast<unsigned long long>(c.divergence_resets),
                 static_cast<unsigned long long>(c.recovery_resets));
    std::string rejected;
    for (std::size_t i = 1; i < kNumRangeRejections; ++i)
      if (c.rejected[i])
        rejected += std::string(" ") + toString(static_cast<RangeRejection>(i)) + "=" + std::to_string(c.rejected[i]);
    if (!rejected.empty())
      std::fprintf(stderr, "replay_bag: rejected ranges:%s\n", rejected.c_str());
  }
  return 0;
}
