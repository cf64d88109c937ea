#include "uwb_novelty_ekf/filters/scalar_range_filter.h"

#include <algorithm>
#include <cmath>

namespace uwb_novelty_ekf
{
RangeUpdate weighRange(const EkfParams& params, double innovation, double hph, double variance,
                       double nominal_variance, double* excess_memory, double memory_weight)
{
  RangeUpdate u;
  u.innovation = innovation;
  const double a = params.innovation_agreement;
  double excess = u.innovation * u.innovation - (hph + nominal_variance);
  if (excess < 0.0)
    excess = 0.0;  // a NaN innovation stays NaN: it keeps the raised variance, and is gated
  if (excess_memory)
  {
    if (std::isfinite(excess))  // a NaN innovation leaves the memory as it was
      *excess_memory += memory_weight * (excess - *excess_memory);
    excess = *excess_memory;
  }
  if (a > 0.0 && nominal_variance > 0.0 && variance > nominal_variance)
  {
    const double agreed = nominal_variance + std::min(variance - nominal_variance, excess);
    variance -= a * (variance - agreed);
  }
  const double S = hph + variance;
  u.nis = u.innovation * u.innovation / S;
  u.variance = variance;
  u.applied = !(params.gate_threshold > 0.0 && !(u.nis <= params.gate_threshold));  // a NaN NIS is gated
  const double k = params.robust_threshold;
  if (u.applied && k > 0.0 && u.nis > k * k)
  {
    // Huber: weight k / r on an innovation of r standard deviations. Inflating S by r / k
    // makes the correction K * innovation equal to that of an innovation of k sigma.
    const double r = std::sqrt(u.nis);
    u.variance = S * (r / k) - hph;
    u.down_weighted = true;
  }
  return u;
}
}  // namespace uwb_novelty_ekf
