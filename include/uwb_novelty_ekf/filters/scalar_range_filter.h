// What the filters over UWB ranges share (RangeEkf, OdometryEkf): MRPT's
// CKalmanFilterCapable run one range at a time, each range with its own variance, every
// range of an epoch linearised at the epoch's predicted state.
#pragma once

#include "uwb_novelty_ekf/filters/ekf_params.h"

#include <mrpt/math/CMatrixFixed.h>
#include <mrpt/math/MatrixVectorBase.h>

// libmrpt-math ships no instantiation of the 1x1 in-place subtraction and addition, yet
// the base class's default OnSubstractObservationVectors references the first when
// OBS_SIZE = 1, and its innovation matrix with features (S += R) the second. Declare the
// specializations here (before the KF header instantiates them); they are defined once in
// src/core/filters/mrpt_1x1_instantiation.cpp.
namespace mrpt::math
{
template <>
void MatrixVectorBase<double, CMatrixFixed<double, 1, 1>>::impl_op_selfsubs(
    const CMatrixFixed<double, 1, 1>& m2);
template <>
void MatrixVectorBase<double, CMatrixFixed<double, 1, 1>>::impl_op_selfadd(const CMatrixFixed<double, 1, 1>& m2);
}  // namespace mrpt::math

// MRPT 2.5's runOneKalmanIteration() ends with MRPT_LOG_DEBUG(mrpt::format(...)), which
// formats four floats on every iteration even when debug output is off: 40% of an
// iteration here. Macros expand where the template is defined, so redefining the macro
// around this include makes that one message lazy (still logged when DEBUG is visible).
#include <mrpt/system/COutputLogger.h>
#pragma push_macro("MRPT_LOG_DEBUG")
#undef MRPT_LOG_DEBUG
#define MRPT_LOG_DEBUG(_STRING)                                  \
  do                                                             \
  {                                                              \
    if (this->isLoggingLevelVisible(::mrpt::system::LVL_DEBUG))  \
      this->logStr(::mrpt::system::LVL_DEBUG, _STRING);          \
  } while (0)
#include <mrpt/bayes/CKalmanFilterCapable.h>
#pragma pop_macro("MRPT_LOG_DEBUG")

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

namespace uwb_novelty_ekf
{
/// A covariance made symmetric and, when it is not positive definite, repaired (eigenvalues
/// floored at 1e-12); a non-finite one is left non-finite (the pipeline resets on it).
/// Shared by the filters over ranges.
template <int N>
Eigen::Matrix<double, N, N> symmetricPositiveDefinite(const Eigen::Matrix<double, N, N>& covariance)
{
  constexpr double kMinEigenvalue = 1e-12;  // m^2, (m/s)^2 or rad^2
  Eigen::Matrix<double, N, N> P = 0.5 * covariance + 0.5 * covariance.transpose();  // no overflow near DBL_MAX
  if (P.allFinite() && P.llt().info() != Eigen::Success)
  {
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, N, N>> eig(P);
    const Eigen::Matrix<double, N, 1> lambda = eig.eigenvalues().cwiseMax(kMinEigenvalue);
    P = eig.eigenvectors() * lambda.asDiagonal() * eig.eigenvectors().transpose();
  }
  return P;
}

/// The observation side of a scalar range filter on MRPT (VEH states, ACT action
/// components): the derived filter sets the range's linearisation (h0_, H0_ at
/// linearisation_point_) and calls weighAndRun(); the MRPT callbacks here feed MRPT that one
/// range with its variance, as a linear model around the linearisation point (so that the
/// scalar updates of an epoch equal one batch update with a diagonal R).
///
/// FEAT = 1: each anchor's persistent range error is a state (EkfParams::range_error_sigma),
/// one of MRPT's features of size 1 beside the vehicle's state, added with its prior
/// N(0, sigma^2) when the anchor is first heard; a range observes the vehicle through H0_
/// and its anchor's error with dh/de = 1 (MRPT's data association names the feature). MRPT
/// holds features as static landmarks: their Gauss-Markov decay, the block of F and Q MRPT
/// does not know, is applied here when an epoch begins (propagateErrorStates: the vehicle's
/// block and the errors' commute, so doing it before MRPT's vehicle prediction is exact).
/// A feature whose anchor has not been heard for EkfParams::range_error_retire_after time
/// constants is dropped there (retireErrorStates).
/// FEAT = 0: no features, today's filter (MRPT's non-SLAM path, which needs no association).
template <int VEH, int ACT, int FEAT = 0>
class ScalarRangeFilter : public mrpt::bayes::CKalmanFilterCapable<VEH, 1, FEAT, ACT>
{
  static_assert(FEAT == 0 || FEAT == 1, "a range error state is one scalar per anchor");

public:
  using Base = mrpt::bayes::CKalmanFilterCapable<VEH, 1, FEAT, ACT>;
  using StateVector = Eigen::Matrix<double, VEH, 1>;
  using StateMatrix = Eigen::Matrix<double, VEH, VEH>;
  static constexpr bool kErrorStates = FEAT == 1;

