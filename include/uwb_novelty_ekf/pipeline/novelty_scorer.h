// The novelty stage: the autoencoder's input vector (every configured anchor), its
// reconstruction and per-anchor scores, the scores shared between anchors whose fault
// tests are confounded (score_sharing) and each anchor's smoothed score (score_smoothing):
// what the maps read.
#pragma once

#include "uwb_novelty_ekf/configuration/parameters.h"
#include "uwb_novelty_ekf/geometry/anchors.h"
#include "uwb_novelty_ekf/novelty/autoencoder.h"
#include "uwb_novelty_ekf/pipeline/pipeline_types.h"
#include "uwb_novelty_ekf/pipeline/running_mean.h"

#include <Eigen/Core>

#include <optional>
#include <vector>

namespace uwb_novelty_ekf
{
class NoveltyScorer
{
public:
  /// `model`: none for a pipeline that only runs static mode. Throws ModelError when the
  /// model's anchors differ from `anchors`.
  NoveltyScorer(std::optional<Autoencoder> model, const AnchorSet& anchors);

  bool hasModel() const { return model_.has_value(); }
  /// A new model from the next score() on; the smoothed scores (the old model's) restart.
  /// Throws ModelError, keeping the running model, when its anchors differ from `anchors`.
  void replaceModel(Autoencoder model, const AnchorSet& anchors);

  /// Runs the autoencoder and fills reconstructed, score and effective_score of each valid
  /// range (`range_of_anchor` into `outcomes`). An anchor without a valid range in this
  /// message gets `predicted_range(anchor)`, the range it would report at the filter's
  /// predicted state (RangeWeighting::nominalRange: through its range error model, as the
  /// network's training ranges were): that input is nominal by construction, so it neither
  /// raises nor hides the novelty of the anchors that did report, whether a driver sends
  /// all ranges in one message or one per message. `predicted_tag()`: the predicted tag position, which
  /// score_sharing needs (not called without it).
  template <class PredictedRange, class PredictedTag>
  void score(const AnchorSet& anchors, const PipelineParams& params, const std::vector<int>& range_of_anchor,
             std::vector<RangeOutcome>& outcomes, double stamp, PredictedRange predicted_range,
             PredictedTag predicted_tag);

private:
  void run(const AnchorSet& anchors, const PipelineParams& params, const std::vector<int>& range_of_anchor,
           std::vector<RangeOutcome>& outcomes, double stamp, const Eigen::Vector2d& tag);
  /// The scores the maps read: scores_, or shared_ when score_sharing > 0.
  const std::vector<double>& share(const AnchorSet& anchors, const PipelineParams& params, const Eigen::Vector2d& tag);
  double effectiveScore(std::size_t anchor, double score, double stamp, const NoveltyMappingParams& mapping);

  std::optional<Autoencoder> model_;
  // Per-message scratch, sized to the anchors once.
  std::vector<double> input_, reconstruction_, scores_;
  std::vector<double> shared_;                // the scores after sharing
  std::vector<Eigen::Vector2d> directions_;  // each anchor's direction to the tag (sharing)
  std::vector<RunningMean> smoothed_;         // per anchor (score_smoothing)
};

template <class PredictedRange, class PredictedTag>
void NoveltyScorer::score(const AnchorSet& anchors, const PipelineParams& params,
                          const std::vector<int>& range_of_anchor, std::vector<RangeOutcome>& outcomes, double stamp,
                          PredictedRange predicted_range, PredictedTag predicted_tag)
{
  for (std::size_t a = 0; a < anchors.size(); ++a)
    input_[a] = range_of_anchor[a] >= 0 ? outcomes[static_cast<std::size_t>(range_of_anchor[a])].range
                                        : predicted_range(a);
  Eigen::Vector2d tag = Eigen::Vector2d::Zero();
  if (params.mapping.score_sharing > 0.0)
    tag = predicted_tag();
  run(anchors, params, range_of_anchor, outcomes, stamp, tag);
}
}  // namespace uwb_novelty_ekf
