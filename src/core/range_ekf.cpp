#include "uwb_novelty_ekf/range_ekf.h"

#include "uwb_novelty_ekf/errors.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <string>

namespace uwb_novelty_ekf
{
namespace
{
// Ranges closer than this (m, 3D) to an anchor have no usable direction.
constexpr double kMinRangeForJacobian = 1e-6;
// Eigenvalue floor used when the covariance has to be repaired (m^2 or (m/s)^2).
constexpr double kMinEigenvalue = 1e-12;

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
  KF_options.method = mrpt::bayes::kfEKFAlaDavison;
  KF_options.enable_profiler = false;
  KF_options.use_analytic_transition_jacobian = true;
  KF_options.use_analytic_observation_jacobian = true;
  KF_options.debug_verify_analytic_jacobians = false;  // numeric check asserts with FEAT_SIZE = 0
  m_xkk.resize(4);
  m_pkk.setSize(4, 4);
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
  has_observation_ = false;
  runOneKalmanIteration();
  pending_dt_ = 0.0;
}

RangeUpdate RangeEkf::update(const Eigen::Vector3d& anchor, double corrected_range, double variance,
                             double nominal_variance, double* excess_memory, double memory_weight)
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
  RangeUpdate u;
  u.innovation = corrected_range - (h0_ + H0_.dot(x - linearisation_point_));
  const double a = params_.innovation_agreement;
  double excess = u.innovation * u.innovation - (hph + nominal_variance);
  if (excess < 0.0)
    excess = 0.0;  // a NaN innovation stays NaN: it keeps the raised variance, and is gated
  if (excess_memory)
  {
    if (std::isfinite(excess))  // a NaN innovation leaves the memory as it was
      *excess_memory += memory_weight * (excess - *excess_memory);
    excess = *excess_memory;
  }
  if (a > 0.0 && nominal_variance > 0.0 && variance > nominal_variance)
  {
    const double agreed = nominal_variance + std::min(variance - nominal_variance, excess);
    variance -= a * (variance - agreed);
  }
  const double S = hph + variance;
  u.nis = u.innovation * u.innovation / S;
  u.variance = variance;
  u.applied = !(params_.gate_threshold > 0.0 && !(u.nis <= params_.gate_threshold));  // a NaN NIS is gated
  const double k = params_.robust_threshold;
  if (u.applied && k > 0.0 && u.nis > k * k)
  {
    // Huber: weight k / r on an innovation of r standard deviations. Inflating S by r / k
    // makes the correction K * innovation equal to that of an innovation of k sigma.
    const double r = std::sqrt(u.nis);
    u.variance = S * (r / k) - hph;
    u.down_weighted = true;
  }
  obs_range_ = corrected_range;
  obs_variance_ = u.variance;
  has_observation_ = u.applied;
  runOneKalmanIteration();  // without an observation: the pending prediction only
  pending_dt_ = 0.0;
  return u;
}

RangeEkf::Vector4 RangeEkf::state() const
{
  const Vector4 x(m_xkk[0], m_xkk[1], m_xkk[2], m_xkk[3]);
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

void RangeEkf::OnGetObservationNoise(KFMatrix_OxO& out_R) const
{
  out_R(0, 0) = obs_variance_;
}

void RangeEkf::OnGetObservationsAndDataAssociation(vector_KFArray_OBS& out_z, std::vector<int>& out_data_association,
                                                   const vector_KFArray_OBS& /*in_all_predictions*/,
                                                   const KFMatrix& /*in_S*/,
                                                   const std::vector<size_t>& /*in_lm_indices_in_S*/,
                                                   const KFMatrix_OxO& /*in_R*/)
{
  out_z.clear();
  out_data_association.clear();
  if (!has_observation_)
    return;  // prediction only (no range, or gated in update())
  KFArray_OBS z;
  z[0] = obs_range_;
  out_z.push_back(z);
}

void RangeEkf::OnObservationModel(const std::vector<size_t>& /*idx_landmarks_to_predict*/,
                                  vector_KFArray_OBS& out_predictions) const
{
  // Linear model around the epoch's linearisation point: h0 + H0 (x - x0).
  const Vector4 x(m_xkk[0], m_xkk[1], m_xkk[2], m_xkk[3]);
  out_predictions.resize(1);
  out_predictions[0][0] = h0_ + H0_.dot(x - linearisation_point_);
}

void RangeEkf::OnObservationJacobians(size_t /*idx_landmark_to_predict*/, KFMatrix_OxV& Hx,
                                      KFMatrix_OxF& /*Hy*/) const
{
  Hx.asEigen() = H0_;
}

void RangeEkf::OnPostIteration()
{
  // MRPT's scalar update (kfEKFAlaDavison) writes P - S K K^T into both triangles, so P
  // stays symmetric, and with R > 0 positive definite in exact arithmetic. Per range only
  // the necessary condition is checked; a non-positive diagonal is repaired at once.
  for (int i = 0; i < 4; ++i)
    if (!(m_pkk(i, i) > 0.0))
    {
      keepCovarianceSymmetricPositiveDefinite();
      return;
    }
}

void RangeEkf::keepCovarianceSymmetricPositiveDefinite()
{
  Matrix4 P = m_pkk.asEigen();
  P = (0.5 * P + 0.5 * P.transpose()).eval();  // halves first: no overflow near DBL_MAX
  if (P.allFinite() && P.llt().info() != Eigen::Success)
  {
    Eigen::SelfAdjointEigenSolver<Matrix4> eig(P);
    const Vector4 lambda = eig.eigenvalues().cwiseMax(kMinEigenvalue);
    P = eig.eigenvectors() * lambda.asDiagonal() * eig.eigenvectors().transpose();
  }
  m_pkk.asEigen() = P;
}
}  // namespace uwb_novelty_ekf
