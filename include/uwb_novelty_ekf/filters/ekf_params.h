// The range filters' parameters (EkfParams) and how one range is weighed (weighRange: the
// gate, the innovation agreement, the consistency check, the Huber weighting), shared by
// RangeEkf and OdometryEkf through ScalarRangeFilter; and what their range error states
// report.
#pragma once

#include <Eigen/Core>

#include <cstddef>
#include <vector>

namespace uwb_novelty_ekf
{
/// The range filters' parameters: the tag's height and how a range is weighed (shared),
/// and the constant-velocity model's process noise (RangeEkf only).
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
  /// score sharing with 4 (doc/results.md).
  double innovation_agreement = 1.0;
  /// Mean NIS above which an anchor's ranges get a larger variance (0 disables it, the
  /// paper). Each anchor's recent NIS (InnovationMemory::nis, each clipped at
  /// kNisClip) is 1 on average while its ranges are as accurate as their
  /// variances say; an anchor whose ranges stay biased (a persistent NLoS path that the
  /// autoencoder does not see, an antenna moved) keeps it high. Above the threshold the
  /// range's variance grows by (mean NIS - threshold) x its innovation variance: covariance
  /// matching (the variance that would make the anchor's innovations consistent), so the
  /// biased anchor stops pulling the estimate and the others decide. Continuous at the
  /// threshold. The default 3 is far above what consistent ranges reach: the running mean
  /// of about 20 NIS values (PipelineParams::consistency_window) exceeds 3 with a
  /// probability of 1e-5.
  double consistency_threshold = 3.0;
  /// m: the standard deviation of each anchor's persistent range error (multipath,
  /// antenna pattern, a lasting NLoS path: errors that change slowly with the robot's
  /// place), modelled as a state of the filter, a first-order Gauss-Markov process on top
  /// of the calibrated anchor_bias / anchor_scale: e' = phi e + w, phi = exp(-dt / tau),
  /// var(w) = sigma^2 (1 - phi^2), so that its variance stays sigma^2. The range's own
  /// variance then holds only its white part. 0: not modelled (the paper's filter, and the
  /// default: every range independent).
  double range_error_sigma = 0.0;
  /// s: the Gauss-Markov time constant tau of range_error_sigma's process; 0: a constant
  /// per anchor (never forgotten, as a calibration estimated online).
  double range_error_time_constant = 0.0;
  // Bounds: PipelineParams::validate() (the one table of scalar parameters).

  /// Not a configuration key (it trades cost against an approximation bounded by
  /// exp(-range_error_retire_after); tests set it): the time constants after which an
  /// anchor none of whose ranges reached the filter leaves the state. Its error then holds
  /// less than exp(-5) = 0.7 % of what it knew, in its mean and in its correlation with the
  /// rest, and dropping it is exact marginalisation; heard again, it comes back at its
  /// prior. So a site of many anchors, of which the robot hears a few at a time, carries
  /// the states of the anchors heard lately, not of every anchor ever heard (a range's cost
  /// grows with the square of the states). Never with range_error_time_constant 0 (a
  /// constant per anchor is never forgotten: no relief on a large site) or a value <= 0.
  double range_error_retire_after = 5.0;

  bool rangeErrorStates() const { return range_error_sigma > 0.0; }
};

/// The largest NIS a running mean of NIS values takes from one range (5 sigma), so that a
/// gross outlier weighs no more than that: in an anchor's consistency memory it moves the
/// mean by at most 24 x its weight (to 3.3 with the default window of 20: a raise of
/// 0.3 S for two ranges; a run of them raises the anchor's variance), and in the covariance
/// scaling's mean (CovarianceScaler) likewise.
constexpr double kNisClip = 25.0;

/// Ranges closer than this (m, 3D) to an anchor have no usable direction: the filters'
/// range Jacobians divide by at least this.
constexpr double kMinRangeForJacobian = 1e-6;

/// An anchor's memories of its recent innovations, kept by the caller (RangeWeighting):
/// each is moved towards this range's value by its weight (0..1) and then read. nullptr:
/// no memory (this range alone for the agreement; no consistency check).
struct InnovationMemory
{
  /// m^2: the running mean of the excess innovation^2 - (H P H^T + nominal_variance) that
  /// the innovation agreement compares a raised variance with.
  double* excess = nullptr;
  double excess_weight = 1.0;
  /// The running mean of the NIS at the range's nominal variance in the novelty modes, at
  /// its own variance in static mode (before the consistency check's raise and the Huber
  /// weighting either way): EkfParams::consistency_threshold reads it.
  double* nis = nullptr;
  double nis_weight = 1.0;
};

/// What happened to one range in update().
struct RangeUpdate
{
  bool applied = false;        ///< false: rejected by the NIS gate
  bool down_weighted = false;  ///< the robust (Huber) weighting inflated the variance
  double innovation = 0.0;     ///< m, corrected range minus predicted range
  double nis = 0.0;            ///< innovation^2 / S, S from the range's variance before the consistency check's raise
  double variance = 0.0;       ///< m^2, the variance the update used (inflated when down-weighted)
  bool inconsistent = false;   ///< the anchor's mean NIS was above consistency_threshold: variance raised
};

/// The gate, the innovation agreement and the robust (Huber) weighting of one range, from
/// its innovation (m), H P_pred H^T (m^2), its variance and nominal variance (m^2) and the
/// anchor's memories (ScalarRangeFilter::weighAndRun): what the update applies.
RangeUpdate weighRange(const EkfParams& params, double innovation, double hph, double variance,
                       double nominal_variance, const InnovationMemory& memory);
/// Range error states (EkfParams::range_error_sigma) as one filter hands them to another
/// (MotionModels' engage and fall back): per state its anchor, the means, their covariance
/// and their covariance with the tag's position.
struct RangeErrorStates
{
  std::vector<std::size_t> anchors;
  std::vector<double> idle;  ///< s since each anchor's last range (empty: just heard)
  Eigen::VectorXd mean;
  Eigen::MatrixXd covariance;
  Eigen::Matrix<double, 2, Eigen::Dynamic> position_cross;
};

/// An anchor's estimated range error: m, and its variance (m^2).
struct RangeErrorEstimate
{
  bool estimated = false;  ///< the anchor has a state (heard since error states were on, and within
                           ///< EkfParams::range_error_retire_after time constants)
  double error = 0.0;
  double variance = 0.0;
};

}  // namespace uwb_novelty_ekf
