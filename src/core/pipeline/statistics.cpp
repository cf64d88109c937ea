#include "uwb_novelty_ekf/pipeline/statistics.h"

#include "uwb_novelty_ekf/pipeline/range_intake.h"

#include <cmath>

namespace uwb_novelty_ekf
{
PipelineStatistics::PipelineStatistics(std::size_t anchor_count) : anchors_(anchor_count), drift_(anchor_count)
{
}

void PipelineStatistics::countRejectedMessage(const AnchorSet& anchors, const std::vector<RangeOutcome>& ranges)
{
  for (const RangeOutcome& r : ranges)
  {
    const auto cause = static_cast<std::size_t>(r.rejection);
    ++counters_.rejected[cause];
    if (const auto a = anchors.indexOf(r.anchor_id))
    {
      ++anchors_[*a].received;
      ++anchors_[*a].rejected[cause];
    }
  }
}

void PipelineStatistics::record(double stamp, const std::vector<RangeOutcome>& ranges,
                                const std::vector<std::size_t>& anchor_of_range, const PipelineParams& params)
{
  for (std::size_t i = 0; i < ranges.size(); ++i)
  {
    const RangeOutcome& r = ranges[i];
    const auto cause = static_cast<std::size_t>(r.rejection);
    if (r.rejection != RangeRejection::kNone)
      ++counters_.rejected[cause];
    if (anchor_of_range[i] == RangeIntake::kUnknownAnchor)
      continue;
    AnchorStatistics& s = anchors_[anchor_of_range[i]];
    ++s.received;
    if (r.rejection != RangeRejection::kNone)
      ++s.rejected[cause];
    if (r.used)
      ++s.used;
    if (r.inconsistent)
      ++s.inconsistent;
    if (r.rejection == RangeRejection::kNone || r.rejection == RangeRejection::kGated)
    {
      s.has_range = true;
      s.last_stamp = stamp;
      s.last_score = r.score;
      drift_.record(anchor_of_range[i], stamp, r.innovation, r.nis, params);
      if (std::isfinite(r.score))
      {
        s.score_sum += r.score;
        ++s.score_count;
      }
    }
  }
}
}  // namespace uwb_novelty_ekf
