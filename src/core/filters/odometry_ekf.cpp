#include "uwb_novelty_ekf/filters/odometry_ekf.h"

#include "uwb_novelty_ekf/geometry/base_frame.h"  // wrapAngle
#include "uwb_novelty_ekf/errors.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace uwb_novelty_ekf
{
OdometryIncrement odometryIncrement(double x0, double y0, double yaw0, double x1, double y1, double yaw1)
{
  const double c = std::cos(yaw0), s = std::sin(yaw0), dx = x1 - x0, dy = y1 - y0;
  return {c * dx + s * dy, -s * dx + c * dy, wrapAngle(yaw1 - yaw0)};
}

void OdometryNoise::validate() const
{
  const std::pair<const char*, double> terms[] = {{"along", along},
                                                  {"across", across},
                                                  {"heading_per_turn", heading_per_turn},
                                                  {"heading_per_metre", heading_per_metre},
                                                  {"floor", floor}};
  for (const auto& [name, value] : terms)
    if (!(value >= 0.0) || !std::isfinite(value))
      throw ConfigError(std::string("odometry noise '") + name + "' must be finite and >= 0");
}

template <int FEAT>
OdometryEkfT<FEAT>::OdometryEkfT(const EkfParams& range, const OdometryNoise& noise, const Eigen::Vector2d& tag_offset)
  : range_(range), noise_(noise), tag_offset_(tag_offset)
{
  noise_.validate();
  if (!tag_offset_.allFinite())
    throw ConfigError("tag_offset must be finite");
  reset(Vector3::Zero(), Matrix3::Identity());
}

template <int FEAT>
void OdometryEkfT<FEAT>::reset(const Vector3& x, const Matrix3& P)
{
  this->setVehicle(Vector3(x[0], x[1], wrapAngle(x[2])), P);
  this->keepCovarianceSymmetricPositiveDefinite();
  has_pending_ = false;
  this->linearisation_point_ = state();
}

template <int FEAT>
void OdometryEkfT<FEAT>::beginEpoch(const OdometryIncrement& increment, double dt)
{
  this->keepCovarianceSymmetricPositiveDefinite();
  if constexpr (Filter::kErrorStates)
    this->propagateErrorStates(dt, range_);
  pending_ = increment;
  has_pending_ = true;
  this->linearisation_point_ = state();
}

template <int FEAT>
void OdometryEkfT<FEAT>::predictOnly()
{
  if (!has_pending_)
    return;
  this->runPredictionOnly();
  has_pending_ = false;
}

template <int FEAT>
RangeUpdate OdometryEkfT<FEAT>::update(const Eigen::Vector3d& anchor, double corrected_range, double variance,
                                      double nominal_variance, const InnovationMemory& memory, std::size_t anchor_index)
{
  this->h0_ = rangeAndJacobian(this->linearisation_point_, anchor, this->H0_);
  const Vector3 x = state();
  const Vector3 ht = this->H0_.transpose();
  const double hph = ht.dot(covariance() * ht);
  // The vehicle's predicted covariance with the error states is F times the stored one.
  const Vector3 fth = has_pending_ ? Vector3(moveJacobian(this->storedState(), pending_).transpose() * ht) : ht;
  const RangeUpdate u =
      this->weighAndRun(range_, x, hph, corrected_range, variance, nominal_variance, memory, anchor_index, fth);
  has_pending_ = false;
  return u;
}

template <int FEAT>
typename OdometryEkfT<FEAT>::Vector3 OdometryEkfT<FEAT>::state() const
{
  const Vector3 x = this->storedState();
  return has_pending_ ? move(x, pending_) : x;
}

template <int FEAT>
typename OdometryEkfT<FEAT>::Matrix3 OdometryEkfT<FEAT>::covariance() const
{
  const Matrix3 P = this->storedCovariance();
  if (!has_pending_)
    return P;
  const Vector3 x = this->storedState();
  const Matrix3 F = moveJacobian(x, pending_);
  return F * P * F.transpose() + moveNoise(x, pending_);
}

template <int FEAT>
Eigen::Vector2d OdometryEkfT<FEAT>::tagPosition(const Vector3& base) const
{
  const double c = std::cos(base[2]), s = std::sin(base[2]);
  return {base[0] + c * tag_offset_.x() - s * tag_offset_.y(), base[1] + s * tag_offset_.x() + c * tag_offset_.y()};
}

template <int FEAT>
Eigen::Vector2d OdometryEkfT<FEAT>::tagPositionYawDerivative(const Vector3& base) const
{
  const double c = std::cos(base[2]), s = std::sin(base[2]);
  return {-s * tag_offset_.x() - c * tag_offset_.y(), c * tag_offset_.x() - s * tag_offset_.y()};
}

template <int FEAT>
double OdometryEkfT<FEAT>::predictedRange(const Eigen::Vector3d& anchor) const
{
  const Eigen::Vector2d tag = tagPosition(this->linearisation_point_);
  return (Eigen::Vector3d(tag.x(), tag.y(), range_.tag_height) - anchor).norm();
}

template <int FEAT>
typename OdometryEkfT<FEAT>::Vector3 OdometryEkfT<FEAT>::move(const Vector3& x, const OdometryIncrement& u)
{
  const double c = std::cos(x[2]), s = std::sin(x[2]);
  return {x[0] + c * u.dx - s * u.dy, x[1] + s * u.dx + c * u.dy, wrapAngle(x[2] + u.dyaw)};
}

template <int FEAT>
typename OdometryEkfT<FEAT>::Matrix3 OdometryEkfT<FEAT>::moveJacobian(const Vector3& x, const OdometryIncrement& u)
{
  const double c = std::cos(x[2]), s = std::sin(x[2]);
  Matrix3 F = Matrix3::Identity();
  F(0, 2) = -s * u.dx - c * u.dy;
  F(1, 2) = c * u.dx - s * u.dy;
  return F;
}

template <int FEAT>
typename OdometryEkfT<FEAT>::Matrix3 OdometryEkfT<FEAT>::moveNoise(const Vector3& x, const OdometryIncrement& u) const
{
  // In the base frame of the increment's start (along, across, heading), rotated into the
  // world frame: an error along the travel stays along it whichever way the robot faces.
  const double travel = std::hypot(u.dx, u.dy), turn = std::abs(u.dyaw);
  const double along = noise_.along * travel + noise_.floor, across = noise_.across * travel + noise_.floor;
  const double c = std::cos(x[2]), s = std::sin(x[2]);
  Matrix3 Q = Matrix3::Zero();
  Q(0, 0) = c * c * along + s * s * across;
  Q(1, 1) = s * s * along + c * c * across;
  Q(0, 1) = Q(1, 0) = c * s * (along - across);
  Q(2, 2) = noise_.heading_per_turn * turn + noise_.heading_per_metre * travel + noise_.floor;
  return Q;
}

template <int FEAT>
double OdometryEkfT<FEAT>::rangeAndJacobian(const Vector3& x, const Eigen::Vector3d& anchor,
                                     Eigen::Matrix<double, 1, 3>& H) const
{
  const Eigen::Vector2d tag = tagPosition(x);
  const Eigen::Vector3d d(tag.x() - anchor.x(), tag.y() - anchor.y(), range_.tag_height - anchor.z());
  const double h = d.norm(), r = std::max(h, kMinRangeForJacobian);
  // d tag / d yaw = R'(yaw) * tag_offset: the lever arm makes the heading observable.
  const Eigen::Vector2d dt = tagPositionYawDerivative(x);
  H << d.x() / r, d.y() / r, (d.x() * dt.x() + d.y() * dt.y()) / r;
  return h;
}

template <int FEAT>
void OdometryEkfT<FEAT>::OnGetAction(KFArray_ACT& out_u) const
{
  out_u[0] = pending_.dx;
  out_u[1] = pending_.dy;
  out_u[2] = pending_.dyaw;
}

template <int FEAT>
void OdometryEkfT<FEAT>::OnTransitionModel(const KFArray_ACT& in_u, KFArray_VEH& inout_x, bool& out_skip) const
{
  out_skip = !has_pending_;  // later ranges of an epoch: the covariance must not change
  if (out_skip)
    return;
  const Vector3 x = move(Vector3(inout_x[0], inout_x[1], inout_x[2]), OdometryIncrement{in_u[0], in_u[1], in_u[2]});
  for (int i = 0; i < 3; ++i)
    inout_x[i] = x[i];
}

template <int FEAT>
void OdometryEkfT<FEAT>::OnTransitionJacobian(KFMatrix_VxV& out_F) const
{
  out_F.asEigen() = moveJacobian(this->storedState(), pending_);
}

template <int FEAT>
void OdometryEkfT<FEAT>::OnTransitionNoise(KFMatrix_VxV& out_Q) const
{
  out_Q.asEigen() = moveNoise(this->storedState(), pending_);
}

template <int FEAT>
void OdometryEkfT<FEAT>::OnPostIteration()
{
  this->m_xkk[2] = wrapAngle(this->m_xkk[2]);
  Filter::OnPostIteration();
}

template <int FEAT>
typename OdometryEkfT<FEAT>::Vector3 OdometryEkfT<FEAT>::offsetFromLinearisation(const Vector3& x) const
{
  // The heading difference wrapped, so that a state just across +-pi is not 2 pi away.
  Vector3 dx = x - this->linearisation_point_;
  dx[2] = wrapAngle(dx[2]);
  return dx;
}
template <int FEAT>
RangeErrorStates OdometryEkfT<FEAT>::errorStates() const
{
  // The tag's position is base + R(yaw) offset, predicted by the pending increment.
  const Vector3 x = state();
  Eigen::Matrix<double, 2, 3> J;
  J << 1.0, 0.0, 0.0, 0.0, 1.0, 0.0;
  J.col(2) = tagPositionYawDerivative(x);
  if (has_pending_)
    J = J * moveJacobian(this->storedState(), pending_);
  return this->exportErrorStates(J);
}

template <int FEAT>
void OdometryEkfT<FEAT>::adoptErrorStates(const RangeErrorStates& errors)
{
  // The base is the tag minus the lever arm at an independent heading (engage): its
  // position's covariance with the errors is the tag's, the heading's none.
  Eigen::Matrix<double, 3, Eigen::Dynamic> cross = Eigen::Matrix<double, 3, Eigen::Dynamic>::Zero(3, errors.mean.size());
  cross.topRows(2) = errors.position_cross;
  Filter::adoptErrorStates(errors, cross);
}

template class OdometryEkfT<0>;
template class OdometryEkfT<1>;
}  // namespace uwb_novelty_ekf
