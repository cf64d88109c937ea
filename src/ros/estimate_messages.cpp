#include "uwb_novelty_ekf/ros/estimate_messages.h"

#include <tf2/LinearMath/Quaternion.h>
#include <tf2_geometry_msgs/tf2_geometry_msgs.h>

#include <Eigen/Core>

#include <cmath>

namespace uwb_novelty_ekf
{
namespace
{
template <typename Covariance>
void setPlanar(Covariance& c, const Eigen::Matrix2d& block)
{
  c[0] = block(0, 0);
  c[1] = c[6] = block(0, 1);
  c[7] = block(1, 1);
  c[14] = c[21] = c[28] = c[35] = kUnobservedVariance;
}
}  // namespace

nav_msgs::Odometry odometryMessage(const std_msgs::Header& header, const std::string& base_frame,
                                   const BaseEstimate& base)
{
  nav_msgs::Odometry odom;
  odom.header = header;
  odom.child_frame_id = base_frame;
  odom.pose.pose.position.x = base.position.x();
  odom.pose.pose.position.y = base.position.y();
  odom.pose.pose.orientation.w = 1.0;
  setPlanar(odom.pose.covariance, base.covariance.topLeftCorner<2, 2>());
  if (base.heading_known)
  {
    // The heading (BaseFrameEstimator's fit, or the odometry filter's own) and its variance.
    odom.pose.pose.orientation = tf2::toMsg(tf2::Quaternion(tf2::Vector3(0, 0, 1), base.yaw));
    odom.pose.covariance[35] = base.yaw_variance;
    const double c = std::cos(base.yaw), s = std::sin(base.yaw);
    Eigen::Matrix2d world_to_base;
    world_to_base << c, s, -s, c;
    const Eigen::Vector2d v = world_to_base * base.velocity;
    odom.twist.twist.linear.x = v.x();
    odom.twist.twist.linear.y = v.y();
    odom.twist.twist.angular.z = base.yaw_rate;
    setPlanar(odom.twist.covariance,
              world_to_base * base.covariance.bottomRightCorner<2, 2>() * world_to_base.transpose());
  }
  else
    setPlanar(odom.twist.covariance, Eigen::Matrix2d::Identity() * kUnobservedVariance);
  return odom;
}

geometry_msgs::TwistWithCovarianceStamped worldVelocityMessage(const std_msgs::Header& header,
                                                               const BaseEstimate& base)
{
  geometry_msgs::TwistWithCovarianceStamped velocity;
  velocity.header = header;
  velocity.twist.twist.linear.x = base.velocity.x();
  velocity.twist.twist.linear.y = base.velocity.y();
  setPlanar(velocity.twist.covariance, base.covariance.bottomRightCorner<2, 2>());
  return velocity;
}

std::optional<geometry_msgs::TransformStamped> estimateTransform(const std_msgs::Header& header,
                                                                 const std::string& odom_frame,
                                                                 const std::string& base_frame,
                                                                 const BaseEstimate& base)
{
  geometry_msgs::TransformStamped t;
  t.header = header;
  if (odom_frame.empty())
  {
    t.child_frame_id = base_frame;
    t.transform.translation.x = base.position.x();
    t.transform.translation.y = base.position.y();
    t.transform.rotation.w = 1.0;
    return t;
  }
  if (!base.has_odom)
    return std::nullopt;
  // REP-105: world -> odom, so that world -> odom -> base puts the base at the estimate.
  t.child_frame_id = odom_frame;
  t.transform.translation.x = base.world_to_odom.x;
  t.transform.translation.y = base.world_to_odom.y;
  t.transform.rotation = tf2::toMsg(tf2::Quaternion(tf2::Vector3(0, 0, 1), base.world_to_odom.yaw));
  return t;
}
}  // namespace uwb_novelty_ekf
