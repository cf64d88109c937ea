#include "uwb_novelty_ekf/pipeline/motion_models.h"

#include <cmath>

namespace uwb_novelty_ekf
{
namespace
{
// m/s: odometry that moved the base faster than this between two epochs was reset or is
// corrupt (no ground robot drives that fast): the epoch is predicted without it.
constexpr double kMaxOdometrySpeed = 20.0;

/// The increment from `from` to `to`, or none when it is faster than a ground robot drives.
std::optional<OdometryIncrement> plausibleIncrement(const OdometryPose& from, const OdometryPose& to, double& travel)
{
  const OdometryIncrement u =
      odometryIncrement(from.pose.x, from.pose.y, from.pose.yaw, to.pose.x, to.pose.y, to.pose.yaw);
  travel = std::hypot(u.dx, u.dy);
  if (travel <= kMaxOdometrySpeed * (to.stamp - from.stamp) + 1e-3)
    return u;
  return std::nullopt;
}
}  // namespace

MotionModels::MotionModels(const EkfParams& ekf, const Eigen::Vector2d& tag_offset)
  : plain_(ekf, OdometryNoise{}, tag_offset)
{
}

void MotionModels::setParams(const EkfParams& ekf, const OdometryNoise& odometry_noise)
{
  const Eigen::Vector2d tag_offset = plain_.odometry.tagOffset();
  const bool range_states = ekf.rangeErrorStates(), odometry_states = odometry_noise.errorStates();
  if (range_states && !odometry_states && !range_errors_)
    range_errors_.emplace(ekf, odometry_noise, tag_offset);
  if (odometry_states && !range_states && !odometry_errors_)
    odometry_errors_.emplace(ekf, odometry_noise, tag_offset);
  if (odometry_states && range_states && !both_)
    both_.emplace(ekf, odometry_noise, tag_offset);
  forEachVariant([&](auto& f) {
    f.cv.setParams(ekf);
    f.odometry.setParams(ekf, odometry_noise);
  });
  if (range_states != range_states_ || odometry_states != odometry_states_)
  {
    // Error states switched on or off: the other variant takes over the estimate (its
    // range error states start afresh as the anchors are heard).
    const Eigen::Vector4d tag = tagState();
    const Eigen::Matrix4d tag_covariance = tagCovariance();
    const OdometryEkf::Vector3 base = withFilters([](auto& f) { return f.odometry.state(); });
    const OdometryEkf::Matrix3 base_covariance = withFilters([](auto& f) { return f.odometry.covariance(); });
    // What the states learnt goes on where the new variant has them too.
    const RangeErrorStates range_errors = rangeErrorStates();
    const bool had_odometry_states = odometry_states_;
    const auto odometry_errors = withFilters([](auto& f) { return f.odometry.odometryErrorStates(); });
    range_states_ = range_states;
    odometry_states_ = odometry_states;
    withFilters([&](auto& f) {
      f.cv.clearErrorStates();
      f.odometry.clearErrorStates();
      f.cv.reset(tag, tag_covariance);
      f.odometry.reset(base, base_covariance);
      if (odometry_active_)
        f.odometry.adoptErrorStates(range_errors);
      else
        f.cv.adoptErrorStates(range_errors);
      if (had_odometry_states)
        f.odometry.setOdometryErrorStates(odometry_errors.first, odometry_errors.second);
    });
  }
}

void MotionModels::setTagOffset(const Eigen::Vector2d& tag_offset, double init_velocity_stddev,
                                PipelineCounters& counters)
{
  if (odometry_active_)
    fallBack(init_velocity_stddev, counters);
  forEachVariant([&](auto& f) { f.odometry.setTagOffset(tag_offset); });
}

void MotionModels::reset(const Eigen::Vector4d& tag_state, const Eigen::Matrix4d& covariance,
                         const std::optional<RangeErrorStates>& range_errors)
{
  withFilters([&](auto& f) {
    if (odometry_active_)
      f.cv.adoptErrorStates(f.odometry.errorStates());  // the error states go on
    f.cv.reset(tag_state, covariance);
    if (range_errors)
      f.cv.adoptErrorStates(*range_errors);
  });
  odometry_active_ = false;
}

void MotionModels::restartRangeErrors()
{
  forEachVariant([](auto& f) {
    f.cv.clearErrorStates();
    f.odometry.clearErrorStates();
  });
}

EpochStart MotionModels::beginEpoch(double dt, const std::optional<OdometryPose>& odom, const PipelineParams& params,
                                    PipelineCounters& counters)
{
  EpochStart start;
  const bool odometry_model = params.motion_model == MotionModel::kOdometry;
  if (odometry_model && !odom)
    ++counters.odometry_missing;
  if (odometry_active_ && odometry_model && odom && odom->stamp >= last_odom_.stamp)
  {
    double travel = 0.0;
    const double odom_dt = odom->stamp - last_odom_.stamp;
    if (const std::optional<OdometryIncrement> increment = plausibleIncrement(last_odom_, *odom, travel))
    {
      const OdometryIncrement& u = *increment;
      if (odom_dt > 0.0)
      {
        odom_velocity_ = Eigen::Vector2d(u.dx, u.dy) / odom_dt;
        odom_yaw_rate_ = u.dyaw / odom_dt;
        odom_velocity_variance_ =
            (params.odometry_noise.along * travel + params.odometry_noise.floor) / (odom_dt * odom_dt);
      }
      last_odom_ = *odom;
      withFilters([&](auto& f) { f.odometry.beginEpoch(u, dt); });
      ++counters.odometry_epochs;
      start.motion = MotionModel::kOdometry;
      return start;
    }
    start.odometry_reset = true;
  }
  if (odometry_active_)
    fallBack(params.init_velocity_stddev, counters);
  withFilters([&](auto& f) { f.cv.beginEpoch(dt); });
  return start;
}

RangeUpdate MotionModels::update(std::size_t anchor_index, const Eigen::Vector3d& anchor, double corrected_range,
                                 double variance, double nominal_variance, const InnovationMemory& memory)
{
  return withFilters([&](auto& f) {
    return odometry_active_
               ? f.odometry.update(anchor, corrected_range, variance, nominal_variance, memory, anchor_index)
               : f.cv.update(anchor, corrected_range, variance, nominal_variance, memory, anchor_index);
  });
}

OdometryErrorEstimate MotionModels::odometryErrors() const
{
  return withFilters([](const auto& f) { return f.odometry.odometryErrors(); });
}

RangeErrorStates MotionModels::rangeErrorStates() const
{
  return withFilters([&](auto& f) { return odometry_active_ ? f.odometry.errorStates() : f.cv.errorStates(); });
}

RangeErrorEstimate MotionModels::rangeError(std::size_t a) const
{
  return withFilters([&](const auto& f) { return odometry_active_ ? f.odometry.rangeError(a) : f.cv.rangeError(a); });
}

void MotionModels::predictOnly()
{
  withFilters([&](auto& f) {
    if (odometry_active_)
      f.odometry.predictOnly();
    else
      f.cv.predictOnly();
  });
}

bool MotionModels::predictAhead(double dt, const std::optional<OdometryPose>& odom)
{
  // The odometry model moves by the odometry so far (none, or an odometry reset: the
  // estimate stays where it was).
  if (!odometry_active_)
  {
    withFilters([&](auto& f) { f.cv.beginEpoch(dt); });
    return false;
  }
  double travel = 0.0;
  const std::optional<OdometryIncrement> increment =
      odom && odom->stamp >= last_odom_.stamp ? plausibleIncrement(last_odom_, *odom, travel) : std::nullopt;
  if (increment)
    withFilters([&](auto& f) { f.odometry.beginEpoch(*increment, dt); });
  return increment.has_value();
}

void MotionModels::engage(double yaw, double yaw_variance, const OdometryPose& odom, double stamp,
                          PipelineCounters& counters)
{
  withFilters([&](auto& f) {
    // The base at the odometry's instant (the estimate is the ranges'), with the heading of
    // the fit (or the one kept through a recovery); the covariance is the filter's own
    // (unscaled) with the heading's share, the base's position correlated with its heading
    // through the lever arm.
    const Eigen::Vector2d arm = rotate(yaw, f.odometry.tagOffset());
    const Eigen::Vector2d d_base(arm.y(), -arm.x());  // d base / d yaw
    const Eigen::Vector4d tag = f.cv.state();
    const Eigen::Matrix4d tag_covariance = f.cv.covariance();
    const Eigen::Vector2d position = tag.head<2>() + tag.tail<2>() * (odom.stamp - stamp) - arm;
    OdometryEkf::Matrix3 P = OdometryEkf::Matrix3::Zero();
    P.topLeftCorner<2, 2>() = tag_covariance.topLeftCorner<2, 2>() + d_base * d_base.transpose() * yaw_variance;
    P.block<2, 1>(0, 2) = d_base * yaw_variance;
    P.block<1, 2>(2, 0) = (d_base * yaw_variance).transpose();
    P(2, 2) = yaw_variance;
    f.odometry.reset(OdometryEkf::Vector3(position.x(), position.y(), yaw), P);
    f.odometry.adoptErrorStates(f.cv.errorStates());
    // The base's velocity in its own frame, until the first increment measures it.
    odom_velocity_ = rotate(-yaw, tag.tail<2>());
    odom_velocity_variance_ = tag_covariance(2, 2);
  });
  last_odom_ = odom;
  odom_yaw_rate_ = 0.0;
  odometry_active_ = true;
  ++counters.odometry_engagements;
}

void MotionModels::fallBack(double init_velocity_stddev, PipelineCounters& counters)
{
  // The tag where the odometry filter has it, moving as the odometry last said; how fast
  // it moves now is as uncertain as at an initialisation (the robot may have stopped).
  const Eigen::Vector4d tag = tagState();
  Eigen::Matrix4d P = tagCovariance();
  P.bottomRightCorner<2, 2>() = Eigen::Matrix2d::Identity() * init_velocity_stddev * init_velocity_stddev;
  withFilters([&](auto& f) {
    f.cv.reset(tag, P);
    f.cv.adoptErrorStates(f.odometry.errorStates());
  });
  odometry_active_ = false;
  ++counters.odometry_fallbacks;
}

std::pair<double, double> MotionModels::heading() const
{
  return withFilters([](const auto& f) { return std::make_pair(f.odometry.state()[2], f.odometry.covariance()(2, 2)); });
}

Eigen::Vector4d MotionModels::tagState() const
{
  return withFilters([&](const auto& f) -> Eigen::Vector4d {
    if (!odometry_active_)
      return f.cv.state();
    const OdometryEkf::Vector3 x = f.odometry.state();
    const Eigen::Vector2d tag = f.odometry.tagPosition(x);
    // v_tag = v_base + omega x arm, the base's velocity from the odometry (base frame).
    const Eigen::Vector2d arm = tag - x.head<2>();
    const Eigen::Vector2d v = rotate(x[2], odom_velocity_) + odom_yaw_rate_ * Eigen::Vector2d(-arm.y(), arm.x());
    return Eigen::Vector4d(tag.x(), tag.y(), v.x(), v.y());
  });
}

Eigen::Matrix4d MotionModels::tagCovariance() const
{
  return withFilters([&](const auto& f) -> Eigen::Matrix4d {
    if (!odometry_active_)
      return f.cv.covariance();
    const OdometryEkf::Vector3 x = f.odometry.state();
    const OdometryEkf::Matrix3 P = f.odometry.covariance();
    Eigen::Matrix<double, 2, 3> J;
    J << 1.0, 0.0, 0.0, 0.0, 1.0, 0.0;
    J.col(2) = f.odometry.tagPositionYawDerivative(x);
    Eigen::Matrix4d C = Eigen::Matrix4d::Zero();
    C.topLeftCorner<2, 2>() = J * P * J.transpose();
    C.bottomRightCorner<2, 2>() = Eigen::Matrix2d::Identity() * odom_velocity_variance_;
    return C;
  });
}

double MotionModels::tagPositionVarianceTrace() const
{
  if (odometry_active_)
    return tagCovariance().topLeftCorner<2, 2>().trace();
  return withFilters([](const auto& f) { return f.cv.positionVarianceTrace(); });
}

double MotionModels::predictedRange(const Eigen::Vector3d& anchor) const
{
  return withFilters([&](const auto& f) {
    return odometry_active_ ? f.odometry.predictedRange(anchor) : f.cv.predictedRange(anchor);
  });
}

BaseEstimate MotionModels::odometryBase(double covariance_scale, const Eigen::Matrix4d& tag_covariance,
                                        const std::optional<OdometryPose>& filter_odom) const
{
  const OdometryEkf::Vector3 x = withFilters([](const auto& f) { return f.odometry.state(); });
  const OdometryEkf::Matrix3 P = withFilters([](const auto& f) { return f.odometry.covariance(); }) * covariance_scale;
  const Eigen::Vector2d tag_offset = withFilters([](const auto& f) { return f.odometry.tagOffset(); });
  BaseEstimate b;
  b.position = x.head<2>();
  b.velocity = rotate(x[2], odom_velocity_);
  b.covariance.topLeftCorner<2, 2>() = P.topLeftCorner<2, 2>();
  b.covariance.bottomRightCorner<2, 2>() = tag_covariance.bottomRightCorner<2, 2>();
  b.heading_known = true;
  b.yaw = x[2];
  b.yaw_variance = P(2, 2);
  b.yaw_rate = odom_yaw_rate_;
  b.lever_arm_applied = tag_offset.squaredNorm() > 0.0;
  b.has_odom = filter_odom.has_value();
  if (filter_odom)
  {
    // world -> odom from the filter's pose and the odometry's at the same instant.
    b.world_to_odom.yaw = wrapAngle(x[2] - filter_odom->pose.yaw);
    const Eigen::Vector2d t =
        b.position - rotate(b.world_to_odom.yaw, Eigen::Vector2d(filter_odom->pose.x, filter_odom->pose.y));
    b.world_to_odom.x = t.x();
    b.world_to_odom.y = t.y();
  }
  return b;
}
}  // namespace uwb_novelty_ekf
