#include "uwb_novelty_ekf/pipeline/range_weighting.h"

#include "uwb_novelty_ekf/novelty/novelty_mapping.h"

namespace uwb_novelty_ekf
{
RangeWeighting::RangeWeighting(std::size_t anchor_count) : excess_(anchor_count), nis_(anchor_count)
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

double RangeWeighting::nominalModeBias(const PipelineParams& params)
{
  return params.mode == FilterMode::kNoveltyFull ? biasFromScore(params.mapping, 0.0)
         : params.mode == FilterMode::kStatic    ? params.static_bias
                                                 : 0.0;
}

double RangeWeighting::nominalRange(const PipelineParams& params, std::size_t a, double distance)
{
  return params.rangeScale(a) * distance + params.anchorBias(a) + nominalModeBias(params);
}

InnovationMemory RangeWeighting::memories(std::size_t anchor, double stamp, const PipelineParams& params,
                                          double nominal_variance)
{
  InnovationMemory memory;
  if (nominal_variance > 0.0 && params.agreement_memory > 0.0)
  {
    RunningMean& m = excess_[anchor];
    memory.excess_weight = m.advance(stamp, params.agreement_memory, 0.0);
    memory.excess = &m.value;
  }
  if (params.consistency_window >= 1.0 && params.ekf.consistency_threshold > 0.0)
  {
    RunningMean& m = nis_[anchor];
    memory.nis_weight = m.advanceByCount(stamp, params.consistency_window, 1.0);
    memory.nis = &m.value;
  }
  return memory;
}

void RangeWeighting::restart()
{
  for (RunningMean& m : excess_)
    m.valid = false;
  for (RunningMean& m : nis_)
    m.valid = false;
}
}  // namespace uwb_novelty_ekf
