// replay_bag: runs the filter of the nodelet (the core NoveltyPipeline) over every
// /uwb/ranges message of a bag as fast as it can, and writes one CSV row per message.
// `replay_bag --help` for the options (parsed with boost::program_options).
#include "uwb_novelty_ekf/configuration/config_file.h"
#include "uwb_novelty_ekf/errors.h"
#include "uwb_novelty_ekf/geometry/least_squares_fix.h"
#include "uwb_novelty_ekf/UwbRanges.h"
#include "uwb_novelty_ekf/pipeline/reorder_buffer.h"
#include "uwb_novelty_ekf/ros/error_estimates.h"

#include <boost/program_options.hpp>
#include <nav_msgs/Odometry.h>
#include <opencv2/core/utility.hpp>
#include <rosbag/bag.h>
#include <rosbag/view.h>
#include <tf2/utils.h>
#include <tf2_geometry_msgs/tf2_geometry_msgs.h>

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
namespace po = boost::program_options;

const char* kAbout =
    "usage: replay_bag --bag IN.bag --config CFG.yaml --output OUT.csv [options]\n"
    "\n"
    "Runs the nodelet's filter over every UwbRanges message of the bag (no real-time\n"
    "playback). OUT.csv: one row per message, after it was processed:\n"
    "  stamp,x,y,vx,vy,var_x,cov_xy,var_y,resets,yaw,var_yaw,motion   (NaN until the filter\n"
    "  is initialised; resets: initialisations and resets so far, so a jump can be told from\n"
    "  a reset; yaw, var_yaw: the base's heading in the world frame and its variance, NaN\n"
    "  while unknown; motion: the model that predicted the estimate, constant_velocity or\n"
    "  odometry (--set motion_model=odometry), none for --least-squares)\n"
    "x, y, vx, vy are the base's, as the nodelet publishes them: when the bag has wheel\n"
    "odometry (nav_msgs/Odometry on --odom-topic; --no-odom ignores it), its heading turns\n"
    "the configuration's tag_offset (the lever arm, e.g. --set tag_offset=[0.3,0]) as in the\n"
    "nodelet; without it, they are the tag's.\n"
    "NOVELTY.csv: one row per range: stamp,anchor_id,range,reconstructed,score,variance,\n"
    "  bias,nis,used,rejection,innovation,down_weighted,effective_score\n"
    "ERRORS.csv: one row per message, the error states' estimates (the ErrorEstimates topic's):\n"
    "  stamp,distance_scale,distance_scale_sd,turn_scale,turn_scale_sd,heading_drift,\n"
    "  heading_drift_sd (rad/s), then range_error_ID,range_error_sd_ID (m) per configured\n"
    "  anchor; NaN where a state is not modelled or not yet estimated\n"
    "The model's site calibration (its sidecar) applies in every mode unless the\n"
    "configuration sets a key itself or paper_defaults is true.\n";

struct Options
{
  std::string bag, config, mode, model, output, novelty_output, errors_output, topic, odom_topic;
  std::vector<std::string> overrides;  // KEY=VALUE
  bool quiet = false, least_squares = false, no_odom = false;
};

[[noreturn]] void fail(const std::string& why, int code)
{
  std::cerr << "replay_bag: error: " << why << "\n";
  if (code == 2)
    std::cerr << "(replay_bag --help for the options)\n";
  std::exit(code);
}

