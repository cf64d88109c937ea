#include "uwb_novelty_ekf/pipeline/novelty_scorer.h"

#include <Eigen/LU>

#include <algorithm>
#include <cmath>

namespace uwb_novelty_ekf
{
NoveltyScorer::NoveltyScorer(std::optional<Autoencoder> model, const AnchorSet& anchors)
  : model_(std::move(model))
  , input_(anchors.size(), 0.0)
  , reconstruction_(anchors.size(), 0.0)
  , scores_(anchors.size(), 0.0)
  , shared_(anchors.size(), 0.0)
  , directions_(anchors.size(), Eigen::Vector2d::Zero())
  , smoothed_(anchors.size())
{
  if (model_)
    model_->checkAnchors(anchors.ids());
}

void NoveltyScorer::replaceModel(Autoencoder model, const AnchorSet& anchors)
{
  model.checkAnchors(anchors.ids());
  model_ = std::move(model);
  smoothed_.assign(smoothed_.size(), RunningMean{});
}

void NoveltyScorer::run(const AnchorSet& anchors, const PipelineParams& params,
                        const std::vector<int>& range_of_anchor, std::vector<RangeOutcome>& outcomes, double stamp,
                        const Eigen::Vector2d& tag)
{
  model_->run(input_.data(), reconstruction_.data(), scores_.data());
  const std::vector<double>& mapped = share(anchors, params, tag);
  for (std::size_t a = 0; a < anchors.size(); ++a)
  {
    if (range_of_anchor[a] < 0)
      continue;
    RangeOutcome& r = outcomes[static_cast<std::size_t>(range_of_anchor[a])];
    r.reconstructed = reconstruction_[a];
    r.score = scores_[a];
    r.effective_score = effectiveScore(a, mapped[a], stamp, params.mapping);
  }
}

const std::vector<double>& NoveltyScorer::share(const AnchorSet& anchors, const PipelineParams& params,
                                                const Eigen::Vector2d& tag)
{
  const double w = params.mapping.score_sharing;
  if (!(w > 0.0))
    return scores_;
  // Entries of the residual projector I - H (H^T H)^-1 H^T of a planar fix at the
  // predicted position: P_ij = [i == j] - h_i^T (H^T H)^-1 h_j, h_i the unit direction
  // (in the plane) from anchor i to the tag.
  const std::size_t n = anchors.size();
  Eigen::Matrix2d info = Eigen::Matrix2d::Zero();
  for (std::size_t a = 0; a < n; ++a)
  {
    const Eigen::Vector3d d = Eigen::Vector3d(tag[0], tag[1], params.ekf.tag_height) - anchors[a].position;
    directions_[a] = d.head<2>() / std::max(d.norm(), 1e-3);
    info += directions_[a] * directions_[a].transpose();
  }
  if (!(std::abs(info.determinant()) > 1e-9))
    return scores_;  // all anchors in one direction: no fix, nothing to compare
  const Eigen::Matrix2d covariance = info.inverse();
  const auto residual = [&](std::size_t i, std::size_t j) {
    return (i == j ? 1.0 : 0.0) - directions_[i].dot(covariance * directions_[j]);
  };
  for (std::size_t i = 0; i < n; ++i)
  {
    const double pii = residual(i, i);
    double shared = scores_[i];
    for (std::size_t j = 0; j < n; ++j)
    {
      const double pjj = residual(j, j), pij = residual(i, j);
      if (j != i && pii > 1e-9 && pjj > 1e-9)
        shared = std::max(shared, pij * pij / (pii * pjj) * scores_[j]);  // a NaN score stays on its anchor
    }
    shared_[i] = scores_[i] + w * (shared - scores_[i]);
  }
  return shared_;
}

double NoveltyScorer::effectiveScore(std::size_t anchor, double score, double stamp,
                                     const NoveltyMappingParams& mapping)
{
  const double tau = mapping.score_smoothing;
  if (!(tau > 0.0) || !std::isfinite(score))
    return score;  // a non-finite score stays maximally novel
  const double clipped = std::min(score, mapping.score_saturation);
  RunningMean& s = smoothed_[anchor];
  const double weight = s.advance(stamp, tau, clipped);  // restarted: the mean is this score
  s.value += weight * (clipped - s.value);
  // A single high score still counts in full (an outlier the gate missed).
  return std::max(s.value, score >= mapping.score_saturation ? score : 0.0);
}
}  // namespace uwb_novelty_ekf
