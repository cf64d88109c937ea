#include "uwb_novelty_ekf/filters/range_ekf.h"

#include "uwb_novelty_ekf/errors.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace uwb_novelty_ekf
{
namespace
{
Eigen::Matrix4d transition(double dt)
{
  Eigen::Matrix4d F = Eigen::Matrix4d::Identity();
  F(0, 2) = dt;
  F(1, 3) = dt;
  return F;
}

Eigen::Matrix4d processNoise(double q, double dt)
{
  Eigen::Matrix4d Q = Eigen::Matrix4d::Zero();
  const double a = q * dt * dt * dt / 3.0, b = q * dt * dt / 2.0, c = q * dt;
  Q(0, 0) = a; Q(0, 2) = b; Q(2, 0) = b; Q(2, 2) = c;
  Q(1, 1) = a; Q(1, 3) = b; Q(3, 1) = b; Q(3, 3) = c;
  return Q;
}
}  // namespace

template <int FEAT>
RangeEkfT<FEAT>::RangeEkfT(const EkfParams& params) : params_(params)
{
  reset(Vector4::Zero(), Matrix4::Identity());
}

template <int FEAT>
void RangeEkfT<FEAT>::reset(const Vector4& x, const Matrix4& P)
{
  this->setVehicle(x, P);
  this->keepCovarianceSymmetricPositiveDefinite();
  pending_dt_ = 0.0;
  this->linearisation_point_ = x;
}

template <int FEAT>
void RangeEkfT<FEAT>::beginEpoch(double dt)
{
  // The full check (a 4x4 Cholesky costs as much as a range update) once per epoch;
  // OnPostIteration() only checks the diagonal after each range.
  this->keepCovarianceSymmetricPositiveDefinite();
  if constexpr (Filter::kErrorStates)
    this->propagateErrorStates(dt, params_);
  pending_dt_ = dt;
  this->linearisation_point_ = state();
}

template <int FEAT>
void RangeEkfT<FEAT>::predictOnly()
{
  if (pending_dt_ == 0.0)
    return;
  this->runPredictionOnly();
  pending_dt_ = 0.0;
}

template <int FEAT>
RangeUpdate RangeEkfT<FEAT>::update(const Eigen::Vector3d& anchor, double corrected_range, double variance,
                                    double nominal_variance, const InnovationMemory& memory, std::size_t anchor_index)
{
  linearise(anchor);
  // The innovation and its variance at the predicted state, before MRPT runs: the gate
  // and the robust weighting must decide R, which MRPT asks for first.
  // H P_pred H^T = (F^T H^T)^T P (F^T H^T) + H Q H^T: matrix-vector products only.
  const Vector4 x = state();
  const Vector4 ht = this->H0_.transpose();
  const Matrix4 P = this->storedCovariance();  // fixed size: no allocation
  double hph = 0.0;
  Vector4 fth = ht;
  if (pending_dt_ == 0.0)
    hph = ht.dot(P * ht);
  else
  {
    fth = transition(pending_dt_).transpose() * ht;
    hph = fth.dot(P * fth) + ht.dot(processNoise(params_.accel_noise_density, pending_dt_) * ht);
  }
  const RangeUpdate u =
      this->weighAndRun(params_, x, hph, corrected_range, variance, nominal_variance, memory, anchor_index, fth);
  pending_dt_ = 0.0;
  return u;
}

template <int FEAT>
typename RangeEkfT<FEAT>::Vector4 RangeEkfT<FEAT>::state() const
{
  const Vector4 x = this->storedState();
  return pending_dt_ == 0.0 ? x : Vector4(transition(pending_dt_) * x);
}

template <int FEAT>
typename RangeEkfT<FEAT>::Matrix4 RangeEkfT<FEAT>::covariance() const
{
  const Matrix4 P = this->storedCovariance();
  if (pending_dt_ == 0.0)
    return P;
  const Matrix4 F = transition(pending_dt_);
  return F * P * F.transpose() + processNoise(params_.accel_noise_density, pending_dt_);
}

template <int FEAT>
double RangeEkfT<FEAT>::positionVarianceTrace() const
{
  // F P F^T + Q, position block: P_pp + dt (P_pv + P_vp) + dt^2 P_vv + q dt^3 / 3 per axis.
  const auto& P = this->m_pkk;
  const double dt = pending_dt_;
  return P(0, 0) + P(1, 1) + 2.0 * dt * (P(0, 2) + P(1, 3)) + dt * dt * (P(2, 2) + P(3, 3)) +
         2.0 * params_.accel_noise_density * dt * dt * dt / 3.0;
}

template <int FEAT>
double RangeEkfT<FEAT>::predictedRange(const Eigen::Vector3d& anchor) const
{
  const Eigen::Vector3d tag(this->linearisation_point_[0], this->linearisation_point_[1], params_.tag_height);
  return (tag - anchor).norm();
}

template <int FEAT>
RangeErrorStates RangeEkfT<FEAT>::errorStates() const
{
  // Pending prediction: the position's covariance with the errors moves with F (x += v dt).
  Eigen::Matrix<double, 2, 4> J = Eigen::Matrix<double, 2, 4>::Zero();
  J(0, 0) = J(1, 1) = 1.0;
  J(0, 2) = J(1, 3) = pending_dt_;
  return this->exportErrorStates(J);
}

template <int FEAT>
void RangeEkfT<FEAT>::adoptErrorStates(const RangeErrorStates& errors)
{
  Eigen::Matrix<double, 4, Eigen::Dynamic> cross = Eigen::Matrix<double, 4, Eigen::Dynamic>::Zero(4, errors.mean.size());
  cross.topRows(2) = errors.position_cross;  // the velocity's with the errors: unknown, 0
  Filter::adoptErrorStates(errors, cross);
}

template <int FEAT>
void RangeEkfT<FEAT>::linearise(const Eigen::Vector3d& anchor)
{
  const Eigen::Vector3d d(this->linearisation_point_[0] - anchor.x(), this->linearisation_point_[1] - anchor.y(),
                          params_.tag_height - anchor.z());
  this->h0_ = d.norm();
  const double r = std::max(this->h0_, kMinRangeForJacobian);
  this->H0_ << d.x() / r, d.y() / r, 0.0, 0.0;
}

template <int FEAT>
void RangeEkfT<FEAT>::OnGetAction(KFArray_ACT& out_u) const
{
  out_u[0] = pending_dt_;
}

template <int FEAT>
void RangeEkfT<FEAT>::OnTransitionModel(const KFArray_ACT& in_u, KFArray_VEH& inout_x, bool& out_skip) const
{
  const double dt = in_u[0];
  inout_x[0] += inout_x[2] * dt;
  inout_x[1] += inout_x[3] * dt;
  out_skip = (dt == 0.0);  // later ranges of an epoch: the covariance must not change
}

template <int FEAT>
void RangeEkfT<FEAT>::OnTransitionJacobian(KFMatrix_VxV& out_F) const
{
  out_F.asEigen() = transition(pending_dt_);
}

template <int FEAT>
void RangeEkfT<FEAT>::OnTransitionNoise(KFMatrix_VxV& out_Q) const
{
  out_Q.asEigen() = processNoise(params_.accel_noise_density, pending_dt_);
}

// Each filter and its base instantiated once (declared extern in the headers).
template class ScalarRangeFilter<4, 1, 0>;
template class ScalarRangeFilter<4, 1, 1>;
template class RangeEkfT<0>;
template class RangeEkfT<1>;
}  // namespace uwb_novelty_ekf