Options parse(int argc, char** argv)
{
  Options o;
  po::options_description d("options");
  d.add_options()("help,h", "this text")("bag", po::value(&o.bag)->required()->value_name("IN.bag"), "the bag")(
      "config", po::value(&o.config)->required()->value_name("CFG.yaml"), "the configuration file")(
      "output", po::value(&o.output)->required()->value_name("OUT.csv"), "one row per message")(
      "novelty-output", po::value(&o.novelty_output)->value_name("NOVELTY.csv"), "one row per range")(
      "errors-output", po::value(&o.errors_output)->value_name("ERRORS.csv"),
      "one row per message: the error states' estimates")(
      "mode", po::value(&o.mode)->value_name("MODE"), "static | novelty_cov | novelty_full (overrides the key)")(
      "model", po::value(&o.model)->value_name("PATH.onnx"), "the model (overrides the key)")(
      "set", po::value(&o.overrides)->composing()->value_name("KEY=VALUE"),
      "overrides one configuration key, e.g. --set gate_threshold=9 (repeatable)")(
      "topic", po::value(&o.topic)->default_value("/uwb/ranges")->value_name("TOPIC"), "the UwbRanges topic")(
      "odom-topic", po::value(&o.odom_topic)->default_value("/odom")->value_name("TOPIC"),
      "the robot's nav_msgs/Odometry, used when the bag has it")("no-odom", po::bool_switch(&o.no_odom),
                                                                  "ignore the bag's odometry")(
      "least-squares", po::bool_switch(&o.least_squares),
      "no filter, a baseline: each row is the least-squares fix of every anchor's latest range within "
      "init_window, corrected as in static mode")("quiet", po::bool_switch(&o.quiet), "no summary on stderr");
  po::variables_map vm;
  try
  {
    po::store(po::parse_command_line(argc, argv, d), vm);
    if (vm.count("help"))
    {
      std::cout << kAbout << "\n" << d;
      std::exit(0);
    }
    po::notify(vm);
  }
  catch (const po::error& e)
  {
    fail(e.what(), 2);
  }
  if (o.least_squares && !o.errors_output.empty())
    fail("--errors-output: the least-squares baseline has no error states", 2);
  return o;
}

/// A CSV file being written, with its header line.
struct File
{
  File(const std::string& path, const char* header) : f(std::fopen(path.c_str(), "w"))
  {
    if (!f)
      fail(path + ": cannot write", 1);
    std::fputs(header, f);
  }
  ~File() { std::fclose(f); }
  std::FILE* f;
};

/// A File at `path`, none for an empty path (an output not asked for).
std::unique_ptr<File> optionalFile(const std::string& path, const std::string& header)
{
  return path.empty() ? nullptr : std::make_unique<File>(path, header.c_str());
}

/// The configuration with the command line's overrides, and its pipeline.
struct Filter
{
  Config config;
  std::unique_ptr<NoveltyPipeline> pipeline;
  std::unique_ptr<LeastSquaresFix> least_squares;
};

Filter makeFilter(const Options& opt)
{
  Filter f;
  f.config = loadConfigFile(opt.config);
  if (!opt.mode.empty())
    applyConfigOverride(f.config, "mode", opt.mode);
  if (!opt.model.empty())
    f.config.model = opt.model;
  for (const std::string& kv : opt.overrides)
  {
    const std::size_t eq = kv.find('=');
    if (eq == std::string::npos || eq == 0)
      fail("--set needs KEY=VALUE, got '" + kv + "'", 2);
    applyConfigOverride(f.config, kv.substr(0, eq), kv.substr(eq + 1));
  }
  // Static mode and the least-squares baseline run no autoencoder: without a usable
  // network they still get the sidecar's site calibration (the baselines must be as
  // well calibrated as the Nov-EKF); a novelty mode without its model is an error.
  const bool needs_network = f.config.params.mode != FilterMode::kStatic && !opt.least_squares;
  if (opt.least_squares)
    f.config.params.mode = FilterMode::kStatic;
  AssembledPipeline assembled =
      assemblePipeline(f.config, needs_network ? ModelErrorPolicy::kRefuse : ModelErrorPolicy::kRunStatic);
  if (!assembled.model_error.empty() && !f.config.model.empty())
    std::cerr << "replay_bag: static mode without the model (" << assembled.model_error << ")"
              << (assembled.calibrated.empty() ? ", and without its calibration\n"
                                               : "; its sidecar's calibration applies\n");
  f.config = assembled.config;
  if (opt.least_squares)
    f.least_squares = std::make_unique<LeastSquaresFix>(AnchorSet(f.config.anchors), f.config.params);
  f.pipeline = std::make_unique<NoveltyPipeline>(std::move(assembled.pipeline));
  return f;
}

/// The robot's odometry, read first: the nodelet gets it at each range's stamp,
/// interpolated (from tf, or with motion_model odometry from the odom topic, waiting up to
/// odom_max_age for it); so does this tool, from the whole track.
OdometryTrack readOdometry(rosbag::Bag& bag, const std::string& topic)
{
  OdometryTrack track;
  for (const rosbag::MessageInstance& m : rosbag::View(bag, rosbag::TopicQuery(topic)))
    if (const nav_msgs::Odometry::ConstPtr o = m.instantiate<nav_msgs::Odometry>())
    {
      track.add(o->header.stamp.toSec(),
                Pose2D{o->pose.pose.position.x, o->pose.pose.position.y, tf2::getYaw(o->pose.pose.orientation)});
    }
  return track;
}

