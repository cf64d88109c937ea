// Constant-velocity EKF over UWB ranges, built on MRPT's CKalmanFilterCapable.
#pragma once

#include "uwb_novelty_ekf/filters/scalar_range_filter.h"

namespace uwb_novelty_ekf
{
/// State [x, y, vx, vy] in the world frame. One runOneKalmanIteration() per range, so that
/// each range has its own variance (MRPT asks for one R per iteration), in MRPT's
/// scalar-at-a-time method (kfEKFAlaDavison: P -= S K K^T, no dynamic-size matrices; a
/// third of the cost of kfEKFNaive, equal to it to 1e-9, tested); the first range
/// of an epoch carries the prediction over dt, the others use dt = 0 (no prediction).
/// All ranges of an epoch are linearised at the epoch's predicted state, which makes the
/// sequence of scalar updates exactly equal to one batch EKF update with a diagonal R.
/// FEAT = 1 (RangeErrorEkf): each anchor's range error is a state too (ScalarRangeFilter).
template <int FEAT>
class RangeEkfT : public ScalarRangeFilter<4, 1, FEAT>
{
  using Filter = ScalarRangeFilter<4, 1, FEAT>;

public:
  using Vector4 = Eigen::Matrix<double, 4, 1>;
  using Matrix4 = Eigen::Matrix<double, 4, 4>;

  explicit RangeEkfT(const EkfParams& params);

  /// Replaces the parameters (validated by the caller); applies from the next iteration.
  void setParams(const EkfParams& params) { params_ = params; }

  /// Sets state and covariance (covariance is symmetrised and repaired if not PD). Range
  /// error states keep their means and covariance, not their covariance with the state.
  void reset(const Vector4& x, const Matrix4& P);

  /// Starts an epoch dt seconds after the previous one. The prediction itself is applied
  /// by the epoch's first update(), or by predictOnly() when the epoch has no range.
  void beginEpoch(double dt);
  /// Applies the epoch's pending prediction without an observation.
  void predictOnly();
  /// One range update: `corrected_range` = raw range - bias, with its variance (m^2).
  /// `nominal_variance` > 0: the range's variance without novelty, for
  /// EkfParams::innovation_agreement (0: no such limit).
  /// `memory`: the anchor's memories of its recent innovations (InnovationMemory): the
  /// innovation agreement compares the raised variance with the excess memory instead of
  /// this innovation alone; the consistency check reads the NIS memory.
  /// `anchor_index`: whose range error state the range observes (FEAT = 1).
  RangeUpdate update(const Eigen::Vector3d& anchor, double corrected_range, double variance,
                     double nominal_variance = 0.0, const InnovationMemory& memory = {},
                     std::size_t anchor_index = 0);

  /// State and covariance as they would be after the pending prediction of this epoch.
  Vector4 state() const;
  Matrix4 covariance() const;
  /// The trace of covariance()'s position block, without the 4x4 products: a cheap bound
  /// on the position variance in any direction.
  double positionVarianceTrace() const;
  /// Predicted range to `anchor` from the predicted state of the current epoch.
  double predictedRange(const Eigen::Vector3d& anchor) const;

  /// The range error states (FEAT = 1), for the odometry filter to take over, and taking
  /// over the odometry filter's (their covariance with the tag's position kept).
  RangeErrorStates errorStates() const;
  void adoptErrorStates(const RangeErrorStates& errors);
  using Filter::clearErrorStates;

protected:
  using typename Filter::KFArray_ACT;
  using typename Filter::KFArray_VEH;
  using typename Filter::KFMatrix_VxV;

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

using RangeEkf = RangeEkfT<0>;
using RangeErrorEkf = RangeEkfT<1>;
extern template class RangeEkfT<0>;
extern template class RangeEkfT<1>;
}  // namespace uwb_novelty_ekf
