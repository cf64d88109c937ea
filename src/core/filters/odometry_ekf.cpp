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
                                                  {"floor", floor},
                                                  {"scale_sigma", scale_sigma},
                                                  {"turn_scale_sigma", turn_scale_sigma},
                                                  {"drift_sigma", drift_sigma},
                                                  {"scale_walk", scale_walk},
                                                  {"turn_scale_walk", turn_scale_walk},
                                                  {"drift_walk", drift_walk}};
  for (const auto& [name, value] : terms)
    if (!(value >= 0.0) || !std::isfinite(value))
      throw ConfigError(std::string("odometry noise '") + name + "' must be finite and >= 0");
}

namespace
{
// The odometry error states: index in the state, prior sd and walk of each.
struct OdometryErrorTerm
{
  int index;
  double OdometryNoise::*sigma;
  double OdometryNoise::*walk;
};
constexpr OdometryErrorTerm kOdometryErrorTerms[] = {
    {3, &OdometryNoise::scale_sigma, &OdometryNoise::scale_walk},
    {4, &OdometryNoise::turn_scale_sigma, &OdometryNoise::turn_scale_walk},
    {5, &OdometryNoise::drift_sigma, &OdometryNoise::drift_walk},
};
// 1 + k is kept at least this: a scale error of -50 % is no odometry (the estimate
// diverged), and the correction must not divide by ~0.
constexpr double kMinScale = 0.5;
// |k_d|, |k_t| are projected into this after each update, inside the region where the
// clamp above does not act: there the Jacobian is alive and the ranges can bring a state
// back (a frozen odometry stream drove k_d to -1.3, where it stuck). 45 % is far beyond
// any wheel or wheelbase error.
constexpr double kMaxScaleError = 0.45;
}  // namespace

template <int FEAT, bool ODO>
OdometryEkfT<FEAT, ODO>::OdometryEkfT(const EkfParams& range, const OdometryNoise& noise,
                                      const Eigen::Vector2d& tag_offset)
  : range_(range), noise_(noise), tag_offset_(tag_offset)
{
  noise_.validate();
  if (!tag_offset_.allFinite())
    throw ConfigError("tag_offset must be finite");
  reset(Vector3::Zero(), Matrix3::Identity());
  if constexpr (ODO)
    setOdometryErrorPriors(OdometryNoise{}, noise_);
}

template <int FEAT, bool ODO>
void OdometryEkfT<FEAT, ODO>::setParams(const EkfParams& range, const OdometryNoise& noise)
{
  range_ = range;
  if constexpr (ODO)
    setOdometryErrorPriors(noise_, noise);
  noise_ = noise;
}

template <int FEAT, bool ODO>
void OdometryEkfT<FEAT, ODO>::setOdometryErrorPriors(const OdometryNoise& old_noise, const OdometryNoise& noise)
{
  auto P = this->m_pkk.asEigen();
  for (const OdometryErrorTerm& term : kOdometryErrorTerms)
  {
    const double sigma = noise.*term.sigma;
    const bool was = old_noise.*term.sigma > 0.0 && !this->exact_[term.index];
    if (sigma > 0.0 && was)
      continue;  // modelled before and now: its estimate goes on
    // Newly modelled: its prior; no longer modelled: 0, known exactly.
    this->m_xkk[term.index] = 0.0;
    P.row(term.index).setZero();
    P.col(term.index).setZero();
    P(term.index, term.index) = sigma * sigma;
    this->exact_[term.index] = !(sigma > 0.0);
  }
}

template <int FEAT, bool ODO>
void OdometryEkfT<FEAT, ODO>::reset(const Vector3& x, const Matrix3& P)
{
  StateVector full = this->storedState();
  StateMatrix full_P = this->storedCovariance();
  full.template head<3>() = Vector3(x[0], x[1], wrapAngle(x[2]));
  full_P.template topLeftCorner<3, 3>() = P;
  if constexpr (ODO)
  {
    full_P.template topRightCorner<3, 3>().setZero();
    full_P.template bottomLeftCorner<3, 3>().setZero();
  }
  this->setVehicle(full, full_P);
  this->keepCovarianceSymmetricPositiveDefinite();
  has_pending_ = false;
  this->linearisation_point_ = predictedState();
}

template <int FEAT, bool ODO>
void OdometryEkfT<FEAT, ODO>::beginEpoch(const OdometryIncrement& increment, double dt)
{
  this->keepCovarianceSymmetricPositiveDefinite();
  if constexpr (Filter::kErrorStates)
    this->propagateErrorStates(dt, range_);
  pending_ = increment;
  pending_dt_ = dt;
  has_pending_ = true;
  has_predicted_ = true;
  this->linearisation_point_ = predictedState();
}

