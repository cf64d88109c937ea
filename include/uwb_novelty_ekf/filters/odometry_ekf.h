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
///
/// And the odometry's own persistent errors as states (0 = not modelled): a wheel-radius
/// error scales every distance, unequal wheels or a wrong wheelbase every turn, a drifting
/// gyro adds a heading rate; each differs from run to run (its prior sd) and changes
/// slowly (a random walk per sqrt(s): tyre pressure, load, temperature).
struct OdometryNoise
{
  double along = 1e-3;             ///< m^2 per m travelled
  double across = 1e-3;            ///< m^2 per m travelled
  double heading_per_turn = 5e-3;  ///< rad^2 per rad turned
  double heading_per_metre = 1e-3; ///< rad^2 per m travelled
  double floor = 1e-10;            ///< m^2 and rad^2 per increment
  /// Prior sd of the distance scale k_d: the odometry's travel is (1 + k_d) x the true one.
  double scale_sigma = 0.0;
  /// Prior sd of the turn scale k_t: the odometry's turn is (1 + k_t) x the true one + drift.
  double turn_scale_sigma = 0.0;
  /// rad/s, prior sd of the heading drift b: the odometry's turn gains b x dt. Per second,
  /// not per metre: a gyro-aided base drifts standing still, and per metre a wheel-diameter
  /// difference at a steady speed looks the same; the turn scale takes the turns.
  double drift_sigma = 0.0;
  double scale_walk = 0.0;       ///< 1/sqrt(s): random walk of k_d
  double turn_scale_walk = 0.0;  ///< 1/sqrt(s): random walk of k_t
  double drift_walk = 0.0;       ///< rad/s/sqrt(s): random walk of b

  /// Throws ConfigError naming the first negative or non-finite term.
  void validate() const;
  /// Any of the odometry's own errors modelled as states.
  bool errorStates() const { return scale_sigma > 0.0 || turn_scale_sigma > 0.0 || drift_sigma > 0.0; }
};

/// The odometry's own errors as the odometry model estimates them (OdometryNoise's
/// scale_sigma, turn_scale_sigma, drift_sigma > 0), each with its variance (0 where not
/// modelled): the odometry's travel is (1 + distance_scale) x the true travel, its turn
/// (1 + turn_scale) x the true turn + heading_drift x dt (rad/s).
struct OdometryErrorEstimate
{
  bool estimated = false;  ///< at least one of them is modelled
  double distance_scale = 0.0, distance_scale_variance = 0.0;
  double turn_scale = 0.0, turn_scale_variance = 0.0;
  double heading_drift = 0.0, heading_drift_variance = 0.0;
};

/// State [x, y, yaw]: the base's pose in the world frame. One runOneKalmanIteration() per
/// range (MRPT's scalar method, as RangeEkf); the first range of an epoch carries the
/// prediction by the epoch's odometry increment, and all ranges of an epoch are linearised
/// at the epoch's predicted state. The tag is at base + R(yaw) * tag_offset, at tag_height.
/// FEAT = 1: each anchor's range error is a state too (ScalarRangeFilter). ODO = true: the
/// state is [x, y, yaw, k_d, k_t, b], the odometry's errors (OdometryNoise), which the
/// prediction removes from each increment and the ranges observe through the path; a
/// component not modelled is a state known exactly (0, no variance), as the update keeps it.
/// They outlive reset() (a re-initialisation of the pose): they are the robot's, not the
/// estimate's.
template <int FEAT, bool ODO = false>
class OdometryEkfT : public ScalarRangeFilter<ODO ? 6 : 3, 3, FEAT>
{
  static constexpr int VEH = ODO ? 6 : 3;
  using Filter = ScalarRangeFilter<VEH, 3, FEAT>;

public:
  using Vector3 = Eigen::Matrix<double, 3, 1>;
  using Matrix3 = Eigen::Matrix<double, 3, 3>;
  using StateVector = typename Filter::StateVector;
  using StateMatrix = typename Filter::StateMatrix;

  /// `range`: tag height and the range weighting (its accel_noise_density is not used).
  /// Throws ConfigError for invalid noise terms.
  OdometryEkfT(const EkfParams& range, const OdometryNoise& noise, const Eigen::Vector2d& tag_offset);