  /// Anchor `anchor`'s range error state as of the epoch's prediction.
  RangeErrorEstimate rangeError(std::size_t anchor) const
  {
    RangeErrorEstimate e;
    const int f = featureOf(anchor);
    if (f < 0)
      return e;
    e.estimated = true;
    e.error = this->m_xkk[VEH + f];
    e.variance = this->m_pkk(VEH + f, VEH + f);
    return e;
  }
  std::size_t errorStateCount() const { return feature_anchor_.size(); }

protected:
  ScalarRangeFilter()
  {
    this->KF_options.method = mrpt::bayes::kfEKFAlaDavison;
    this->KF_options.enable_profiler = false;
    this->KF_options.use_analytic_transition_jacobian = true;
    this->KF_options.use_analytic_observation_jacobian = true;
    this->KF_options.debug_verify_analytic_jacobians = false;  // numeric check asserts with FEAT_SIZE = 0
    this->m_xkk.resize(VEH);
    this->m_pkk.setSize(VEH, VEH);
  }

  /// One range, after the derived filter has linearised it (h0_, H0_): its innovation at
  /// `predicted` (the epoch's state so far), weighed (weighRange) with H P_pred H^T =
  /// `hph` (of the vehicle's states; the anchor's error state adds its own terms here),
  /// then one MRPT iteration, with the range or, gated, the pending prediction only.
  /// `anchor`: whose error state the range observes (FEAT = 1); `fth` = F^T H0^T, as the
  /// vehicle's predicted covariance with the error states is F times the stored one.
  RangeUpdate weighAndRun(const EkfParams& params, const StateVector& predicted, double hph, double corrected_range,
                          double variance, double nominal_variance, const InnovationMemory& memory,
                          std::size_t anchor = 0, const StateVector& fth = StateVector::Zero())
  {
    double predicted_range = h0_ + H0_.dot(offsetFromLinearisation(predicted));
    if constexpr (kErrorStates)
    {
      // H = [H0, 1]: the anchor's error adds to the predicted range and its terms to S.
      // The range keeps its own (novelty) variance: an error state that the novelty's
      // excess lets jump (the range then at its nominal variance) was measured and lost
      // on every bag of the lab with the error field (doc/results.md).
      current_feature_ = errorStateFor(anchor, params);
      const int f = current_feature_;
      predicted_range += this->m_xkk[VEH + f];
      const auto& P = this->m_pkk.asEigen();
      hph += 2.0 * fth.dot(P.col(VEH + f).template head<VEH>()) + P(VEH + f, VEH + f);
    }
    const RangeUpdate u = weighRange(params, corrected_range - predicted_range, hph, variance, nominal_variance, memory);
    obs_range_ = corrected_range;
    obs_variance_ = u.variance;
    has_observation_ = u.applied;
    this->runOneKalmanIteration();
    return u;
  }
  void runPredictionOnly()
  {
    has_observation_ = false;
    current_feature_ = -1;  // MRPT asks for the current feature's prediction even without a range
    this->runOneKalmanIteration();
  }

  /// The filter's state as MRPT holds it (before a pending prediction).
  StateVector storedState() const
  {
    StateVector x;
    for (int i = 0; i < VEH; ++i)
      x[i] = this->m_xkk[i];
    return x;
  }
  /// The vehicle's covariance as MRPT holds it.
  StateMatrix storedCovariance() const
  {
    return this->m_pkk.asEigen().template topLeftCorner<VEH, VEH>();
  }
  /// Sets the vehicle's state and covariance; error states keep their means and their
  /// covariance, their covariance with the vehicle is zeroed (a new vehicle estimate).
  void setVehicle(const StateVector& x, const StateMatrix& P)
  {
    for (int i = 0; i < VEH; ++i)
      this->m_xkk[i] = x[i];
    auto Pkk = this->m_pkk.asEigen();
    Pkk.template topLeftCorner<VEH, VEH>() = P;
    const int n = static_cast<int>(feature_anchor_.size());
    if (n > 0)
    {
      Pkk.block(0, VEH, VEH, n).setZero();
      Pkk.block(VEH, 0, n, VEH).setZero();
    }
  }
  /// x minus the linearisation point (a state with an angle wraps it).
  virtual StateVector offsetFromLinearisation(const StateVector& x) const { return x - linearisation_point_; }

