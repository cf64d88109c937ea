// Odometry-driven EKF over UWB ranges, on MRPT's CKalmanFilterCapable through
// ScalarRangeFilter like RangeEkf: the robot's wheel odometry is the action of the prediction, the ranges
// correct it one at a time with the same gate, innovation agreement and Huber weighting
// (weighRange). Ranges alone fix where the tag is; with the odometry the filter also
// knows which way the robot faces: the heading is in the state, observed through the
// motion (odometry increments must match the path the ranges trace) and through the tag's
// lever arm.
#pragma once

#include "uwb_novelty_ekf/filters/scalar_range_filter.h"

#include <Eigen/Core>

namespace uwb_novelty_ekf
{
/// Odometry increment between two poses of the robot's odom frame, in the base frame of
/// the first: forward dx, left dy (m), turn dyaw (rad, wrapped to [-pi, pi]).
struct OdometryIncrement
{
  double dx = 0.0, dy = 0.0, dyaw = 0.0;
};

/// The increment from odom pose (x0, y0, yaw0) to (x1, y1, yaw1).
OdometryIncrement odometryIncrement(double x0, double y0, double yaw0, double x1, double y1, double yaw1);

/// Variance growth of the odometry motion model (the translation- and rotation-proportional
/// terms of Probabilistic Robotics' odometry model, 5.4), per unit of motion so that it does
/// not depend on how often the odometry is integrated (a random walk per metre, not per
/// message): along the travel, across it, of the heading per radian turned and per metre
/// driven (drift from unequal wheels). A small floor per increment keeps Q positive definite
/// at rest.
struct OdometryNoise
{
  double along = 1e-3;             ///< m^2 per m travelled
  double across = 1e-3;            ///< m^2 per m travelled
  double heading_per_turn = 5e-3;  ///< rad^2 per rad turned
  double heading_per_metre = 1e-3; ///< rad^2 per m travelled
  double floor = 1e-10;            ///< m^2 and rad^2 per increment

  /// Throws ConfigError naming the first negative or non-finite term.
  void validate() const;
};

/// State [x, y, yaw]: the base's pose in the world frame. One runOneKalmanIteration() per
/// range (MRPT's scalar method, as RangeEkf); the first range of an epoch carries the
/// prediction by the epoch's odometry increment, and all ranges of an epoch are linearised
/// at the epoch's predicted state. The tag is at base + R(yaw) * tag_offset, at tag_height.
/// FEAT = 1 (OdometryErrorEkf): each anchor's range error is a state too (ScalarRangeFilter).
template <int FEAT>
class OdometryEkfT : public ScalarRangeFilter<3, 3, FEAT>
{
  using Filter = ScalarRangeFilter<3, 3, FEAT>;

public:
  using Vector3 = Eigen::Matrix<double, 3, 1>;
  using Matrix3 = Eigen::Matrix<double, 3, 3>;

  /// `range`: tag height and the range weighting (its accel_noise_density is not used).
  /// Throws ConfigError for invalid noise terms.
  OdometryEkfT(const EkfParams& range, const OdometryNoise& noise, const Eigen::Vector2d& tag_offset);

  /// Replaces the range weighting and the noise (validated by the caller) and the lever
  /// arm; they apply from the next epoch.
  void setParams(const EkfParams& range, const OdometryNoise& noise) { range_ = range; noise_ = noise; }
  void setTagOffset(const Eigen::Vector2d& tag_offset) { tag_offset_ = tag_offset; }
  const Eigen::Vector2d& tagOffset() const { return tag_offset_; }
  /// d tagPosition / d yaw at `base`: how the heading moves the tag.
  Eigen::Vector2d tagPositionYawDerivative(const Vector3& base) const;

  /// Sets state and covariance (the covariance is symmetrised and repaired if not PD; the
  /// heading wrapped). Range error states keep their means and covariance, not their
  /// covariance with the state.
  void reset(const Vector3& x, const Matrix3& P);

  /// Starts an epoch `dt` s after the last one: the robot moved by `increment` (its
  /// odometry) since then. The prediction is applied by the epoch's first update(), or by
  /// predictOnly(); `dt` ages the range error states (FEAT = 1).
  void beginEpoch(const OdometryIncrement& increment, double dt = 0.0);
  /// Applies the epoch's pending prediction without a range.
  void predictOnly();
  /// One range, as RangeEkf::update().
  RangeUpdate update(const Eigen::Vector3d& anchor, double corrected_range, double variance,
                     double nominal_variance = 0.0, const InnovationMemory& memory = {},
                     std::size_t anchor_index = 0);

  /// State and covariance as they would be after the pending prediction of this epoch.
  Vector3 state() const;
  Matrix3 covariance() const;
  /// The tag's position in the plane for a base pose.
  Eigen::Vector2d tagPosition(const Vector3& base) const;
  /// Predicted range to `anchor` from the predicted state of the current epoch.
  double predictedRange(const Eigen::Vector3d& anchor) const;

  /// The range error states (FEAT = 1) with their covariance with the tag's position, for
  /// the constant-velocity filter to take over, and taking over its.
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
  void OnPostIteration() override;
  Vector3 offsetFromLinearisation(const Vector3& x) const override;

  /// The motion model and its Jacobian and noise for `increment` from `x` (also for tests).
  static Vector3 move(const Vector3& x, const OdometryIncrement& increment);
  static Matrix3 moveJacobian(const Vector3& x, const OdometryIncrement& increment);
  Matrix3 moveNoise(const Vector3& x, const OdometryIncrement& increment) const;
  /// Range to `anchor` and its Jacobian at `x` (also for tests).
  double rangeAndJacobian(const Vector3& x, const Eigen::Vector3d& anchor, Eigen::Matrix<double, 1, 3>& H) const;

private:
  EkfParams range_;
  OdometryNoise noise_;
  Eigen::Vector2d tag_offset_;
  OdometryIncrement pending_;
  bool has_pending_ = false;  // an increment not yet applied in this epoch
};

using OdometryEkf = OdometryEkfT<0>;
using OdometryErrorEkf = OdometryEkfT<1>;
extern template class OdometryEkfT<0>;
extern template class OdometryEkfT<1>;
}  // namespace uwb_novelty_ekf
