// The motion stage: the two filters over ranges and which of them predicts an epoch.
// RangeEkf (the tag's [x, y, vx, vy], constant velocity) always exists; with
// motion_model odometry, OdometryEkf (the base's [x, y, yaw], driven by the wheels) takes
// over once the ranges have fixed the heading (engage), and hands back to the
// constant-velocity filter for as long as an epoch has no odometry (fallBack). With
// range_error_sigma > 0 both are their variants with range error states (FEAT = 1), which
// hand the error states to each other as they hand over; with odometry error states
// (OdometryNoise::errorStates) the odometry filter's state holds the odometry's errors.
#pragma once

#include "uwb_novelty_ekf/configuration/parameters.h"
#include "uwb_novelty_ekf/filters/odometry_ekf.h"
#include "uwb_novelty_ekf/filters/range_ekf.h"
#include "uwb_novelty_ekf/pipeline/pipeline_types.h"

#include <Eigen/Core>

#include <memory>
#include <optional>
#include <utility>

namespace uwb_novelty_ekf
{
/// How an epoch started.
struct EpochStart
{
  MotionModel motion = MotionModel::kConstantVelocity;  ///< the model that predicts it
  /// The odometry jumped faster than a ground robot drives: its frame moved (a reset), so
  /// did any heading fitted in it.
  bool odometry_reset = false;
};

class MotionModels
{
public:
  /// rad: the odometry model takes over once the fitted heading is this certain (1 sigma),
  /// and a re-initialisation that keeps its heading widens it by this much. Not the heading
  /// the constant-velocity model publishes (alignment_max_stddev, which the lever arm
  /// needs): the odometry filter refines the heading from the motion itself and only needs
  /// a start its linearisation converges from (gtest: from 0.5 rad off).
  static constexpr double kEngageHeadingStddev = 0.3;

  /// The odometry noise applies once setParams() has validated it.
  MotionModels(const EkfParams& ekf, const Eigen::Vector2d& tag_offset);

  void setParams(const EkfParams& ekf, const OdometryNoise& odometry_noise);
  /// The tag's offset in the base frame; an engaged odometry model falls back first (its
  /// state is the base's under the old offset).
  void setTagOffset(const Eigen::Vector2d& tag_offset, double init_velocity_stddev, PipelineCounters& counters);
  /// The constant-velocity filter at `tag_state`, the odometry model disengaged; the range
  /// error states go on (not their covariance with the old estimate), or are `range_errors`
  /// (an initial fix's: Initialiser::fix, made from them).
  void reset(const Eigen::Vector4d& tag_state, const Eigen::Matrix4d& covariance,
             const std::optional<RangeErrorStates>& range_errors = std::nullopt);
  bool odometryActive() const { return odometry_active_; }

  /// Starts the epoch `dt` after the last in the model that predicts it: the odometry
  /// model by the odometry's increment since its last epoch, when it is engaged, the
  /// configuration asks for it and `odom` is there and plausible; else the constant-
  /// velocity filter (after falling back, when the odometry model was engaged).
  EpochStart beginEpoch(double dt, const std::optional<OdometryPose>& odom, const PipelineParams& params,
                        PipelineCounters& counters);
  /// One range of anchor `anchor_index` at `anchor` through the model that predicts the
  /// epoch (ScalarRangeFilter::weighAndRun).
  RangeUpdate update(std::size_t anchor_index, const Eigen::Vector3d& anchor, double corrected_range, double variance,
                     double nominal_variance, const InnovationMemory& memory);
  /// Anchor `a`'s estimated range error (none without range error states).
  RangeErrorEstimate rangeError(std::size_t a) const;
  /// Every range error state of the model in use (empty without range error states).
  RangeErrorStates rangeErrorStates() const;
  /// The odometry's estimated errors (none without odometry error states).
  OdometryErrorEstimate odometryErrors() const;
  /// Forgets the range error states (the range error model they were measured against changed).
  void restartRangeErrors();
  /// Applies the epoch's pending prediction without a range.
  void predictOnly();
  /// The state predicted `dt` after the last epoch (or, with the odometry model, by the
  /// odometry since then; not by an odometry jump); true when `odom` moved it. For a
  /// prediction that must commit nothing, on a copy (the pipeline's predictTo).
  bool predictAhead(double dt, const std::optional<OdometryPose>& odom);