void writeLeastSquares(std::FILE* out, double stamp, const TrilaterationResult& f)
{
  if (f.ok)
    std::fprintf(out, "%.6f,%.6f,%.6f,nan,nan,%.9g,%.9g,%.9g,0,nan,nan,none\n", stamp, f.position.x(),
                 f.position.y(), f.covariance(0, 0), f.covariance(0, 1), f.covariance(1, 1));
  else
    std::fprintf(out, "%.6f,nan,nan,nan,nan,nan,nan,nan,0,nan,nan,none\n", stamp);
}

void writeEstimate(std::FILE* out, const NoveltyPipeline& pipeline, double stamp, const PipelineOutput& o)
{
  const PipelineCounters& c = pipeline.counters();
  const unsigned long long resets =
      c.initialisations + c.time_jump_resets + c.divergence_resets + c.recovery_resets + c.internal_errors;
  if (!o.initialised)
  {
    std::fprintf(out, "%.6f,nan,nan,nan,nan,nan,nan,nan,%llu,nan,nan,%s\n", stamp, resets, toString(o.motion));
    return;
  }
  const BaseEstimate& b = o.base;
  std::fprintf(out, "%.6f,%.6f,%.6f,%.6f,%.6f,%.9g,%.9g,%.9g,%llu,%.6f,%.9g,%s\n", stamp, b.position.x(),
               b.position.y(), b.velocity.x(), b.velocity.y(), b.covariance(0, 0), b.covariance(0, 1),
               b.covariance(1, 1), resets, b.heading_known ? b.yaw : std::nan(""),
               b.heading_known ? b.yaw_variance : std::nan(""), toString(o.motion));
}

void writeNovelty(std::FILE* out, double stamp, const PipelineOutput& o)
{
  for (const RangeOutcome& r : o.ranges)
    std::fprintf(out, "%.6f,%s,%.6f,%.6f,%.6g,%.6g,%.6f,%.6g,%d,%s,%.6g,%d,%.6g\n", stamp, r.anchor_id.c_str(), r.range,
                 r.reconstructed, r.score, r.variance, r.bias, r.nis, r.used ? 1 : 0, toString(r.rejection),
                 r.innovation, r.down_weighted ? 1 : 0, r.effective_score);
}

/// The header of ERRORS.csv for the configured anchors.
std::string errorsHeader(const std::vector<Anchor>& anchors)
{
  std::string h = "stamp,distance_scale,distance_scale_sd,turn_scale,turn_scale_sd,heading_drift,heading_drift_sd";
  for (const Anchor& a : anchors)
    h += ",range_error_" + a.id + ",range_error_sd_" + a.id;
  return h + "\n";
}

/// One ERRORS.csv row: the values the nodelet publishes on error_estimates (one builder).
void writeErrors(std::FILE* out, const AnchorSet& anchors, double stamp, const PipelineOutput& o)
{
  const ErrorEstimates m = errorEstimatesMessage(std_msgs::Header(), anchors, o);
  std::fprintf(out, "%.6f,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g", stamp, m.distance_scale, m.distance_scale_sd, m.turn_scale,
               m.turn_scale_sd, m.heading_drift, m.heading_drift_sd);
  for (std::size_t a = 0; a < m.anchor_ids.size(); ++a)
    std::fprintf(out, ",%.9g,%.9g", m.range_error[a], m.range_error_sd[a]);
  std::fputc('\n', out);
}

