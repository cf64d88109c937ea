// The base stage: the robot's base from the estimate. With the constant-velocity model the
// tag's estimate is turned into the base's by BaseFrameEstimator (the heading fitted from
// the odometry, the lever arm, world -> odom); with the odometry model, once it is engaged,
// the base is that filter's own pose and heading. The fit also decides when the odometry
// model may take over.
#pragma once

#include "uwb_novelty_ekf/configuration/parameters.h"
#include "uwb_novelty_ekf/geometry/base_frame.h"
#include "uwb_novelty_ekf/pipeline/motion_models.h"
#include "uwb_novelty_ekf/pipeline/pipeline_types.h"

#include <Eigen/Core>

#include <optional>

namespace uwb_novelty_ekf
{
class BaseTracker
{
public:
  /// Throws ConfigError for invalid parameters.
  explicit BaseTracker(const BaseFrameParams& params);

  const BaseFrameParams& params() const { return fit_.params(); }
  /// A new lever arm (validated; throws ConfigError): the fit starts over.
  void setTagOffset(const Eigen::Vector2d& tag_offset);
  /// Forgets the fit: the path it was fitted on was another one (a reset, a time jump, an
  /// odometry reset).
  void reset() { fit_.reset(); }

  /// out.base for the estimate in `out` (its state and reported covariance). The fit also
  /// follows the odometry filter, so that its heading is current when the constant-velocity
  /// model has to take over and hand back. `filter_odom`: the odometry the odometry
  /// filter's state is at (world -> odom); `odom`: this message's, for the fit.
  void update(PipelineOutput& out, const MotionModels& motion, double covariance_scale,
              const std::optional<OdometryPose>& filter_odom, const std::optional<OdometryPose>& odom);
  /// update() recording nothing in the fit: the base of a prediction (predictTo).
  void preview(PipelineOutput& out, const MotionModels& motion, double covariance_scale,
               const std::optional<OdometryPose>& filter_odom, const std::optional<OdometryPose>& odom) const;
  /// With motion_model odometry, after an update: the odometry model takes over from the
  /// next epoch on once the fitted heading is certain enough for it to refine
  /// (MotionModels::kEngageHeadingStddev).
  void engageWhenReady(MotionModels& motion, const PipelineParams& params, const PipelineOutput& out,
                       const std::optional<OdometryPose>& odom, PipelineCounters& counters) const;

private:
  BaseFrameEstimator fit_;
};
}  // namespace uwb_novelty_ekf
