#include "uwb_novelty_ekf/filters/range_ekf.h"

#include "uwb_novelty_ekf/errors.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace uwb_novelty_ekf
{
namespace
{
RangeEkf::Matrix4 transition(double dt)
{
  RangeEkf::Matrix4 F = RangeEkf::Matrix4::Identity();
  F(0, 2) = dt;
  F(1, 3) = dt;
  return F;
}

RangeEkf::Matrix4 processNoise(double q, double dt)
{
  RangeEkf::Matrix4 Q = RangeEkf::Matrix4::Zero();
  const double a = q * dt * dt * dt / 3.0, b = q * dt * dt / 2.0, c = q * dt;
  Q(0, 0) = a; Q(0, 2) = b; Q(2, 0) = b; Q(2, 2) = c;
  Q(1, 1) = a; Q(1, 3) = b; Q(3, 1) = b; Q(3, 3) = c;
  return Q;
}
}  // namespace

RangeEkf::RangeEkf(const EkfParams& params) : params_(params)
{
  reset(Vector4::Zero(), Matrix4::Identity());
}

void RangeEkf::reset(const Vector4& x, const Matrix4& P)
{
  for (int i = 0; i < 4; ++i)
    m_xkk[i] = x[i];
  m_pkk.asEigen() = P;
  keepCovarianceSymmetricPositiveDefinite();
  pending_dt_ = 0.0;
  linearisation_point_ = x;
}

void RangeEkf::beginEpoch(double dt)
{
  // The full check (a 4x4 Cholesky costs as much as a range update) once per epoch;
  // OnPostIteration() only checks the diagonal after each range.
  keepCovarianceSymmetricPositiveDefinite();
  pending_dt_ = dt;
  linearisation_point_ = state();
}

void RangeEkf::predictOnly()
{
  if (pending_dt_ == 0.0)
    return;
  runPredictionOnly();
  pending_dt_ = 0.0;
}

RangeUpdate RangeEkf::update(const Eigen::Vector3d& anchor, double corrected_range, double variance,
                             double nominal_variance, const InnovationMemory& memory)
{
  linearise(anchor);
  // The innovation and its variance at the predicted state, before MRPT runs: the gate
  // and the robust weighting must decide R, which MRPT asks for first.
  // H P_pred H^T = (F^T H^T)^T P (F^T H^T) + H Q H^T: matrix-vector products only.
  const Vector4 x = state();
  const Vector4 ht = H0_.transpose();
  const Matrix4 P = m_pkk.asEigen();  // fixed size: no allocation
  double hph = 0.0;
  if (pending_dt_ == 0.0)
    hph = ht.dot(P * ht);
  else
  {
    const Vector4 fth = transition(pending_dt_).transpose() * ht;
    hph = fth.dot(P * fth) + ht.dot(processNoise(params_.accel_noise_density, pending_dt_) * ht);
  }
  const RangeUpdate u = weighAndRun(params_, x, hph, corrected_range, variance, nominal_variance, memory);
  pending_dt_ = 0.0;
  return u;
}

RangeEkf::Vector4 RangeEkf::state() const
{
  const Vector4 x = storedState();
  return pending_dt_ == 0.0 ? x : Vector4(transition(pending_dt_) * x);
}

RangeEkf::Matrix4 RangeEkf::covariance() const
{
  const Matrix4 P = m_pkk.asEigen();
  if (pending_dt_ == 0.0)
    return P;
  const Matrix4 F = transition(pending_dt_);
  return F * P * F.transpose() + processNoise(params_.accel_noise_density, pending_dt_);
}

double RangeEkf::positionVarianceTrace() const
{
  // F P F^T + Q, position block: P_pp + dt (P_pv + P_vp) + dt^2 P_vv + q dt^3 / 3 per axis.
  const Matrix4 P = m_pkk.asEigen();
  const double dt = pending_dt_;
  return P(0, 0) + P(1, 1) + 2.0 * dt * (P(0, 2) + P(1, 3)) + dt * dt * (P(2, 2) + P(3, 3)) +
         2.0 * params_.accel_noise_density * dt * dt * dt / 3.0;
}

double RangeEkf::predictedRange(const Eigen::Vector3d& anchor) const
{
  const Eigen::Vector3d tag(linearisation_point_[0], linearisation_point_[1], params_.tag_height);
  return (tag - anchor).norm();
}

void RangeEkf::linearise(const Eigen::Vector3d& anchor)
{
  const Eigen::Vector3d d(linearisation_point_[0] - anchor.x(), linearisation_point_[1] - anchor.y(),
                          params_.tag_height - anchor.z());
  h0_ = d.norm();
  const double r = std::max(h0_, kMinRangeForJacobian);
  H0_ << d.x() / r, d.y() / r, 0.0, 0.0;
}

void RangeEkf::OnGetAction(KFArray_ACT& out_u) const
{
  out_u[0] = pending_dt_;
}

void RangeEkf::OnTransitionModel(const KFArray_ACT& in_u, KFArray_VEH& inout_x, bool& out_skip) const
{
  const double dt = in_u[0];
  inout_x[0] += inout_x[2] * dt;
  inout_x[1] += inout_x[3] * dt;
  out_skip = (dt == 0.0);  // later ranges of an epoch: the covariance must not change
}

void RangeEkf::OnTransitionJacobian(KFMatrix_VxV& out_F) const
{
  out_F.asEigen() = transition(pending_dt_);
}

void RangeEkf::OnTransitionNoise(KFMatrix_VxV& out_Q) const
{
  out_Q.asEigen() = processNoise(params_.accel_noise_density, pending_dt_);
}
}  // namespace uwb_novelty_ekf