// The drift monitor's verdict, one line (the evaluation reads it: "drift: none" or each
// anchor that drifted, with its first alarm, the alarms and the largest mean innovation).
void printDrift(const NoveltyPipeline& pipeline)
{
  if (!(pipeline.params().drift_threshold > 0.0))
    return;
  std::string drifted, largest;
  for (std::size_t a = 0; a < pipeline.anchorDrift().size(); ++a)
  {
    const AnchorDrift& d = pipeline.anchorDrift()[a];
    char text[160];
    if (d.alarms > 0)
    {
      std::snprintf(text, sizeof(text), " %s=%.3f/%llu/%+.3f", pipeline.anchors()[a].id.c_str(), d.first_alarm,
                    static_cast<unsigned long long>(d.alarms), d.largest);
      drifted += text;
    }
    std::snprintf(text, sizeof(text), " %s=%+.3f", pipeline.anchors()[a].id.c_str(), d.largest);
    largest += text;
  }
  std::fprintf(stderr, "replay_bag: drift (first alarm stamp/alarms/largest mean innovation m, limit %.3f m):%s\n",
               pipeline.anchorDrift().empty() ? 0.0 : pipeline.anchorDrift()[0].limit,
               drifted.empty() ? " none" : drifted.c_str());
  std::fprintf(stderr, "replay_bag: drift monitor, largest mean innovation per anchor (m):%s\n", largest.c_str());
}

void printSummary(const NoveltyPipeline& pipeline, std::size_t messages, double span, double wall)
{
  const PipelineCounters& c = pipeline.counters();
  std::fprintf(stderr,
               "replay_bag: %zu messages, %.1f s of bag in %.3f s (%.0fx real time, %.2f us per message); "
               "mode %s; initialisations %llu, resets %llu (time jump) %llu (divergence) %llu (recovery) %llu (gap), "
               "%llu ambiguous initial fixes held back\n",
               messages, span, wall, wall > 0 ? span / wall : 0.0, 1e6 * wall / std::max<std::size_t>(messages, 1),
               toString(pipeline.params().mode), static_cast<unsigned long long>(c.initialisations),
               static_cast<unsigned long long>(c.time_jump_resets), static_cast<unsigned long long>(c.divergence_resets),
               static_cast<unsigned long long>(c.recovery_resets), static_cast<unsigned long long>(c.gap_resets),
               static_cast<unsigned long long>(c.ambiguous_fixes));
  std::string rejected;
  for (std::size_t i = 1; i < kNumRangeRejections; ++i)
    if (c.rejected[i])
      rejected += std::string(" ") + toString(static_cast<RangeRejection>(i)) + "=" + std::to_string(c.rejected[i]);
  if (!rejected.empty())
    std::fprintf(stderr, "replay_bag: rejected ranges:%s\n", rejected.c_str());
  std::string inconsistent;
  for (std::size_t a = 0; a < pipeline.anchorStatistics().size(); ++a)
    if (const std::uint64_t n = pipeline.anchorStatistics()[a].inconsistent)
      inconsistent += " " + pipeline.anchors()[a].id + "=" + std::to_string(n);
  if (!inconsistent.empty())
    std::fprintf(stderr, "replay_bag: variances raised by the consistency check:%s\n", inconsistent.c_str());
  printDrift(pipeline);
}
// One message through the filter (or the least-squares baseline), its rows written.
void replayMessage(Filter& filter, const OdometryTrack& odometry, double stamp, const std::vector<RangeInput>& ranges,
                   File& out, File* novelty, File* errors)
{
  if (filter.least_squares)
  {
    writeLeastSquares(out.f, stamp, filter.least_squares->process(stamp, ranges));
    return;
  }
  std::optional<OdometryPose> odom;
  if (const auto pose = odometry.at(stamp, filter.config.node.odom_max_age))
    odom = OdometryPose{pose->first, pose->second};
  const PipelineOutput& o = filter.pipeline->process(stamp, ranges, odom);
  writeEstimate(out.f, *filter.pipeline, stamp, o);
  if (novelty)
    writeNovelty(novelty->f, stamp, o);
  if (errors)
    writeErrors(errors->f, filter.pipeline->anchors(), stamp, o);
}
// The bag's range messages as the nodelet receives them: a zero stamp or one more than
// max_stamp_ahead after the bag's record time (the ROS time at which the recorder received
// it) refused and counted; the rest put back in stamp order (ReorderBuffer, as the nodelet).
class Stream
{
public:
  explicit Stream(const Config& config)
    : reorder_(config.node.reorder_window, config.params.time_jump_reset), max_ahead_(config.node.max_stamp_ahead)
  {
  }
  template <class Replay>
  void push(const UwbRanges& msg, double record_time, Replay&& replay)
  {
    const double stamp = msg.header.stamp.toSec();
    if (msg.header.stamp.isZero() || stamp > record_time + max_ahead_)
    {
      ++(msg.header.stamp.isZero() ? zero_stamps_ : ahead_stamps_);
      return;
    }
    std::vector<RangeInput> ranges(msg.ranges.size());
    for (std::size_t i = 0; i < ranges.size(); ++i)
      ranges[i] = {msg.ranges[i].anchor_id, msg.ranges[i].range};
    const ReorderVerdict verdict = reorder_.push(stamp, record_time, ranges, replay);
    late_ += reorder_.takeStrays();  // far behind and not followed: never given to the pipeline
    if (verdict == ReorderVerdict::kTooLate)
    {
      ++late_;
      replay(stamp, ranges);  // refused by the pipeline as stale: counted, no state touched
    }
    while (auto ready = reorder_.popReady())
      replay(ready->first, ready->second);
  }
  template <class Replay>
  void flush(Replay&& replay)
  {
    reorder_.flush(replay);
    late_ += reorder_.takeStrays();
  }
  void printSummary(const OdometryTrack& odometry) const
  {
    if (zero_stamps_ + ahead_stamps_ + late_ + odometry.refused() > 0)
      std::fprintf(stderr,
                   "replay_bag: refused range messages: %llu zero stamps, %llu stamped ahead of the record time; "
                   "%llu stale (later than the reorder window of %.3f s, or far behind the stream); odometry messages refused (stamp not advancing): "
                   "%zu\n",
                   zero_stamps_, ahead_stamps_, late_, reorder_.window(), odometry.refused());
  }

private:
  ReorderBuffer<std::vector<RangeInput>> reorder_;
  double max_ahead_;
  unsigned long long zero_stamps_ = 0, ahead_stamps_ = 0, late_ = 0;
};
}  // namespace