template <int FEAT, bool ODO>
void OdometryEkfT<FEAT, ODO>::predictOnly()
{
  if (!has_pending_)
    return;
  this->runPredictionOnly();
  has_pending_ = false;
}

template <int FEAT, bool ODO>
RangeUpdate OdometryEkfT<FEAT, ODO>::update(const Eigen::Vector3d& anchor, double corrected_range, double variance,
                                           double nominal_variance, const InnovationMemory& memory,
                                           std::size_t anchor_index)
{
  this->h0_ = rangeAndJacobian(this->linearisation_point_, anchor, this->H0_);
  const StateVector x = predictedState();
  const StateVector ht = this->H0_.transpose();
  StateMatrix P = this->storedCovariance();
  StateVector fth = ht;  // the vehicle's predicted covariance with the error states is F times the stored one
  if (has_pending_)
  {
    const StateVector stored = this->storedState();
    const StateMatrix F = moveJacobian(stored, pending_, pending_dt_);
    P = F * P * F.transpose() + moveNoise(stored, pending_, pending_dt_);
    fth = F.transpose() * ht;
  }
  const double hph = ht.dot(P * ht);
  const RangeUpdate u =
      this->weighAndRun(range_, x, hph, corrected_range, variance, nominal_variance, memory, anchor_index, fth);
  has_pending_ = false;
  return u;
}

template <int FEAT, bool ODO>
typename OdometryEkfT<FEAT, ODO>::StateVector OdometryEkfT<FEAT, ODO>::predictedState() const
{
  const StateVector x = this->storedState();
  return has_pending_ ? move(x, pending_, pending_dt_) : x;
}

template <int FEAT, bool ODO>
typename OdometryEkfT<FEAT, ODO>::Vector3 OdometryEkfT<FEAT, ODO>::state() const
{
  return predictedState().template head<3>();
}

template <int FEAT, bool ODO>
typename OdometryEkfT<FEAT, ODO>::Matrix3 OdometryEkfT<FEAT, ODO>::covariance() const
{
  const StateMatrix P = this->storedCovariance();
  if (!has_pending_)
    return P.template topLeftCorner<3, 3>();
  const StateVector x = this->storedState();
  const StateMatrix F = moveJacobian(x, pending_, pending_dt_);
  return (F * P * F.transpose() + moveNoise(x, pending_, pending_dt_)).template topLeftCorner<3, 3>();
}

template <int FEAT, bool ODO>
OdometryErrorEstimate OdometryEkfT<FEAT, ODO>::odometryErrors() const
{
  OdometryErrorEstimate e;
  if constexpr (ODO)
  {
    e.estimated = noise_.errorStates() && has_predicted_;
    const auto& P = this->m_pkk;
    e.distance_scale = this->m_xkk[3];
    e.distance_scale_variance = P(3, 3);
    e.turn_scale = this->m_xkk[4];
    e.turn_scale_variance = P(4, 4);
    e.heading_drift = this->m_xkk[5];
    e.heading_drift_variance = P(5, 5);
  }
  return e;
}

template <int FEAT, bool ODO>
std::pair<typename OdometryEkfT<FEAT, ODO>::Vector3, typename OdometryEkfT<FEAT, ODO>::Matrix3>
OdometryEkfT<FEAT, ODO>::odometryErrorStates() const
{
  if constexpr (ODO)
    return {this->storedState().template tail<3>(), this->storedCovariance().template bottomRightCorner<3, 3>()};
  else
    return {Vector3::Zero(), Matrix3::Zero()};
}

template <int FEAT, bool ODO>
void OdometryEkfT<FEAT, ODO>::setOdometryErrorStates(const Vector3& mean, const Matrix3& covariance)
{
  if constexpr (ODO)
  {
    auto P = this->m_pkk.asEigen();
    for (int i = 0; i < 3; ++i)
    {
      if (this->exact_[3 + i] || !(covariance(i, i) > 0.0))
        continue;  // not modelled here (stays 0), or not before (keeps its prior)
      this->m_xkk[3 + i] = mean[i];
      P.row(3 + i).setZero();
      P.col(3 + i).setZero();
      for (int j = 0; j < 3; ++j)
        if (!this->exact_[3 + j] && covariance(j, j) > 0.0)
          P(3 + i, 3 + j) = P(3 + j, 3 + i) = covariance(i, j);
    }
    this->keepCovarianceSymmetricPositiveDefinite();
  }
}

template <int FEAT, bool ODO>
Eigen::Vector2d OdometryEkfT<FEAT, ODO>::tagPosition(const Vector3& base) const
{
  const double c = std::cos(base[2]), s = std::sin(base[2]);
  return {base[0] + c * tag_offset_.x() - s * tag_offset_.y(), base[1] + s * tag_offset_.x() + c * tag_offset_.y()};
}

