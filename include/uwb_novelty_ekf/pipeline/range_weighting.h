// The weighting stage: each valid range's variance and bias (static_variance, or the
// novelty maps of its effective score, plus the anchor's calibrated offset), and each
// anchor's memories of its recent innovations that the innovation agreement
// (agreement_memory) and the consistency check (consistency_window) read. The gate, the
// agreement and the Huber weighting themselves are the filters' (weighRange), applied in
// the update.
#pragma once

#include "uwb_novelty_ekf/configuration/parameters.h"
#include "uwb_novelty_ekf/filters/scalar_range_filter.h"
#include "uwb_novelty_ekf/pipeline/pipeline_types.h"
#include "uwb_novelty_ekf/pipeline/running_mean.h"

#include <vector>

namespace uwb_novelty_ekf
{
class RangeWeighting
{
public:
  explicit RangeWeighting(std::size_t anchor_count);

  /// Sets variance and bias of each valid range (`range_of_anchor` into `outcomes`) for
  /// the mode: static_variance and static_bias, or the maps of its effective score; the
  /// anchor's anchor_bias comes on top in every mode.
  static void assign(const PipelineParams& params, const std::vector<int>& range_of_anchor,
                     std::vector<RangeOutcome>& outcomes);
  /// The variance a range has without novelty, which the innovation agreement compares a
  /// raised one with: variance_min in the novelty modes; 0 in static mode (no agreement).
  static double nominalVariance(const PipelineParams& params);
  /// The bias the mode removes from a nominal range (on top of anchor_bias): static_bias,
  /// in novelty_full the bias at score 0 (walls and furniture bias even line-of-sight
  /// ranges), 0 in novelty_cov.
  static double nominalModeBias(const PipelineParams& params);
  /// The range anchor `a` reports at `distance` when nominal: the distance through its
  /// range error model, (1 + anchor_scale) x distance + anchor_bias + nominalModeBias.
  /// What the autoencoder gets for an anchor absent from a message: it was trained on the
  /// ranges as reported, not on distances.
  static double nominalRange(const PipelineParams& params, std::size_t a, double distance);

  /// The anchor's memories of its innovations moved to `stamp`, with the weight this range
  /// gets in each: the agreement's excess (agreement_memory, and only where the agreement
  /// applies: `nominal_variance` > 0) and the consistency check's NIS (consistency_window,
  /// every mode); nullptr where there is none. A fresh memory (first range, restart, clock
  /// jump; for the agreement also a long silence) starts at "agrees" (excess 0, NIS 1): an
  /// anchor is not de-weighted before its innovations have said so.
  InnovationMemory memories(std::size_t anchor, double stamp, const PipelineParams& params, double nominal_variance);
  /// Forgets the memories: innovations before a (re)initialisation were measured against
  /// another estimate.
  void restart();

private:
  std::vector<RunningMean> excess_;  // per anchor, m^2
  std::vector<RunningMean> nis_;     // per anchor
};
}  // namespace uwb_novelty_ekf