  /// Replaces the range weighting and the noise (validated by the caller) and the lever
  /// arm; they apply from the next epoch. An odometry error newly modelled starts at its
  /// prior, one no longer modelled is 0 exactly.
  void setParams(const EkfParams& range, const OdometryNoise& noise);
  void setTagOffset(const Eigen::Vector2d& tag_offset) { tag_offset_ = tag_offset; }
  const Eigen::Vector2d& tagOffset() const { return tag_offset_; }
  /// d tagPosition / d yaw at `base`: how the heading moves the tag.
  Eigen::Vector2d tagPositionYawDerivative(const Vector3& base) const;

  /// Sets the pose and its covariance (the covariance is symmetrised and repaired if not
  /// PD; the heading wrapped). Range and odometry error states keep their means and
  /// covariance, not their covariance with the pose.
  void reset(const Vector3& x, const Matrix3& P);

  /// Starts an epoch `dt` s after the last one: the robot moved by `increment` (its
  /// odometry) since then. The prediction is applied by the epoch's first update(), or by
  /// predictOnly(); `dt` ages the error states and carries the heading drift.
  void beginEpoch(const OdometryIncrement& increment, double dt = 0.0);
  /// Applies the epoch's pending prediction without a range.
  void predictOnly();
  /// One range, as RangeEkf::update().
  RangeUpdate update(const Eigen::Vector3d& anchor, double corrected_range, double variance,
                     double nominal_variance = 0.0, const InnovationMemory& memory = {},
                     std::size_t anchor_index = 0);

  /// The pose and its covariance as they would be after the pending prediction of this epoch.
  Vector3 state() const;
  Matrix3 covariance() const;
  /// The odometry's errors (ODO), as estimated so far: `estimated` once the filter has
  /// predicted an epoch with them (the odometry model engaged).
  OdometryErrorEstimate odometryErrors() const;
  /// The odometry error states' means and covariance (ODO; zeros otherwise), and taking
  /// them over (a switch between MotionModels' variants), their covariance with the pose 0.
  std::pair<Vector3, Matrix3> odometryErrorStates() const;
  void setOdometryErrorStates(const Vector3& mean, const Matrix3& covariance);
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
  StateVector offsetFromLinearisation(const StateVector& x) const override;

  /// The motion model and its Jacobian and noise for `increment` over `dt` from `x` (also
  /// for tests): the increment with the odometry's errors in `x` removed (ODO).
  static StateVector move(const StateVector& x, const OdometryIncrement& increment, double dt = 0.0);
  static StateMatrix moveJacobian(const StateVector& x, const OdometryIncrement& increment, double dt = 0.0);
  StateMatrix moveNoise(const StateVector& x, const OdometryIncrement& increment, double dt = 0.0) const;
  /// Range to `anchor` and its Jacobian at `x` (also for tests).
  double rangeAndJacobian(const StateVector& x, const Eigen::Vector3d& anchor, Eigen::Matrix<double, 1, VEH>& H) const;

private:
  /// The increment as the robot moved: (dx, dy) / (1 + k_d), (dyaw - b dt) / (1 + k_t).
  static OdometryIncrement trueIncrement(const StateVector& x, const OdometryIncrement& u, double dt);
  /// Sets the odometry error states' priors for `noise` (ODO).
  void setOdometryErrorPriors(const OdometryNoise& old_noise, const OdometryNoise& noise);
  StateVector predictedState() const;

  EkfParams range_;
  OdometryNoise noise_;
  Eigen::Vector2d tag_offset_;
  OdometryIncrement pending_;
  double pending_dt_ = 0.0;
  bool has_pending_ = false;  // an increment not yet applied in this epoch
  bool has_predicted_ = false;  // an epoch has begun since construction (the model engaged)
};

using OdometryEkf = OdometryEkfT<0>;
extern template class OdometryEkfT<0, false>;
extern template class OdometryEkfT<1, false>;
extern template class OdometryEkfT<0, true>;
extern template class OdometryEkfT<1, true>;
}  // namespace uwb_novelty_ekf