template <int FEAT, bool ODO>
Eigen::Vector2d OdometryEkfT<FEAT, ODO>::tagPositionYawDerivative(const Vector3& base) const
{
  const double c = std::cos(base[2]), s = std::sin(base[2]);
  return {-s * tag_offset_.x() - c * tag_offset_.y(), c * tag_offset_.x() - s * tag_offset_.y()};
}

template <int FEAT, bool ODO>
double OdometryEkfT<FEAT, ODO>::predictedRange(const Eigen::Vector3d& anchor) const
{
  const Eigen::Vector2d tag = tagPosition(this->linearisation_point_.template head<3>());
  return (Eigen::Vector3d(tag.x(), tag.y(), range_.tag_height) - anchor).norm();
}

template <int FEAT, bool ODO>
OdometryIncrement OdometryEkfT<FEAT, ODO>::trueIncrement(const StateVector& x, const OdometryIncrement& u, double dt)
{
  if constexpr (!ODO)
    return u;
  else
  {
    const double scale = std::max(1.0 + x[3], kMinScale), turn = std::max(1.0 + x[4], kMinScale);
    return {u.dx / scale, u.dy / scale, (u.dyaw - x[5] * dt) / turn};
  }
}

template <int FEAT, bool ODO>
typename OdometryEkfT<FEAT, ODO>::StateVector OdometryEkfT<FEAT, ODO>::move(const StateVector& x,
                                                                          const OdometryIncrement& increment, double dt)
{
  const OdometryIncrement u = trueIncrement(x, increment, dt);
  const double c = std::cos(x[2]), s = std::sin(x[2]);
  StateVector out = x;  // the odometry's errors are random walks: their mean stays
  out[0] = x[0] + c * u.dx - s * u.dy;
  out[1] = x[1] + s * u.dx + c * u.dy;
  out[2] = wrapAngle(x[2] + u.dyaw);
  return out;
}

template <int FEAT, bool ODO>
typename OdometryEkfT<FEAT, ODO>::StateMatrix OdometryEkfT<FEAT, ODO>::moveJacobian(const StateVector& x,
                                                                                  const OdometryIncrement& increment,
                                                                                  double dt)
{
  const OdometryIncrement u = trueIncrement(x, increment, dt);
  const double c = std::cos(x[2]), s = std::sin(x[2]);
  StateMatrix F = StateMatrix::Identity();
  F(0, 2) = -s * u.dx - c * u.dy;
  F(1, 2) = c * u.dx - s * u.dy;
  if constexpr (ODO)
  {
    // d/dk_d of R(yaw) (dx, dy) / (1 + k_d), d/dk_t and d/db of (dyaw - b dt) / (1 + k_t)
    // (0 where the scale is held at kMinScale).
    const double scale = 1.0 + x[3], turn = 1.0 + x[4];
    if (scale > kMinScale)
    {
      F(0, 3) = -(c * u.dx - s * u.dy) / scale;
      F(1, 3) = -(s * u.dx + c * u.dy) / scale;
    }
    if (turn > kMinScale)
    {
      F(2, 4) = -u.dyaw / turn;
      F(2, 5) = -dt / turn;
    }
    else
      F(2, 5) = -dt / kMinScale;
  }
  return F;
}

template <int FEAT, bool ODO>
typename OdometryEkfT<FEAT, ODO>::StateMatrix OdometryEkfT<FEAT, ODO>::moveNoise(const StateVector& x,
                                                                               const OdometryIncrement& increment,
                                                                               double dt) const
{
  // In the base frame of the increment's start (along, across, heading), rotated into the
  // world frame: an error along the travel stays along it whichever way the robot faces.
  const OdometryIncrement u = trueIncrement(x, increment, dt);
  const double travel = std::hypot(u.dx, u.dy), turn = std::abs(u.dyaw);
  const double along = noise_.along * travel + noise_.floor, across = noise_.across * travel + noise_.floor;
  const double c = std::cos(x[2]), s = std::sin(x[2]);
  StateMatrix Q = StateMatrix::Zero();
  Q(0, 0) = c * c * along + s * s * across;
  Q(1, 1) = s * s * along + c * c * across;
  Q(0, 1) = Q(1, 0) = c * s * (along - across);
  Q(2, 2) = noise_.heading_per_turn * turn + noise_.heading_per_metre * travel + noise_.floor;
  if constexpr (ODO)
    for (const OdometryErrorTerm& term : kOdometryErrorTerms)
      if (!this->exact_[term.index])
        Q(term.index, term.index) = noise_.*term.walk * (noise_.*term.walk) * std::max(dt, 0.0);
  return Q;
}