  /// The odometry model takes over at the constant-velocity estimate as of `stamp`, moved
  /// to the odometry's instant, with heading `yaw` and its variance.
  void engage(double yaw, double yaw_variance, const OdometryPose& odom, double stamp, PipelineCounters& counters);
  /// The constant-velocity filter takes over from the odometry one (no odometry).
  void fallBack(double init_velocity_stddev, PipelineCounters& counters);
  /// The engaged odometry model's heading and its variance, and the odometry its state is
  /// at: what a re-initialisation keeps (the odometry's own heading is continuous).
  std::pair<double, double> heading() const;
  const OdometryPose& lastOdometry() const { return last_odom_; }

  /// The tag's [x, y, vx, vy] in the world frame, whichever model predicts, and its
  /// covariance (unscaled).
  Eigen::Vector4d tagState() const;
  Eigen::Matrix4d tagCovariance() const;
  /// Predicted range to `anchor` from the predicted state of the current epoch.
  double predictedRange(const Eigen::Vector3d& anchor) const;
  /// The trace of tagCovariance()'s position block (cheap with the constant-velocity model).
  double tagPositionVarianceTrace() const;
  /// The base as the engaged odometry model has it: pose, heading and their covariance
  /// (times `covariance_scale`), the velocity's covariance from `tag_covariance`, world ->
  /// odom from `filter_odom`.
  BaseEstimate odometryBase(double covariance_scale, const Eigen::Matrix4d& tag_covariance,
                            const std::optional<OdometryPose>& filter_odom) const;

private:
  /// The two filters of one variant (FEAT = 1: with range error states; ODO: with the
  /// odometry's error states).
  template <int FEAT, bool ODO>
  struct Filters
  {
    Filters(const EkfParams& ekf, const OdometryNoise& noise, const Eigen::Vector2d& tag_offset)
      : cv(ekf), odometry(ekf, noise, tag_offset)
    {
    }
    RangeEkfT<FEAT> cv;
    OdometryEkfT<FEAT, ODO> odometry;
  };
  /// A value on the heap that copies with its owner (the pipeline's predictTo previews on a
  /// copy of MotionModels). MRPT's filters are large (each holds a CTimeLogger's hash map,
  /// about 380 kB), so the variant with error states exists only once it is switched on.
  template <class T>
  class HeapValue
  {
  public:
    HeapValue() = default;
    HeapValue(const HeapValue& other) : value_(other.value_ ? std::make_unique<T>(*other.value_) : nullptr) {}
    HeapValue& operator=(const HeapValue& other)
    {
      value_ = other.value_ ? std::make_unique<T>(*other.value_) : nullptr;
      return *this;
    }
    HeapValue(HeapValue&&) noexcept = default;
    HeapValue& operator=(HeapValue&&) noexcept = default;
    template <class... Args>
    void emplace(Args&&... args)
    {
      value_ = std::make_unique<T>(std::forward<Args>(args)...);
    }
    explicit operator bool() const { return value_ != nullptr; }
    T& operator*() const { return *value_; }
    T* operator->() const { return value_.get(); }

  private:
    std::unique_ptr<T> value_;
  };

  /// fn(the variant in use).
  template <class Fn>
  decltype(auto) withFilters(Fn&& fn)
  {
    if (odometry_states_)
      return range_states_ ? fn(*both_) : fn(*odometry_errors_);
    return range_states_ ? fn(*range_errors_) : fn(plain_);
  }
  template <class Fn>
  decltype(auto) withFilters(Fn&& fn) const
  {
    if (odometry_states_)
      return range_states_ ? fn(std::as_const(*both_)) : fn(std::as_const(*odometry_errors_));
    return range_states_ ? fn(std::as_const(*range_errors_)) : fn(plain_);
  }
  /// fn(every variant that exists).
  template <class Fn>
  void forEachVariant(Fn&& fn)
  {
    fn(plain_);
    if (range_errors_)
      fn(*range_errors_);
    if (odometry_errors_)
      fn(*odometry_errors_);
    if (both_)
      fn(*both_);
  }

  Filters<0, false> plain_;
  // The variants with error states, once their keys are > 0.
  HeapValue<Filters<1, false>> range_errors_;
  HeapValue<Filters<0, true>> odometry_errors_;
  HeapValue<Filters<1, true>> both_;
  bool range_states_ = false;     // EkfParams::rangeErrorStates()
  bool odometry_states_ = false;  // OdometryNoise::errorStates()
  bool odometry_active_ = false;
  // The odometry of the odometry model's last epoch, and the base's velocity it implied
  // (base frame), its turn rate and the velocity's variance.
  OdometryPose last_odom_;
  Eigen::Vector2d odom_velocity_ = Eigen::Vector2d::Zero();
  double odom_yaw_rate_ = 0.0;
  double odom_velocity_variance_ = 0.0;
};
}  // namespace uwb_novelty_ekf