  void keepCovarianceSymmetricPositiveDefinite()
  {
    if (feature_anchor_.empty() && std::find(exact_.begin(), exact_.end(), true) == exact_.end())
    {
      this->m_pkk.asEigen() = symmetricPositiveDefinite<VEH>(storedCovariance());
      return;
    }
    const int n = VEH + static_cast<int>(feature_anchor_.size());
    std::vector<int> uncertain;  // the states not known exactly (exact_)
    for (int i = 0; i < n; ++i)
      if (i >= VEH || !exact_[i])
        uncertain.push_back(i);
    // Repair the uncertain states' block; an exact state keeps no variance or covariance.
    const int m = static_cast<int>(uncertain.size());
    auto Pkk = this->m_pkk.asEigen();
    Eigen::MatrixXd P(m, m);
    for (int i = 0; i < m; ++i)
      for (int j = 0; j < m; ++j)
        P(i, j) = Pkk(uncertain[i], uncertain[j]);
    P = symmetricPositiveDefinite<Eigen::Dynamic>(P);
    Pkk.setZero();
    for (int i = 0; i < m; ++i)
      for (int j = 0; j < m; ++j)
        Pkk(uncertain[i], uncertain[j]) = P(i, j);
  }

  /// The error states' Gauss-Markov prediction over dt (s); a non-finite error state
  /// (after a divergence) restarts them all at their prior.
  void propagateErrorStates(double dt, const EkfParams& params)
  {
    const int n = static_cast<int>(feature_anchor_.size());
    if (n == 0 || dt <= 0.0)
      return;
    auto P = this->m_pkk.asEigen();
    if (!P.allFinite())
    {
      clearErrorStates();
      return;
    }
    const double tau = params.range_error_time_constant;
    const double phi = tau > 0.0 ? std::exp(-dt / tau) : 1.0;
    const double q = params.range_error_sigma * params.range_error_sigma * (1.0 - phi * phi);
    for (int i = 0; i < n; ++i)
      this->m_xkk[VEH + i] *= phi;
    P.block(0, VEH, VEH, n) *= phi;
    P.block(VEH, 0, n, VEH) *= phi;
    P.block(VEH, VEH, n, n) *= phi * phi;
    P.block(VEH, VEH, n, n).diagonal().array() += q;
    for (double& idle : feature_idle_)
      idle += dt;
    if (tau > 0.0 && params.range_error_retire_after > 0.0)
      retireErrorStates(params.range_error_retire_after * tau);
  }

  /// Drops the features unheard for longer than `idle_limit` s: their rows and columns
  /// leave the state (marginalisation: the rest's mean and covariance are unchanged).
  void retireErrorStates(double idle_limit)
  {
    if (std::none_of(feature_idle_.begin(), feature_idle_.end(), [&](double idle) { return idle > idle_limit; }))
      return;
    current_feature_ = -1;  // the indices change
    std::vector<int> kept;  // indices into the state: the vehicle's, then the features kept
    for (int i = 0; i < VEH; ++i)
      kept.push_back(i);
    for (std::size_t f = 0; f < feature_anchor_.size(); ++f)
      if (!(feature_idle_[f] > idle_limit))
        kept.push_back(VEH + static_cast<int>(f));
    const int m = static_cast<int>(kept.size());
    const Eigen::MatrixXd P = this->m_pkk.asEigen();
    const Eigen::VectorXd x = this->m_xkk.asEigen();
    this->m_xkk.resize(m);
    this->m_pkk.setSize(m, m);
    std::vector<std::size_t> anchors;
    std::vector<double> idle;
    for (int i = 0; i < m; ++i)
    {
      this->m_xkk[i] = x[kept[i]];
      for (int j = 0; j < m; ++j)
        this->m_pkk(i, j) = P(kept[i], kept[j]);
      if (kept[i] >= VEH)
      {
        anchors.push_back(feature_anchor_[kept[i] - VEH]);
        idle.push_back(feature_idle_[kept[i] - VEH]);
      }
    }
    std::fill(feature_of_anchor_.begin(), feature_of_anchor_.end(), -1);
    feature_anchor_ = anchors;
    feature_idle_ = idle;
    for (std::size_t f = 0; f < feature_anchor_.size(); ++f)
      featureSlot(feature_anchor_[f]) = static_cast<int>(f);
  }

