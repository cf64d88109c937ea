#include "uwb_novelty_ekf/filters/scalar_range_filter.h"

#include <algorithm>
#include <cmath>

namespace uwb_novelty_ekf
{
RangeUpdate weighRange(const EkfParams& params, double innovation, double hph, double variance,
                       double nominal_variance, const InnovationMemory& memory)
{
  RangeUpdate u;
  u.innovation = innovation;
  const double a = params.innovation_agreement;
  double excess = u.innovation * u.innovation - (hph + nominal_variance);
  if (excess < 0.0)
    excess = 0.0;  // a NaN innovation stays NaN: it keeps the raised variance, and is gated
  if (memory.excess)
  {
    if (std::isfinite(excess))  // a NaN innovation leaves the memory as it was
      *memory.excess += memory.excess_weight * (excess - *memory.excess);
    excess = *memory.excess;
  }
  if (a > 0.0 && nominal_variance > 0.0 && variance > nominal_variance)
  {
    const double agreed = nominal_variance + std::min(variance - nominal_variance, excess);
    variance -= a * (variance - agreed);
  }
  const double unraised = variance;  // what the range's variance was before the consistency check
  if (memory.nis && params.consistency_threshold > 0.0)
  {
    // Against the anchor's nominal variance where there is one (the novelty modes): the
    // check asks whether the anchor's ranges are as good as a nominal range, whatever
    // the autoencoder made of them; the variance it calls for then competes with the
    // novelty's (the larger wins).
    const double reference = nominal_variance > 0.0 ? nominal_variance : variance;
    const double S = hph + reference;
    const double nis = u.innovation * u.innovation / S;
    if (std::isfinite(nis))
      *memory.nis += memory.nis_weight * (std::min(nis, kNisClip) - *memory.nis);
    if (*memory.nis > params.consistency_threshold)
    {
      const double matched = reference + (*memory.nis - params.consistency_threshold) * S;
      u.inconsistent = matched > variance;
      variance = std::max(variance, matched);
    }
  }
  const double S = hph + variance;
  const double nis = u.innovation * u.innovation / S;
  // Reported (and read by the covariance scaling) at the variance before the consistency
  // check: the raise de-weights the anchor, it does not make its ranges agree; the
  // reported covariance still owes the disagreement.
  u.nis = u.innovation * u.innovation / (hph + unraised);
  u.variance = variance;
  u.applied = !(params.gate_threshold > 0.0 && !(nis <= params.gate_threshold));  // a NaN NIS is gated
  const double k = params.robust_threshold;
  if (u.applied && k > 0.0 && nis > k * k)
  {
    // Huber: weight k / r on an innovation of r standard deviations. Inflating S by r / k
    // makes the correction K * innovation equal to that of an innovation of k sigma.
    const double r = std::sqrt(nis);
    u.variance = S * (r / k) - hph;
    u.down_weighted = true;
  }
  return u;
}
}  // namespace uwb_novelty_ekf
