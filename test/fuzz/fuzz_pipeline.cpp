// libFuzzer harness of the core pipeline's message entry point: arbitrary sequences of
// messages (ids, ranges, stamps, sizes), parameter changes, pose resets and resets. The
// state and covariance must stay finite and nothing may crash (ASan + UBSan on).
// Built by test/sanitizers/CMakeLists.txt; run by scripts/dev/fuzz.
#include "uwb_novelty_ekf/configuration/config_file.h"
#include "uwb_novelty_ekf/pipeline/reorder_buffer.h"
#include "uwb_novelty_ekf/errors.h"

#include <fuzzer/FuzzedDataProvider.h>

#include <cmath>
#include <cstdio>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace
{
using namespace uwb_novelty_ekf;

NoveltyPipeline& pipeline()
{
  static std::unique_ptr<NoveltyPipeline> p = [] {
    const Config c = loadConfigFile(std::string(UWB_MODELS_DIR) + "/lab_6_anchors_config.yaml");
    return std::make_unique<NoveltyPipeline>(makePipeline(c));
  }();
  return *p;
}

const PipelineParams& defaults()
{
  static const PipelineParams p = pipeline().params();
  return p;
}

double fuzzedDouble(FuzzedDataProvider& in)
{
  static const double specials[] = {std::numeric_limits<double>::quiet_NaN(),
                                    std::numeric_limits<double>::infinity(),
                                    -std::numeric_limits<double>::infinity(),
                                    0.0,
                                    -0.0,
                                    std::numeric_limits<double>::denorm_min(),
                                    std::numeric_limits<double>::max(),
                                    std::numeric_limits<double>::lowest(),
                                    1e-300,
                                    3.0,
                                    5.5};
  if (in.ConsumeBool())
    return specials[in.ConsumeIntegralInRange<std::size_t>(0, sizeof(specials) / sizeof(specials[0]) - 1)];
  return in.ConsumeFloatingPoint<double>();
}

/// The next message's stamp as real streams have it: in order, repeated, a little out of
/// order, after a gap, far in the future, zero, or anything.
double nextStamp(FuzzedDataProvider& in, double stamp)
{
  switch (in.ConsumeIntegralInRange(0, 6))
  {
    case 0: return stamp;                                                   // a cycle's anchors stamped alike
    case 1: return stamp - in.ConsumeFloatingPointInRange(0.0, 0.3);        // late
    case 2: return stamp + in.ConsumeFloatingPointInRange(1.0, 120.0);      // a gap
    case 3: return stamp + in.ConsumeFloatingPointInRange(1e3, 1e9);        // a bad clock
    case 4: return 0.0;                                                     // no stamp set
    case 5: return fuzzedDouble(in);
    default: return stamp + in.ConsumeFloatingPointInRange(0.0, 0.2);
  }
}

void checkFinite(const PipelineOutput& out);

/// One message into the pipeline; one it does not take (stale, empty, invalid stamp) must
/// leave its estimate and base exactly as they were.
void processUnlessRefused(NoveltyPipeline& p, double stamp, const std::vector<RangeInput>& msg,
                          const std::optional<OdometryPose>& odom)
{
  const Eigen::Vector4d x = p.state();
  const Eigen::Matrix4d P = p.covariance();
  const bool was = p.initialised();
  const PipelineOutput& out = p.process(stamp, msg, odom);
  checkFinite(out);
  const bool refused = out.outcome == MessageOutcome::kStaleStamp || out.outcome == MessageOutcome::kEmpty ||
                       out.outcome == MessageOutcome::kInvalidStamp;
  if (refused && (p.initialised() != was || !(p.state().cwiseEqual(x).all() || !x.allFinite()) ||
                  !(p.covariance().cwiseEqual(P).all() || !P.allFinite())))
  {
    std::fprintf(stderr, "a refused message (%s at %g) changed the filter\n", toString(out.outcome), stamp);
    std::abort();
  }
}

void checkFinite(const PipelineOutput& out)
{
  const bool base_finite = !out.initialised || (out.base.position.allFinite() && out.base.covariance.allFinite() &&
                                                std::isfinite(out.base.yaw) && std::isfinite(out.base.yaw_variance));
  if (!out.state.allFinite() || !out.covariance.allFinite() || !base_finite)
  {
    std::fprintf(stderr, "non-finite output: outcome %s initialised %d stamp %g\nstate %g %g %g %g\nP diag %g %g %g %g\n",
                 toString(out.outcome), out.initialised, out.stamp, out.state[0], out.state[1], out.state[2],
                 out.state[3], out.covariance(0, 0), out.covariance(1, 1), out.covariance(2, 2), out.covariance(3, 3));
    std::abort();
  }
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size)
{
  FuzzedDataProvider in(data, size);
  NoveltyPipeline& p = pipeline();
  p.reset();
  p.setParams(defaults());
  static const char* ids[] = {"A0", "A1", "A2", "A3", "A4", "A5", "", "A9", "a0"};
  std::vector<RangeInput> msg;
  double stamp = 1000.0;
  Pose2D odom_pose;  // the robot's odometry: mostly smooth, sometimes anything
  double stuck_stamp = stamp;
  // The drivers' reorder window in front of the pipeline: fixed, derived from the rate, or off.
  ReorderBuffer<std::vector<RangeInput>> reorder(in.ConsumeBool() ? -1.0 : in.ConsumeFloatingPointInRange(0.0, 0.5),
                                                 defaults().time_jump_reset);
  OdometryTrack track;  // stuck stamps must not make it grow
  // The robot's odometry for a message: none, a smooth step, or fuzzed values.
  const auto odometry = [&](double at) -> std::optional<OdometryPose> {
    const int kind = in.ConsumeIntegralInRange(0, 3);
    if (kind == 0)
      return std::nullopt;
    if (kind == 3)
      return OdometryPose{{fuzzedDouble(in), fuzzedDouble(in), fuzzedDouble(in)}, fuzzedDouble(in)};
    if (in.ConsumeBool() && in.ConsumeBool())  // a driver whose stamp is stuck (at 0, or where it was)
      return OdometryPose{odom_pose, in.ConsumeBool() ? 0.0 : stuck_stamp};
    odom_pose.x += in.ConsumeFloatingPointInRange(-0.3, 0.3);
    odom_pose.y += in.ConsumeFloatingPointInRange(-0.3, 0.3);
    odom_pose.yaw += in.ConsumeFloatingPointInRange(-0.5, 0.5);
    return OdometryPose{odom_pose, at - (kind == 2 ? in.ConsumeFloatingPointInRange(0.0, 0.5) : 0.0)};
  };
  while (in.remaining_bytes() > 0)
  {
    const int op = in.ConsumeIntegralInRange(0, 14);
    if (op <= 8)
    {
      stamp = nextStamp(in, stamp);
      msg.resize(in.ConsumeIntegralInRange<std::size_t>(0, 16));
      for (RangeInput& r : msg)
      {
        r.anchor_id = in.ConsumeBool() ? std::string(ids[in.ConsumeIntegralInRange<std::size_t>(0, 8)])
                                       : in.ConsumeRandomLengthString(12);
        r.range = in.ConsumeBool() ? in.ConsumeFloatingPointInRange(0.0, 12.0) : fuzzedDouble(in);
      }
      const std::optional<OdometryPose> odom = odometry(stamp);
      if (odom && !track.add(odom->stamp, odom->pose))
        stuck_stamp = odom->stamp;
      if (track.size() > 100000)
        track.dropBefore(track.lastStamp() - 1.0);
      if (in.ConsumeBool())
        processUnlessRefused(p, stamp, msg, odom);
      else if (std::isfinite(stamp))  // through the drivers' reorder window
      {
        reorder.push(stamp, stamp, msg, [&](double s, const std::vector<RangeInput>& m) { processUnlessRefused(p, s, m, odom); });
        reorder.takeStrays();
        while (auto m = in.ConsumeBool() ? reorder.popReady() : reorder.popOldest())
          processUnlessRefused(p, m->first, m->second, odom);
      }
    }
    else if (op == 9)
    {
      PipelineParams q = defaults();
      q.mode = static_cast<FilterMode>(in.ConsumeIntegralInRange(0, 2));
      q.motion_model = static_cast<MotionModel>(in.ConsumeIntegralInRange(0, 1));
      for (const ScalarParameter& s : scalarParameters())  // every scalar parameter, from the one table
        if (in.ConsumeBool())
          s.field(q) = fuzzedDouble(in);
      if (in.ConsumeBool())
        q.anchor_bias.assign(in.ConsumeIntegralInRange<std::size_t>(0, 8), fuzzedDouble(in));
      if (in.ConsumeBool())  // whole groups or not, finite or not: validateFor decides
        q.range_model_uncertainty.assign(in.ConsumeIntegralInRange<std::size_t>(0, 16), fuzzedDouble(in));
      try
      {
        p.setParams(q);
      }
      catch (const ConfigError&)
      {
      }
    }
    else if (op == 10)
    {
      try
      {
        Eigen::Matrix2d cov;
        cov << fuzzedDouble(in), fuzzedDouble(in), fuzzedDouble(in), fuzzedDouble(in);
        p.resetToPose(fuzzedDouble(in), {fuzzedDouble(in), fuzzedDouble(in)}, cov);
      }
      catch (const ConfigError&)
      {
      }
    }
    else if (op == 11)
    {
      const double at = in.ConsumeBool() ? stamp + in.ConsumeFloatingPointInRange(0.0, 3.0) : fuzzedDouble(in);
      const Eigen::Vector4d x = p.state();
      const Eigen::Matrix4d P = p.covariance();
      checkFinite(p.predictTo(at, odometry(at)));
      if (!(p.state().cwiseEqual(x).all() || !x.allFinite()) || !(p.covariance().cwiseEqual(P).all() || !P.allFinite()))
      {
        std::fprintf(stderr, "predictTo(%g) changed the filter\n", at);
        std::abort();
      }
    }
    else if (op == 12)
    {
      try
      {
        p.setTagOffset({fuzzedDouble(in), fuzzedDouble(in)});
      }
      catch (const ConfigError&)
      {
      }
    }
    else
    {
      p.reset();
    }
  }
  if (p.counters().internal_errors != 0)
    std::abort();
  return 0;
}
