#include "uwb_novelty_ekf/pipeline/range_intake.h"

#include "uwb_novelty_ekf/pipeline/reorder_buffer.h"

#include <algorithm>
#include <cmath>

namespace uwb_novelty_ekf
{
namespace
{
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// `r` as the outcome of `in` before any stage computed a field (in place: the outcome's
/// string keeps its buffer from message to message).
void setUnprocessed(RangeOutcome& r, const RangeInput& in, RangeRejection cause)
{
  r.anchor_id = in.anchor_id;
  r.range = in.range;
  r.reconstructed = r.score = r.effective_score = r.variance = r.bias = r.nis = r.innovation = kNaN;
  r.down_weighted = r.inconsistent = r.used = false;
  r.rejection = cause;
}
}  // namespace

std::optional<OdometryPose> usableOdometry(const std::optional<OdometryPose>& odom, double stamp)
{
  constexpr double kMaxCoordinate = 1e6;  // m
  constexpr double kMaxOffset = 1.0;      // s between the odometry's stamp and the ranges'
  if (odom && std::isfinite(odom->pose.yaw) && std::abs(odom->pose.x) <= kMaxCoordinate &&
      std::abs(odom->pose.y) <= kMaxCoordinate && std::abs(odom->stamp - stamp) <= kMaxOffset)
    return odom;
  return std::nullopt;
}

RangeIntake::RangeIntake(std::size_t anchor_count) : range_of_anchor_(anchor_count, -1)
{
}

StampVerdict RangeIntake::checkStamp(double stamp, bool empty, double time_jump_reset) const
{
  if (!std::isfinite(stamp))
    return StampVerdict::kInvalid;
  if (empty)
    return StampVerdict::kEmpty;
  if (has_last_stamp_ && stamp < last_stamp_)
    return isFarBehind(last_stamp_, stamp, time_jump_reset) ? StampVerdict::kTimeJump : StampVerdict::kStale;
  return StampVerdict::kAccepted;
}

void RangeIntake::validate(const AnchorSet& anchors, const std::vector<RangeInput>& ranges, double max_range,
                           std::vector<RangeOutcome>& outcomes)
{
  std::fill(range_of_anchor_.begin(), range_of_anchor_.end(), -1);
  anchor_of_range_.resize(ranges.size());
  outcomes.resize(ranges.size());  // the caller's size already, but this stage may not assume it
  for (std::size_t i = 0; i < ranges.size(); ++i)
  {
    const RangeInput& in = ranges[i];
    RangeOutcome& r = outcomes[i];
    setUnprocessed(r, in, RangeRejection::kNone);
    const auto a = anchors.indexOf(in.anchor_id);
    anchor_of_range_[i] = a ? *a : kUnknownAnchor;
    if (!a)
      r.rejection = RangeRejection::kUnknownAnchor;
    else if (!std::isfinite(in.range))
      r.rejection = RangeRejection::kNonFinite;
    else if (!(in.range > 0.0))
      r.rejection = RangeRejection::kNonPositive;
    else if (in.range > max_range)
      r.rejection = RangeRejection::kAboveMaxRange;
    else if (range_of_anchor_[*a] >= 0)
      r.rejection = RangeRejection::kDuplicateAnchor;
    else
      range_of_anchor_[*a] = static_cast<int>(i);
  }
}

void RangeIntake::rejectAll(const std::vector<RangeInput>& ranges, RangeRejection cause,
                            std::vector<RangeOutcome>& outcomes)
{
  outcomes.resize(ranges.size());
  for (std::size_t i = 0; i < ranges.size(); ++i)
    setUnprocessed(outcomes[i], ranges[i], cause);
}

void RangeIntake::accept(double stamp)
{
  has_last_stamp_ = true;
  last_stamp_ = stamp;
}
}  // namespace uwb_novelty_ekf