template <int FEAT, bool ODO>
double OdometryEkfT<FEAT, ODO>::rangeAndJacobian(const StateVector& x, const Eigen::Vector3d& anchor,
                                                 Eigen::Matrix<double, 1, VEH>& H) const
{
  const Vector3 pose = x.template head<3>();
  const Eigen::Vector2d tag = tagPosition(pose);
  const Eigen::Vector3d d(tag.x() - anchor.x(), tag.y() - anchor.y(), range_.tag_height - anchor.z());
  const double h = d.norm(), r = std::max(h, kMinRangeForJacobian);
  // d tag / d yaw = R'(yaw) * tag_offset: the lever arm makes the heading observable.
  const Eigen::Vector2d dt = tagPositionYawDerivative(pose);
  H.setZero();
  H(0, 0) = d.x() / r;
  H(0, 1) = d.y() / r;
  H(0, 2) = (d.x() * dt.x() + d.y() * dt.y()) / r;
  return h;
}

template <int FEAT, bool ODO>
void OdometryEkfT<FEAT, ODO>::OnGetAction(KFArray_ACT& out_u) const
{
  out_u[0] = pending_.dx;
  out_u[1] = pending_.dy;
  out_u[2] = pending_.dyaw;
}

template <int FEAT, bool ODO>
void OdometryEkfT<FEAT, ODO>::OnTransitionModel(const KFArray_ACT& in_u, KFArray_VEH& inout_x, bool& out_skip) const
{
  out_skip = !has_pending_;  // later ranges of an epoch: the covariance must not change
  if (out_skip)
    return;
  StateVector x;
  for (int i = 0; i < VEH; ++i)
    x[i] = inout_x[i];
  x = move(x, OdometryIncrement{in_u[0], in_u[1], in_u[2]}, pending_dt_);
  for (int i = 0; i < VEH; ++i)
    inout_x[i] = x[i];
}

template <int FEAT, bool ODO>
void OdometryEkfT<FEAT, ODO>::OnTransitionJacobian(KFMatrix_VxV& out_F) const
{
  out_F.asEigen() = moveJacobian(this->storedState(), pending_, pending_dt_);
}

template <int FEAT, bool ODO>
void OdometryEkfT<FEAT, ODO>::OnTransitionNoise(KFMatrix_VxV& out_Q) const
{
  out_Q.asEigen() = moveNoise(this->storedState(), pending_, pending_dt_);
}

template <int FEAT, bool ODO>
void OdometryEkfT<FEAT, ODO>::OnPostIteration()
{
  this->m_xkk[2] = wrapAngle(this->m_xkk[2]);
  if constexpr (ODO)
    for (int i = 3; i <= 4; ++i)
      this->m_xkk[i] = std::clamp(this->m_xkk[i], -kMaxScaleError, kMaxScaleError);
  Filter::OnPostIteration();
}

template <int FEAT, bool ODO>
typename OdometryEkfT<FEAT, ODO>::StateVector OdometryEkfT<FEAT, ODO>::offsetFromLinearisation(
    const StateVector& x) const
{
  // The heading difference wrapped, so that a state just across +-pi is not 2 pi away.
  StateVector dx = x - this->linearisation_point_;
  dx[2] = wrapAngle(dx[2]);
  return dx;
}

template <int FEAT, bool ODO>
RangeErrorStates OdometryEkfT<FEAT, ODO>::errorStates() const
{
  // The tag's position is base + R(yaw) offset, predicted by the pending increment.
  const StateVector x = predictedState();
  Eigen::Matrix<double, 2, VEH> J = Eigen::Matrix<double, 2, VEH>::Zero();
  J(0, 0) = J(1, 1) = 1.0;
  J.col(2) = tagPositionYawDerivative(x.template head<3>());
  if (has_pending_)
    J = J * moveJacobian(this->storedState(), pending_, pending_dt_);
  return this->exportErrorStates(J);
}

template <int FEAT, bool ODO>
void OdometryEkfT<FEAT, ODO>::adoptErrorStates(const RangeErrorStates& errors)
{
  // The base is the tag minus the lever arm at an independent heading (engage): its
  // position's covariance with the errors is the tag's, the heading's none.
  Eigen::Matrix<double, VEH, Eigen::Dynamic> cross =
      Eigen::Matrix<double, VEH, Eigen::Dynamic>::Zero(VEH, errors.mean.size());
  cross.topRows(2) = errors.position_cross;
  Filter::adoptErrorStates(errors, cross);
}

// Each filter and its base instantiated once (declared extern in the headers).
template class ScalarRangeFilter<3, 3, 0>;
template class ScalarRangeFilter<3, 3, 1>;
template class ScalarRangeFilter<6, 3, 0>;
template class ScalarRangeFilter<6, 3, 1>;
template class OdometryEkfT<0, false>;
template class OdometryEkfT<1, false>;
template class OdometryEkfT<0, true>;
template class OdometryEkfT<1, true>;
}  // namespace uwb_novelty_ekf
