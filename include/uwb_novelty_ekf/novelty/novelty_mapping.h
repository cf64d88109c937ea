// Mapping functions from a novelty score (normalised units) to the measurement variance
// (m^2) and the range bias (m) of the EKF correction step (paper, Sec. "Adaptive robot
// localization with EKF"). Both are rectified linear maps.
#pragma once

namespace uwb_novelty_ekf
{
struct NoveltyMappingParams
{
  // Variance ramp. The paper gives the clamp [0.001, 0.1] m^2 and says scores below about
  // 0.025 are "close to nominal"; it does not say where the ramp reaches 0.1. We put that
  // upper breakpoint at 0.10: four times the nominal threshold, above the highest average
  // score of any scenario in Table 1 (0.042), so an NLoS range reaches the ceiling only
  // when its score is well outside what the paper saw on average.
  double score_nominal = 0.025;    ///< at or below: variance_min
  double score_saturation = 0.10;  ///< at or above: variance_max
  double variance_min = 0.001;     ///< m^2
  double variance_max = 0.1;       ///< m^2

  // Bias: min(bias_slope * score + bias_offset, bias_max), paper's fitted values.
  double bias_slope = 0.885;   ///< m per unit of score
  double bias_offset = 0.115;  ///< m, the bias at zero score (walls bias even LoS ranges)
  double bias_max = 0.5;       ///< m

  /// s, time constant of each anchor's smoothed score, which the maps use instead of the
  /// single score when > 0: NLoS from a blocked anchor persists, so its scores stay high
  /// for seconds while a nominal anchor's scatter averages out; the maps then de-weight
  /// every range of a blocked anchor, not only its worst. Scores are clipped at
  /// score_saturation before smoothing, so that one gross outlier (which the gate takes)
  /// does not mark an anchor. 0: the single score, as in the paper.
  double score_smoothing = 1.0;

  /// 0..1. With few anchors one epoch's ranges cannot say which of two anchors is blocked:
  /// a bias on one leaves nearly the same residuals as a bias on the other (the
  /// correlation c_ij of their single-fault tests, at the predicted position, is close to
  /// 1; four anchors in a rectangle: median 0.97), and the autoencoder's reconstruction
  /// error, like any residual, may then blame the wrong one. Sharing gives anchor i the
  /// score max(s_i, max_j c_ij^2 s_j) (blended by this weight): a score is evidence against
  /// every anchor confounded with it, in proportion to the confounding. With six anchors
  /// around the area (c <= 0.5) a score shares at most a quarter. The innovation agreement
  /// with its memory (PipelineParams::agreement_memory) then keeps the raised variance only
  /// on the anchor whose recent innovations support it. 0: each anchor's own score, as in
  /// the paper, and the default since the consistency check (EkfParams::
  /// consistency_threshold) reads each anchor's innovation history itself: with it,
  /// sharing only de-weighted the good anchor confounded with a blocked one (4 anchors,
  /// scenario 9 of the lab: 10.2 cm shared, 9.3 cm not; doc/results.md).
  double score_sharing = 0.0;
  // Bounds: PipelineParams::validate() (the one table of scalar parameters).
};

/// Measurement variance for a score: variance_min up to score_nominal, a straight line up
/// to variance_max at score_saturation, variance_max beyond. A non-finite score (an
/// autoencoder that produced NaN) is treated as maximally novel.
double varianceFromScore(const NoveltyMappingParams& p, double score);

/// Range bias for a score: min(bias_slope * score + bias_offset, bias_max). A non-finite
/// score gives bias_max.
double biasFromScore(const NoveltyMappingParams& p, double score);
}  // namespace uwb_novelty_ekf
