#include "uwb_novelty_ekf/pipeline/range_weighting.h"

#include "uwb_novelty_ekf/novelty/novelty_mapping.h"

namespace uwb_novelty_ekf
{
RangeWeighting::RangeWeighting(std::size_t anchor_count) : excess_(anchor_count)
{
}

void RangeWeighting::assign(const PipelineParams& params, const std::vector<int>& range_of_anchor,
                            std::vector<RangeOutcome>& outcomes)
{
  for (std::size_t a = 0; a < range_of_anchor.size(); ++a)
  {
    if (range_of_anchor[a] < 0)
      continue;
    RangeOutcome& r = outcomes[static_cast<std::size_t>(range_of_anchor[a])];
    switch (params.mode)
    {
      case FilterMode::kStatic:
        r.variance = params.static_variance;
        r.bias = params.static_bias;
        break;
      case FilterMode::kNoveltyCov:
        r.variance = varianceFromScore(params.mapping, r.effective_score);
        r.bias = 0.0;
        break;
      case FilterMode::kNoveltyFull:
        r.variance = varianceFromScore(params.mapping, r.effective_score);
        r.bias = biasFromScore(params.mapping, r.effective_score);
        break;
    }
    r.bias += params.anchorBias(a);
  }
}

double RangeWeighting::nominalVariance(const PipelineParams& params)
{
  return params.mode == FilterMode::kStatic ? 0.0 : params.mapping.variance_min;
}

double* RangeWeighting::memory(std::size_t anchor, double stamp, double agreement_memory, double& weight)
{
  if (!(agreement_memory > 0.0))
    return nullptr;
  RunningMean& m = excess_[anchor];
  weight = m.advance(stamp, agreement_memory, 0.0);
  return &m.value;
}

void RangeWeighting::restart()
{
  for (RunningMean& m : excess_)
    m.valid = false;
}
}  // namespace uwb_novelty_ekf
