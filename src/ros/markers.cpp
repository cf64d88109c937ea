#include "uwb_novelty_ekf/ros/markers.h"

#include <Eigen/Eigenvalues>
#include <tf2/LinearMath/Quaternion.h>
#include <tf2_geometry_msgs/tf2_geometry_msgs.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>

namespace uwb_novelty_ekf
{
std_msgs::ColorRGBA scoreColour(double score, const NoveltyMappingParams& m, float alpha)
{
  std_msgs::ColorRGBA c;
  c.a = alpha;
  if (!std::isfinite(score))
  {
    c.r = c.g = c.b = 0.6f;
    return c;
  }
  const double t = std::clamp((score - m.score_nominal) / (m.score_saturation - m.score_nominal), 0.0, 1.0);
  c.r = static_cast<float>(std::min(1.0, 2.0 * t));
  c.g = static_cast<float>(std::min(1.0, 2.0 * (1.0 - t)));
  c.b = 0.0f;
  return c;
}

geometry_msgs::Point point(double x, double y, double z)
{
  geometry_msgs::Point p;
  p.x = x;
  p.y = y;
  p.z = z;
  return p;
}

namespace
{
visualization_msgs::Marker makeMarker(const MarkerInputs& in, const std::string& ns, int id, int type)
{
  visualization_msgs::Marker mk;
  mk.header = in.header;
  mk.ns = ns;
  mk.id = id;
  mk.type = type;
  mk.action = visualization_msgs::Marker::ADD;
  mk.pose.orientation.w = 1.0;
  return mk;
}

// " +12 cm": anchor i's estimated range error (range_error_sigma > 0), rounded to the
// centimetre; "" when it has none.
std::string rangeErrorText(const MarkerInputs& in, std::size_t i)
{
  if (i >= in.output.range_errors.size() || !in.output.range_errors[i].estimated ||
      !std::isfinite(in.output.range_errors[i].error))
    return "";
  char text[32];
  std::snprintf(text, sizeof(text), " %+ld cm", std::lround(100.0 * in.output.range_errors[i].error));
  return text;
}

// A sphere and a label per anchor.
void addAnchors(const MarkerInputs& in, visualization_msgs::MarkerArray& array)
{
  const double now = in.header.stamp.toSec();
  for (std::size_t i = 0; i < in.anchors.size(); ++i)
  {
    const Anchor& a = in.anchors[i];
    const AnchorStatistics& s = in.statistics[i];
    const bool stale = !s.has_range || now - s.last_stamp > in.anchor_timeout;
    // The score the maps used for this message's range (smoothed per anchor), when the
    // anchor has one: the colour then says what the filter made of the anchor.
    double variance = std::numeric_limits<double>::quiet_NaN(), effective = s.last_score;
    for (const RangeOutcome& r : in.output.ranges)
      if (r.anchor_id == a.id)
      {
        variance = r.variance;
        if (std::isfinite(r.effective_score))
          effective = r.effective_score;
      }
    auto sphere = makeMarker(in, "anchors", static_cast<int>(i), visualization_msgs::Marker::SPHERE);
    sphere.pose.position = point(a.position.x(), a.position.y(), a.position.z());
    sphere.scale.x = sphere.scale.y = sphere.scale.z = 0.25;
    sphere.color = scoreColour(stale ? std::numeric_limits<double>::quiet_NaN() : effective, in.mapping);
    array.markers.push_back(sphere);
    auto label = makeMarker(in, "labels", static_cast<int>(i), visualization_msgs::Marker::TEXT_VIEW_FACING);
    label.pose.position = point(a.position.x(), a.position.y(), a.position.z() + 0.35);
    label.scale.z = 0.15;
    label.color.r = label.color.g = label.color.b = label.color.a = 1.0f;
    char text[160];
    std::snprintf(text, sizeof(text), "%s%s%s\nscore %.3f (smoothed %.3f)\nvar %.4f", a.id.c_str(),
                  rangeErrorText(in, i).c_str(), stale ? " (stale)" : "", s.last_score, effective, variance);
    label.text = text;
    array.markers.push_back(label);
  }
}

// Tag -> anchor for every range of the message: used ones coloured by score, the others grey.
void addRays(const MarkerInputs& in, visualization_msgs::MarkerArray& array)
{
  auto rays = makeMarker(in, "rays", 0, visualization_msgs::Marker::LINE_LIST);
  rays.scale.x = 0.02;
  auto rejected = makeMarker(in, "rejected_rays", 0, visualization_msgs::Marker::LINE_LIST);
  rejected.scale.x = 0.01;
  rejected.color.r = rejected.color.g = rejected.color.b = 0.5f;
  rejected.color.a = 0.6f;
  const geometry_msgs::Point tag = point(in.output.state[0], in.output.state[1], in.tag_height);
  for (const RangeOutcome& r : in.output.ranges)
  {
    const auto idx = in.anchors.indexOf(r.anchor_id);
    if (!idx)
      continue;
    const Eigen::Vector3d& p = in.anchors[*idx].position;
    auto& target = r.used ? rays : rejected;
    target.points.push_back(tag);
    target.points.push_back(point(p.x(), p.y(), p.z()));
    if (r.used)
    {
      const auto c = scoreColour(r.score, in.mapping);
      rays.colors.push_back(c);
      rays.colors.push_back(c);
    }
  }
  // rviz flags an empty LINE_LIST as an error: delete the previous one instead.
  for (auto* lines : {&rays, &rejected})
  {
    if (lines->points.empty())
      lines->action = visualization_msgs::Marker::DELETE;
    array.markers.push_back(*lines);
  }
}

visualization_msgs::Marker covarianceEllipse(const MarkerInputs& in)
{
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(in.base.covariance.topLeftCorner<2, 2>());
  const Eigen::Vector2d l = eig.eigenvalues().cwiseMax(1e-12);
  const Eigen::Vector2d major = eig.eigenvectors().col(1);
  auto ellipse = makeMarker(in, "covariance", 0, visualization_msgs::Marker::CYLINDER);
  ellipse.pose.position = point(in.base.position.x(), in.base.position.y(), 0.01);
  tf2::Quaternion q;
  q.setRPY(0, 0, std::atan2(major.y(), major.x()));
  ellipse.pose.orientation = tf2::toMsg(q);
  ellipse.scale.x = 2 * kEllipseSigmas * std::sqrt(l[1]);
  ellipse.scale.y = 2 * kEllipseSigmas * std::sqrt(l[0]);
  ellipse.scale.z = 0.01;
  ellipse.color.b = 1.0f;
  ellipse.color.a = 0.35f;
  return ellipse;
}
// The base's heading when it is known: an arrow along it, and a fan over its 95 %
// interval (the whole circle when that is wider than +-pi). Unknown: both deleted.
void addHeading(const MarkerInputs& in, visualization_msgs::MarkerArray& array)
{
  auto arrow = makeMarker(in, "heading", 0, visualization_msgs::Marker::ARROW);
  auto fan = makeMarker(in, "heading_uncertainty", 0, visualization_msgs::Marker::TRIANGLE_LIST);
  if (!in.base.heading_known || !std::isfinite(in.base.yaw))
  {
    arrow.action = fan.action = visualization_msgs::Marker::DELETE;
    array.markers.push_back(arrow);
    array.markers.push_back(fan);
    return;
  }
  const double x = in.base.position.x(), y = in.base.position.y(), yaw = in.base.yaw;
  arrow.pose.position = point(x, y, 0.02);
  tf2::Quaternion q;
  q.setRPY(0, 0, yaw);
  arrow.pose.orientation = tf2::toMsg(q);
  arrow.scale.x = kHeadingArrowLength;
  arrow.scale.y = arrow.scale.z = 0.05;
  arrow.color.r = arrow.color.g = arrow.color.b = 0.9f;
  arrow.color.a = 1.0f;
  const double half = std::min(M_PI, kHeadingSigmas * std::sqrt(std::max(in.base.yaw_variance, 0.0)));
  constexpr int kSegments = 16;
  fan.scale.x = fan.scale.y = fan.scale.z = 1.0;  // TRIANGLE_LIST: a multiplier of the points
  fan.color.r = 0.6f;
  fan.color.g = 0.8f;
  fan.color.b = 1.0f;
  fan.color.a = 0.35f;
  for (int k = 0; k < kSegments; ++k)
  {
    const double a0 = yaw - half + 2 * half * k / kSegments, a1 = yaw - half + 2 * half * (k + 1) / kSegments;
    fan.points.push_back(point(x, y, 0.015));
    fan.points.push_back(point(x + kHeadingFanRadius * std::cos(a0), y + kHeadingFanRadius * std::sin(a0), 0.015));
    fan.points.push_back(point(x + kHeadingFanRadius * std::cos(a1), y + kHeadingFanRadius * std::sin(a1), 0.015));
  }
  array.markers.push_back(arrow);
  array.markers.push_back(fan);
}
}  // namespace

visualization_msgs::MarkerArray buildNoveltyMarkers(const MarkerInputs& in)
{
  visualization_msgs::MarkerArray array;
  addAnchors(in, array);
  addRays(in, array);
  array.markers.push_back(covarianceEllipse(in));
  addHeading(in, array);
  auto trail = makeMarker(in, "trail", 0, visualization_msgs::Marker::LINE_STRIP);
  trail.scale.x = 0.02;
  trail.color.r = 0.1f;
  trail.color.g = 0.4f;
  trail.color.b = 1.0f;
  trail.color.a = 1.0f;
  trail.points.assign(in.trail.begin(), in.trail.end());
  array.markers.push_back(trail);
  return array;
}
}  // namespace uwb_novelty_ekf
