// Constant-velocity EKF over UWB ranges, built on MRPT's CKalmanFilterCapable.
#pragma once

#include "uwb_novelty_ekf/scalar_range_filter.h"

namespace uwb_novelty_ekf
{
struct EkfParams
{
  /// Spectral density of the white acceleration driving the constant-velocity model, per
  /// axis (m^2/s^3). Q over dt is q * [[dt^3/3, dt^2/2], [dt^2/2, dt]] per axis.
  double accel_noise_density = 0.5;
  /// z of the tag in the world frame (m): the robot moves in a plane.
  double tag_height = 0.0;
  /// Normalised innovation squared above which a range is rejected (1 degree of freedom;
  /// 25 = 5 sigma). 0 disables the gate (the paper). The default rejects gross outliers;
  /// the Huber weighting handles the rest, and the recovery rule
  /// (PipelineParams::recovery_timeout) keeps the gate from locking the filter out.
  double gate_threshold = 25.0;
  /// Huber threshold k in innovation standard deviations: a range whose innovation is
  /// r > k standard deviations is down-weighted (its variance inflated) so that it moves
  /// the estimate as far as an innovation of exactly k would. A single gross outlier then
  /// pulls the estimate by a bounded amount instead of metres. 0 disables it (the paper).
  double robust_threshold = 1.5;
  /// In [0, 1]: how far a range's raised (novelty) variance is limited to what its own
  /// innovation supports: the variance used is nominal + min(raised - nominal,
  /// max(0, innovation^2 - (H P H^T + nominal))) at 1 (the default), the raised one at 0
  /// (the paper), a blend between; the excess is the anchor's recent mean when update() is
  /// given one (PipelineParams::agreement_memory). A high score on an anchor that agrees
  /// with the estimate then does not de-weight it (an autoencoder can blame the wrong
  /// anchor): measured over six training seeds, it keeps the default Nov-EKF within 1.02x
  /// of the best baseline in every scenario with 6 and 5 anchors, and with its memory and
  /// score sharing with 4 (README, Results).
  double innovation_agreement = 1.0;
  // Bounds: PipelineParams::validate() (the one table of scalar parameters).
};

/// What happened to one range in update().
struct RangeUpdate
{
  bool applied = false;        ///< false: rejected by the NIS gate
  bool down_weighted = false;  ///< the robust (Huber) weighting inflated the variance
  double innovation = 0.0;     ///< m, corrected range minus predicted range
  double nis = 0.0;            ///< innovation^2 / S, with S from the range's own variance
  double variance = 0.0;       ///< m^2, the variance the update used (inflated when down-weighted)
};

/// The gate, the innovation agreement and the robust (Huber) weighting of one range, from
/// its innovation (m), H P_pred H^T (m^2), its variance and nominal variance (m^2) and the
/// anchor's optional excess memory (RangeEkf::update): what the update applies. One place
/// for every filter over ranges (RangeEkf, OdometryEkf).
RangeUpdate weighRange(const EkfParams& params, double innovation, double hph, double variance,
                       double nominal_variance, double* excess_memory, double memory_weight);

/// State [x, y, vx, vy] in the world frame. One runOneKalmanIteration() per range, so that
/// each range has its own variance (MRPT asks for one R per iteration), in MRPT's
/// scalar-at-a-time method (kfEKFAlaDavison: P -= S K K^T, no dynamic-size matrices; a
/// third of the cost of kfEKFNaive, equal to it to 1e-9, tested); the first range
/// of an epoch carries the prediction over dt, the others use dt = 0 (no prediction).
/// All ranges of an epoch are linearised at the epoch's predicted state, which makes the
/// sequence of scalar updates exactly equal to one batch EKF update with a diagonal R.
class RangeEkf : public ScalarRangeFilter<4, 1>
{
public:
  using Vector4 = Eigen::Matrix<double, 4, 1>;
  using Matrix4 = Eigen::Matrix<double, 4, 4>;

  explicit RangeEkf(const EkfParams& params);

  /// Replaces the parameters (validated by the caller); applies from the next iteration.
  void setParams(const EkfParams& params) { params_ = params; }

  /// Sets state and covariance (covariance is symmetrised and repaired if not PD).
  void reset(const Vector4& x, const Matrix4& P);

  /// Starts an epoch dt seconds after the previous one. The prediction itself is applied
  /// by the epoch's first update(), or by predictOnly() when the epoch has no range.
  void beginEpoch(double dt);
  /// Applies the epoch's pending prediction without an observation.
  void predictOnly();
  /// One range update: `corrected_range` = raw range - bias, with its variance (m^2).
  /// `nominal_variance` > 0: the range's variance without novelty, for
  /// EkfParams::innovation_agreement (0: no such limit).
  /// `excess_memory` (optional): the anchor's running mean of its innovations' excess
  /// innovation^2 - (H P H^T + nominal_variance), m^2, kept by the caller. It is moved
  /// towards this range's excess by `memory_weight` (0..1) and is then what the innovation
  /// agreement compares the raised variance with, instead of this innovation alone.
  RangeUpdate update(const Eigen::Vector3d& anchor, double corrected_range, double variance,
                     double nominal_variance = 0.0, double* excess_memory = nullptr, double memory_weight = 1.0);

  /// State and covariance as they would be after the pending prediction of this epoch.
  Vector4 state() const;
  Matrix4 covariance() const;
  /// Predicted range to `anchor` from the predicted state of the current epoch.
  double predictedRange(const Eigen::Vector3d& anchor) const;

protected:
  void OnGetAction(KFArray_ACT& out_u) const override;
  void OnTransitionModel(const KFArray_ACT& in_u, KFArray_VEH& inout_x, bool& out_skip) const override;
  void OnTransitionJacobian(KFMatrix_VxV& out_F) const override;
  void OnTransitionNoise(KFMatrix_VxV& out_Q) const override;

private:
  /// Range and its Jacobian at the linearisation point.
  void linearise(const Eigen::Vector3d& anchor);

  EkfParams params_;
  double pending_dt_ = 0.0;  // prediction not yet applied in this epoch
};
}  // namespace uwb_novelty_ekf