  /// The error states with their covariance with the tag's position, d tag / d vehicle =
  /// `tag_jacobian` (for another filter to adopt).
  RangeErrorStates exportErrorStates(const Eigen::Matrix<double, 2, VEH>& tag_jacobian) const
  {
    RangeErrorStates e;
    const int n = static_cast<int>(feature_anchor_.size());
    e.anchors = feature_anchor_;
    e.idle = feature_idle_;
    const auto P = this->m_pkk.asEigen();
    e.mean.resize(n);
    for (int i = 0; i < n; ++i)
      e.mean[i] = this->m_xkk[VEH + i];
    e.covariance = P.block(VEH, VEH, n, n);
    e.position_cross = tag_jacobian * P.block(0, VEH, VEH, n);
    return e;
  }
  /// Takes over `errors` (replacing this filter's own), their covariance with the
  /// vehicle's states being `vehicle_cross` (VEH x n); repaired if not positive definite.
  void adoptErrorStates(const RangeErrorStates& errors, const Eigen::Matrix<double, VEH, Eigen::Dynamic>& vehicle_cross)
  {
    if constexpr (kErrorStates)
    {
      const int n = static_cast<int>(errors.anchors.size());
      const StateVector x = storedState();
      const StateMatrix Pv = storedCovariance();
      this->m_xkk.resize(VEH + n);
      this->m_pkk.setSize(VEH + n, VEH + n);
      auto P = this->m_pkk.asEigen();
      P.template topLeftCorner<VEH, VEH>() = Pv;
      for (int i = 0; i < VEH; ++i)
        this->m_xkk[i] = x[i];
      for (int i = 0; i < n; ++i)
        this->m_xkk[VEH + i] = errors.mean[i];
      P.block(VEH, VEH, n, n) = errors.covariance;
      P.block(0, VEH, VEH, n) = vehicle_cross;
      P.block(VEH, 0, n, VEH) = vehicle_cross.transpose();
      feature_anchor_ = errors.anchors;
      feature_idle_ = errors.idle.size() == errors.anchors.size() ? errors.idle : std::vector<double>(n, 0.0);
      current_feature_ = -1;
      feature_of_anchor_.clear();
      for (int i = 0; i < n; ++i)
        featureSlot(errors.anchors[i]) = i;
      keepCovarianceSymmetricPositiveDefinite();
    }
  }
  /// Forgets every error state (a changed range error model: they measured the old one).
  void clearErrorStates()
  {
    this->m_xkk.resize(VEH);  // keeps the vehicle's state and covariance
    this->m_pkk.setSize(VEH, VEH);
    feature_anchor_.clear();
    feature_idle_.clear();
    feature_of_anchor_.clear();
    current_feature_ = -1;
  }

  void OnGetObservationNoise(typename Base::KFMatrix_OxO& out_R) const override { out_R(0, 0) = obs_variance_; }

  void OnPreComputingPredictions(const typename Base::vector_KFArray_OBS& /*in_all_prediction_means*/,
                                 std::vector<size_t>& out_LM_indices_to_predict) const override
  {
    // Only the range's own anchor: MRPT then builds the Jacobians of that one.
    out_LM_indices_to_predict.clear();
    if (kErrorStates && current_feature_ >= 0 && current_feature_ < static_cast<int>(feature_anchor_.size()))
      out_LM_indices_to_predict.push_back(static_cast<size_t>(current_feature_));
  }

  void OnGetObservationsAndDataAssociation(typename Base::vector_KFArray_OBS& out_z,
                                           std::vector<int>& out_data_association,
                                           const typename Base::vector_KFArray_OBS& /*in_all_predictions*/,
                                           const typename Base::KFMatrix& /*in_S*/,
                                           const std::vector<size_t>& /*in_lm_indices_in_S*/,
                                           const typename Base::KFMatrix_OxO& /*in_R*/) override
  {
    out_z.clear();
    out_data_association.clear();
    if (!has_observation_)
      return;  // prediction only (no range, or gated)
    typename Base::KFArray_OBS z;
    z[0] = obs_range_;
    out_z.push_back(z);
    if (kErrorStates)
      out_data_association.push_back(current_feature_);
  }

