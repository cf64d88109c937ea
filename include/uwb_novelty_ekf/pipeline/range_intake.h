// The first stage: what of a message may reach the filter. The message's stamp against
// the last accepted one (stale, a jump back, invalid), each range against the anchors and
// max_range, and the robot's odometry against the message's stamp.
#pragma once

#include "uwb_novelty_ekf/geometry/anchors.h"
#include "uwb_novelty_ekf/pipeline/pipeline_types.h"

#include <cstddef>
#include <limits>
#include <optional>
#include <vector>

namespace uwb_novelty_ekf
{
/// What the stamp of a message allows.
enum class StampVerdict
{
  kInvalid,   ///< not finite: the message is no instant
  kEmpty,     ///< no range at all
  kStale,     ///< older than the last accepted message, by at most time_jump_reset
  kTimeJump,  ///< older by more: a looping bag or a restarted clock (the filter starts over)
  kAccepted,  ///< not older than the last accepted message (or the first one)
};

/// The odometry, or none when it is non-finite, beyond 1e6 m or more than 1 s from `stamp`
/// (it is then not this epoch's odometry of a robot, and would overflow the fit's sums).
std::optional<OdometryPose> usableOdometry(const std::optional<OdometryPose>& odom, double stamp);

class RangeIntake
{
public:
  /// Marks a range whose anchor is not configured (anchorOfRange()).
  static constexpr std::size_t kUnknownAnchor = std::numeric_limits<std::size_t>::max();

  explicit RangeIntake(std::size_t anchor_count);

  StampVerdict checkStamp(double stamp, bool empty, double time_jump_reset) const;
  /// One outcome per input range, in input order: its anchor and value checked (the first
  /// valid range of an anchor is kept, a second one is a duplicate); the fields that later
  /// stages compute are NaN.
  void validate(const AnchorSet& anchors, const std::vector<RangeInput>& ranges, double max_range,
                std::vector<RangeOutcome>& outcomes);
  /// Every range of the message rejected for `cause` (a stamp that allows none).
  static void rejectAll(const std::vector<RangeInput>& ranges, RangeRejection cause,
                        std::vector<RangeOutcome>& outcomes);
  /// The message at `stamp` was accepted: later ones are checked against it.
  void accept(double stamp);

  /// Per anchor: the index of its valid range in this message's outcomes, or -1.
  const std::vector<int>& rangeOfAnchor() const { return range_of_anchor_; }
  /// Per outcome: its anchor's index, or kUnknownAnchor.
  const std::vector<std::size_t>& anchorOfRange() const { return anchor_of_range_; }
  bool hasLastStamp() const { return has_last_stamp_; }
  double lastStamp() const { return last_stamp_; }

private:
  bool has_last_stamp_ = false;
  double last_stamp_ = 0.0;
  std::vector<int> range_of_anchor_;
  std::vector<std::size_t> anchor_of_range_;
};
}  // namespace uwb_novelty_ekf