int main(int argc, char** argv)
{
  const Options opt = parse(argc, argv);
  // One sample per forward pass: OpenCV's thread pool only adds overhead here, and this
  // process is ours alone (a nodelet leaves the process-wide setting to its manager).
  cv::setNumThreads(1);
  Filter filter;
  rosbag::Bag bag;
  try
  {
    filter = makeFilter(opt);
    bag.open(opt.bag, rosbag::bagmode::Read);
  }
  catch (const std::exception& e)
  {
    fail(e.what(), 1);
  }
  rosbag::View view(bag, rosbag::TopicQuery(opt.topic));
  if (view.size() == 0)
    fail(opt.bag + ": no messages on " + opt.topic, 1);
  const OdometryTrack odometry = opt.no_odom || opt.least_squares ? OdometryTrack() : readOdometry(bag, opt.odom_topic);
  if (!opt.quiet && !odometry.empty())
    std::fprintf(stderr, "replay_bag: heading from %zu odometry messages on %s\n", odometry.size(),
                 opt.odom_topic.c_str());
  File out(opt.output, "stamp,x,y,vx,vy,var_x,cov_xy,var_y,resets,yaw,var_yaw,motion\n");
  const auto novelty = optionalFile(opt.novelty_output,
                                    "stamp,anchor_id,range,reconstructed,score,variance,bias,nis,used,rejection,"
                                    "innovation,down_weighted,effective_score\n");
  const auto errors = optionalFile(opt.errors_output, errorsHeader(filter.config.anchors));
  Stream stream(filter.config);
  std::size_t messages = 0;
  double first_stamp = 0.0, last_stamp = 0.0;
  const auto start = std::chrono::steady_clock::now();
  const auto replay = [&](double stamp, const std::vector<RangeInput>& ranges) {
    replayMessage(filter, odometry, stamp, ranges, out, novelty.get(), errors.get());
    first_stamp = messages++ == 0 ? stamp : first_stamp;
    last_stamp = stamp;
  };
  for (const rosbag::MessageInstance& m : view)
  {
    const UwbRanges::ConstPtr msg = m.instantiate<UwbRanges>();
    if (!msg)
      fail(opt.bag + ": " + opt.topic + " carries " + m.getDataType() + ", not uwb_novelty_ekf/UwbRanges", 1);
    stream.push(*msg, m.getTime().toSec(), replay);
  }
  stream.flush(replay);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (!opt.quiet)
  {
    printSummary(*filter.pipeline, messages, last_stamp - first_stamp, wall);
    stream.printSummary(odometry);
  }
  return 0;
}