  void OnObservationModel(const std::vector<size_t>& idx_landmarks_to_predict,
                          typename Base::vector_KFArray_OBS& out_predictions) const override
  {
    // Linear model around the epoch's linearisation point: h0 + H0 (x - x0) (+ the
    // anchor's error). MRPT asks for every feature first (unused: the range is the
    // current feature's) and then for the associated one.
    const double h = h0_ + H0_.dot(offsetFromLinearisation(storedState()));
    if constexpr (kErrorStates)
    {
      out_predictions.resize(idx_landmarks_to_predict.size());
      for (std::size_t i = 0; i < idx_landmarks_to_predict.size(); ++i)
        out_predictions[i][0] = h + this->m_xkk[VEH + idx_landmarks_to_predict[i]];
    }
    else
    {
      out_predictions.resize(1);
      out_predictions[0][0] = h;
    }
  }

  void OnObservationJacobians(size_t /*idx_landmark_to_predict*/, typename Base::KFMatrix_OxV& Hx,
                              typename Base::KFMatrix_OxF& Hy) const override
  {
    Hx.asEigen() = H0_;
    if constexpr (kErrorStates)
      Hy(0, 0) = 1.0;  // a range is its distance plus its anchor's error
  }

  void OnPostIteration() override
  {
    // MRPT's scalar update (kfEKFAlaDavison) writes P - S K K^T into both triangles, so P
    // stays symmetric, and with R > 0 positive definite in exact arithmetic. Per range only
    // the necessary condition is checked; a non-positive diagonal is repaired at once.
    const int n = VEH + static_cast<int>(feature_anchor_.size());
    for (int i = 0; i < n; ++i)
      if (!(this->m_pkk(i, i) > 0.0) && !(i < VEH && exact_[i]))
      {
        keepCovarianceSymmetricPositiveDefinite();
        return;
      }
  }

  StateVector linearisation_point_ = StateVector::Zero();
  /// Vehicle states known exactly (not modelled: 0, no variance or covariance); MRPT's
  /// update keeps them so (their gain is 0), the repair leaves them out.
  std::array<bool, VEH> exact_{};
  double h0_ = 0.0;  // range at the linearisation point
  Eigen::Matrix<double, 1, VEH> H0_ = Eigen::Matrix<double, 1, VEH>::Zero();

private:
  int featureOf(std::size_t anchor) const
  {
    return anchor < feature_of_anchor_.size() ? feature_of_anchor_[anchor] : -1;
  }
  int& featureSlot(std::size_t anchor)
  {
    if (anchor >= feature_of_anchor_.size())
      feature_of_anchor_.resize(anchor + 1, -1);
    return feature_of_anchor_[anchor];
  }
  /// The feature of `anchor`, added with its prior N(0, sigma^2) (no covariance with the
  /// rest) when the anchor is heard for the first time.
  int errorStateFor(std::size_t anchor, const EkfParams& params)
  {
    int& f = featureSlot(anchor);
    if (f >= 0)
    {
      feature_idle_[f] = 0.0;
      return f;
    }
    const int n = VEH + static_cast<int>(feature_anchor_.size());
    this->m_xkk.resize(n + 1);  // keeps the values
    this->m_pkk.setSize(n + 1, n + 1, /*zeroNewElements=*/true);
    this->m_xkk[n] = 0.0;
    this->m_pkk(n, n) = params.range_error_sigma * params.range_error_sigma;
    f = n - VEH;
    feature_anchor_.push_back(anchor);
    feature_idle_.push_back(0.0);
    return f;
  }

  // Inputs of the current iteration, read by the MRPT callbacks.
  double obs_range_ = 0.0;
  double obs_variance_ = 1.0;  // after the robust weighting
  bool has_observation_ = false;
  int current_feature_ = -1;  // the range's anchor's error state (FEAT = 1)
  // FEAT = 1: the anchor of each feature, and the feature of each anchor index (-1: none).
  std::vector<std::size_t> feature_anchor_;
  std::vector<int> feature_of_anchor_;
  std::vector<double> feature_idle_;  // s since each feature's anchor was last heard
};

// The filters the pipeline holds, instantiated once (range_ekf.cpp, odometry_ekf.cpp):
// otherwise every translation unit that destroys a pipeline instantiates their virtual
// functions and MRPT's iteration again (20 of a gtest's 26 s of compile under ASan).
extern template class ScalarRangeFilter<4, 1, 0>;
extern template class ScalarRangeFilter<4, 1, 1>;
extern template class ScalarRangeFilter<3, 3, 0>;
extern template class ScalarRangeFilter<3, 3, 1>;
extern template class ScalarRangeFilter<6, 3, 0>;
extern template class ScalarRangeFilter<6, 3, 1>;
}  // namespace uwb_novelty_ekf
