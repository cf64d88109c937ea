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
  : ekf_(ekf), odometry_ekf_(ekf, OdometryNoise{}, tag_offset)
{
}

void MotionModels::setParams(const EkfParams& ekf, const OdometryNoise& odometry_noise)
{
  ekf_.setParams(ekf);
  odometry_ekf_.setParams(ekf, odometry_noise);
}

void MotionModels::setTagOffset(const Eigen::Vector2d& tag_offset, double init_velocity_stddev,
                                PipelineCounters& counters)
{
  if (odometry_active_)
    fallBack(init_velocity_stddev, counters);
  odometry_ekf_.setTagOffset(tag_offset);
}

void MotionModels::reset(const Eigen::Vector4d& tag_state, const Eigen::Matrix4d& covariance)
{
  ekf_.reset(tag_state, covariance);
  odometry_active_ = false;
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
      odometry_ekf_.beginEpoch(u);
      ++counters.odometry_epochs;
      start.motion = MotionModel::kOdometry;
      return start;
    }
    start.odometry_reset = true;
  }
  if (odometry_active_)
    fallBack(params.init_velocity_stddev, counters);
  ekf_.beginEpoch(dt);
  return start;
}

RangeUpdate MotionModels::update(const Eigen::Vector3d& anchor, double corrected_range, double variance,
                                 double nominal_variance, const InnovationMemory& memory)
{
  return odometry_active_ ? odometry_ekf_.update(anchor, corrected_range, variance, nominal_variance, memory)
                          : ekf_.update(anchor, corrected_range, variance, nominal_variance, memory);
}

void MotionModels::predictOnly()
{
  if (odometry_active_)
    odometry_ekf_.predictOnly();
  else
    ekf_.predictOnly();
}

bool MotionModels::predictAhead(double dt, const std::optional<OdometryPose>& odom)
{
  // The odometry model moves by the odometry so far (none, or an odometry reset: the
  // estimate stays where it was).
  if (!odometry_active_)
  {
    ekf_.beginEpoch(dt);
    return false;
  }
  double travel = 0.0;
  const std::optional<OdometryIncrement> increment =
      odom && odom->stamp >= last_odom_.stamp ? plausibleIncrement(last_odom_, *odom, travel) : std::nullopt;
  if (increment)
    odometry_ekf_.beginEpoch(*increment);
  return increment.has_value();
}

void MotionModels::engage(double yaw, double yaw_variance, const OdometryPose& odom, double stamp,
                          PipelineCounters& counters)
{
  // The base at the odometry's instant (the estimate is the ranges'), with the heading of
  // the fit (or the one kept through a recovery); the covariance is the filter's own
  // (unscaled) with the heading's share, the base's position correlated with its heading
  // through the lever arm.
  const Eigen::Vector2d arm = rotate(yaw, odometry_ekf_.tagOffset());
  const Eigen::Vector2d d_base(arm.y(), -arm.x());  // d base / d yaw
  const Eigen::Vector4d tag = ekf_.state();
  const Eigen::Vector2d position = tag.head<2>() + tag.tail<2>() * (odom.stamp - stamp) - arm;
  OdometryEkf::Matrix3 P = OdometryEkf::Matrix3::Zero();
  P.topLeftCorner<2, 2>() = ekf_.covariance().topLeftCorner<2, 2>() + d_base * d_base.transpose() * yaw_variance;
  P.block<2, 1>(0, 2) = d_base * yaw_variance;
  P.block<1, 2>(2, 0) = (d_base * yaw_variance).transpose();
  P(2, 2) = yaw_variance;
  odometry_ekf_.reset(OdometryEkf::Vector3(position.x(), position.y(), yaw), P);
  last_odom_ = odom;
  // The base's velocity in its own frame, until the first increment measures it.
  odom_velocity_ = rotate(-yaw, tag.tail<2>());
  odom_yaw_rate_ = 0.0;
  odom_velocity_variance_ = ekf_.covariance()(2, 2);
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
  ekf_.reset(tag, P);
  odometry_active_ = false;
  ++counters.odometry_fallbacks;
}

std::pair<double, double> MotionModels::heading() const
{
  return {odometry_ekf_.state()[2], odometry_ekf_.covariance()(2, 2)};
}

Eigen::Vector4d MotionModels::tagState() const
{
  if (!odometry_active_)
    return ekf_.state();
  const OdometryEkf::Vector3 x = odometry_ekf_.state();
  const Eigen::Vector2d tag = odometry_ekf_.tagPosition(x);
  // v_tag = v_base + omega x arm, the base's velocity from the odometry (base frame).
  const Eigen::Vector2d arm = tag - x.head<2>();
  const Eigen::Vector2d v = rotate(x[2], odom_velocity_) + odom_yaw_rate_ * Eigen::Vector2d(-arm.y(), arm.x());
  return Eigen::Vector4d(tag.x(), tag.y(), v.x(), v.y());
}

Eigen::Matrix4d MotionModels::tagCovariance() const
{
  if (!odometry_active_)
    return ekf_.covariance();
  const OdometryEkf::Vector3 x = odometry_ekf_.state();
  const OdometryEkf::Matrix3 P = odometry_ekf_.covariance();
  Eigen::Matrix<double, 2, 3> J;
  J << 1.0, 0.0, 0.0, 0.0, 1.0, 0.0;
  J.col(2) = odometry_ekf_.tagPositionYawDerivative(x);
  Eigen::Matrix4d C = Eigen::Matrix4d::Zero();
  C.topLeftCorner<2, 2>() = J * P * J.transpose();
  C.bottomRightCorner<2, 2>() = Eigen::Matrix2d::Identity() * odom_velocity_variance_;
  return C;
}

double MotionModels::tagPositionVarianceTrace() const
{
  return odometry_active_ ? tagCovariance().topLeftCorner<2, 2>().trace() : ekf_.positionVarianceTrace();
}

double MotionModels::predictedRange(const Eigen::Vector3d& anchor) const
{
  return odometry_active_ ? odometry_ekf_.predictedRange(anchor) : ekf_.predictedRange(anchor);
}

BaseEstimate MotionModels::odometryBase(double covariance_scale, const Eigen::Matrix4d& tag_covariance,
                                        const std::optional<OdometryPose>& filter_odom) const
{
  const OdometryEkf::Vector3 x = odometry_ekf_.state();
  const OdometryEkf::Matrix3 P = odometry_ekf_.covariance() * covariance_scale;
  BaseEstimate b;
  b.position = x.head<2>();
  b.velocity = rotate(x[2], odom_velocity_);
  b.covariance.topLeftCorner<2, 2>() = P.topLeftCorner<2, 2>();
  b.covariance.bottomRightCorner<2, 2>() = tag_covariance.bottomRightCorner<2, 2>();
  b.heading_known = true;
  b.yaw = x[2];
  b.yaw_variance = P(2, 2);
  b.yaw_rate = odom_yaw_rate_;
  b.lever_arm_applied = odometry_ekf_.tagOffset().squaredNorm() > 0.0;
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
