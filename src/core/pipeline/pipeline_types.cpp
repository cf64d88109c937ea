#include "uwb_novelty_ekf/pipeline/pipeline_types.h"

namespace uwb_novelty_ekf
{
const char* toString(RangeRejection cause)
{
  switch (cause)
  {
    case RangeRejection::kNone: return "none";
    case RangeRejection::kNonFinite: return "non_finite";
    case RangeRejection::kNonPositive: return "non_positive";
    case RangeRejection::kAboveMaxRange: return "above_max_range";
    case RangeRejection::kUnknownAnchor: return "unknown_anchor";
    case RangeRejection::kDuplicateAnchor: return "duplicate_anchor";
    case RangeRejection::kStaleStamp: return "stale_stamp";
    case RangeRejection::kInvalidStamp: return "invalid_stamp";
    case RangeRejection::kGated: return "gated";
    case RangeRejection::kCount: break;
  }
  return "unknown";
}

const char* toString(MessageOutcome outcome)
{
  switch (outcome)
  {
    case MessageOutcome::kUpdated: return "updated";
    case MessageOutcome::kInitialised: return "initialised";
    case MessageOutcome::kAwaitingInitialisation: return "awaiting_initialisation";
    case MessageOutcome::kEmpty: return "empty";
    case MessageOutcome::kStaleStamp: return "stale_stamp";
    case MessageOutcome::kInvalidStamp: return "invalid_stamp";
  }
  return "unknown";
}
}  // namespace uwb_novelty_ekf
