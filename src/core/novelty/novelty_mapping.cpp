#include "uwb_novelty_ekf/novelty/novelty_mapping.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace uwb_novelty_ekf
{
double varianceFromScore(const NoveltyMappingParams& p, double score)
{
  if (!std::isfinite(score) || score >= p.score_saturation)
    return p.variance_max;
  if (score <= p.score_nominal)
    return p.variance_min;
  const double t = (score - p.score_nominal) / (p.score_saturation - p.score_nominal);
  return p.variance_min + t * (p.variance_max - p.variance_min);
}

double biasFromScore(const NoveltyMappingParams& p, double score)
{
  if (!std::isfinite(score))
    return p.bias_max;
  return std::min(p.bias_slope * score + p.bias_offset, p.bias_max);
}
}  // namespace uwb_novelty_ekf
