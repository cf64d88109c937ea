#include "uwb_novelty_ekf/pipeline/base_tracker.h"

namespace uwb_novelty_ekf
{
BaseTracker::BaseTracker(const BaseFrameParams& params) : fit_(params)
{
}

void BaseTracker::setTagOffset(const Eigen::Vector2d& tag_offset)
{
  BaseFrameParams p = fit_.params();
  p.tag_offset = tag_offset;
  fit_ = BaseFrameEstimator(p);  // validates
}

void BaseTracker::update(PipelineOutput& out, const MotionModels& motion, double covariance_scale,
                         const std::optional<OdometryPose>& filter_odom, const std::optional<OdometryPose>& odom)
{
  const std::optional<Pose2D> pose = odom ? std::optional<Pose2D>(odom->pose) : std::nullopt;
  const BaseEstimate& fitted =
      fit_.update(out.stamp, out.state, out.covariance, pose, odom ? odom->stamp : out.stamp);
  out.base = motion.odometryActive() ? motion.odometryBase(covariance_scale, out.covariance, filter_odom) : fitted;
}

void BaseTracker::preview(PipelineOutput& out, const MotionModels& motion, double covariance_scale,
                          const std::optional<OdometryPose>& filter_odom,
                          const std::optional<OdometryPose>& odom) const
{
  const std::optional<Pose2D> pose = odom ? std::optional<Pose2D>(odom->pose) : std::nullopt;
  out.base = motion.odometryActive()
                 ? motion.odometryBase(covariance_scale, out.covariance, filter_odom)
                 : fit_.preview(out.stamp, out.state, out.covariance, pose, odom ? odom->stamp : out.stamp);
}

void BaseTracker::engageWhenReady(MotionModels& motion, const PipelineParams& params, const PipelineOutput& out,
                                  const std::optional<OdometryPose>& odom, PipelineCounters& counters) const
{
  if (params.motion_model != MotionModel::kOdometry || motion.odometryActive() || !odom ||
      out.outcome != MessageOutcome::kUpdated)
    return;
  constexpr double kMaxVariance = MotionModels::kEngageHeadingStddev * MotionModels::kEngageHeadingStddev;
  if (const auto heading = fit_.odomHeading())
    if (heading->second <= kMaxVariance)
      motion.engage(wrapAngle(heading->first + odom->pose.yaw), heading->second, *odom, out.stamp, counters);
}
}  // namespace uwb_novelty_ekf
