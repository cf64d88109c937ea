// The rviz marker builder, without a master: a pure function of the pipeline's output.
#include "uwb_novelty_ekf/ros/estimate_messages.h"
#include "uwb_novelty_ekf/ros/markers.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

using namespace uwb_novelty_ekf;

namespace
{
const AnchorSet kAnchors({{"A0", {0.0, 0.0, 1.5}}, {"A1", {6.0, 0.0, 1.5}}, {"A2", {6.0, 3.0, 1.5}}});

const visualization_msgs::Marker& find(const visualization_msgs::MarkerArray& a, const std::string& ns, int id = 0)
{
  for (const auto& m : a.markers)
    if (m.ns == ns && m.id == id)
      return m;
  throw std::runtime_error("no marker " + ns);
}

RangeOutcome range(const std::string& id, double score, bool used)
{
  RangeOutcome r;
  r.anchor_id = id;
  r.score = score;
  r.effective_score = score;
  r.used = used;
  r.variance = 0.01;
  return r;
}
}  // namespace

TEST(Markers, AnchorsRaysEllipseAndTrailFromTheOutput)
{
  NoveltyMappingParams mapping;  // score_nominal 0.025 .. score_saturation 0.10
  std::vector<AnchorStatistics> stats(3);
  for (auto& s : stats)
  {
    s.has_range = true;
    s.last_stamp = 10.0;
  }
  stats[0].last_score = 0.01;   // nominal: green
  stats[1].last_score = 0.5;    // saturated: red
  stats[2].last_stamp = 5.0;    // 5 s old, anchor_timeout 2 s: stale, grey
  PipelineOutput out;
  out.state << 2.0, 1.0, 0.0, 0.0;
  out.ranges = {range("A0", 0.01, true), range("A1", 0.5, true), range("A2", 0.02, false), range("B9", 0.0, true)};
  BaseEstimate base;
  base.position = Eigen::Vector2d(1.8, 1.0);
  base.covariance = Eigen::Matrix4d::Identity();
  base.covariance(0, 0) = 0.04;  // sigma_x 0.2 m (major), sigma_y 0.1 m
  base.covariance(1, 1) = 0.01;
  std::deque<geometry_msgs::Point> trail = {point(0, 0, 0), point(1, 0, 0)};
  std_msgs::Header header;
  header.stamp.fromSec(10.0);
  header.frame_id = "map";
  const auto a = buildNoveltyMarkers({header, kAnchors, stats, out, base, mapping, 0.3, 2.0, trail});

  EXPECT_EQ(a.markers.size(), 3u * 2u + 2u + 1u + 2u + 1u);
  for (const auto& m : a.markers)
    EXPECT_EQ(m.header.frame_id, "map");
  const auto& green = find(a, "anchors", 0).color;
  EXPECT_FLOAT_EQ(green.g, 1.0f);
  EXPECT_FLOAT_EQ(green.r, 0.0f);
  const auto& red = find(a, "anchors", 1).color;
  EXPECT_FLOAT_EQ(red.r, 1.0f);
  EXPECT_FLOAT_EQ(red.g, 0.0f);
  EXPECT_FLOAT_EQ(find(a, "anchors", 2).color.r, 0.6f);  // stale: grey
  EXPECT_NE(find(a, "labels", 2).text.find("(stale)"), std::string::npos);
  // Two used ranges of known anchors -> two rays from the tag (x 2, y 1, z tag_height);
  // the unused one grey; the unknown anchor B9 none.
  const auto& rays = find(a, "rays");
  ASSERT_EQ(rays.points.size(), 4u);
  EXPECT_EQ(rays.colors.size(), 4u);
  EXPECT_DOUBLE_EQ(rays.points[0].x, 2.0);
  EXPECT_DOUBLE_EQ(rays.points[0].z, 0.3);
  EXPECT_DOUBLE_EQ(rays.points[3].x, 6.0);
  EXPECT_EQ(find(a, "rejected_rays").points.size(), 2u);
  EXPECT_EQ(find(a, "rejected_rays").action, visualization_msgs::Marker::ADD);
  // The base's 95 % ellipse: 2 x 2.4477 sigma along each axis, major along x.
  const auto& ellipse = find(a, "covariance");
  EXPECT_NEAR(ellipse.scale.x, 2 * kEllipseSigmas * 0.2, 1e-9);
  EXPECT_NEAR(ellipse.scale.y, 2 * kEllipseSigmas * 0.1, 1e-9);
  EXPECT_DOUBLE_EQ(ellipse.pose.position.x, 1.8);
  EXPECT_NEAR(std::abs(ellipse.pose.orientation.z), 0.0, 1e-9);
  EXPECT_EQ(find(a, "trail").points.size(), 2u);

  // The colour is the score the maps used (smoothed): a nominal single score on an anchor
  // whose smoothed score is saturated is drawn red, and the label shows both.
  out.ranges[0].effective_score = 0.5;
  const auto smoothed = buildNoveltyMarkers({header, kAnchors, stats, out, base, mapping, 0.3, 2.0, trail});
  EXPECT_FLOAT_EQ(find(smoothed, "anchors", 0).color.r, 1.0f);
  EXPECT_NE(find(smoothed, "labels", 0).text.find("score 0.010 (smoothed 0.500)"), std::string::npos)
      << find(smoothed, "labels", 0).text;

  // No used range: the rays line list is deleted, not sent empty.
  out.ranges = {range("A0", 0.01, false)};
  const auto b = buildNoveltyMarkers({header, kAnchors, stats, out, base, mapping, 0.3, 2.0, trail});
  EXPECT_EQ(find(b, "rays").action, visualization_msgs::Marker::DELETE);
}

// The heading: an arrow at the base along the heading and a fan over its 95 % interval
// (+-1.96 sigma) while it is known; a whole circle when the interval is wider than +-pi;
// both deleted while it is unknown (no stale arrow left in rviz).
TEST(Markers, HeadingArrowAndItsUncertaintyFan)
{
  NoveltyMappingParams mapping;
  std::vector<AnchorStatistics> stats(3);
  PipelineOutput out;
  out.state << 2.0, 1.0, 0.0, 0.0;
  BaseEstimate base;
  base.position = Eigen::Vector2d(1.8, 1.0);
  base.covariance = Eigen::Matrix4d::Identity() * 0.01;
  base.heading_known = true;
  base.yaw = 0.6;
  base.yaw_variance = 0.01;  // sigma 0.1 rad
  const std::deque<geometry_msgs::Point> trail;
  std_msgs::Header header;
  header.frame_id = "map";
  const auto a = buildNoveltyMarkers({header, kAnchors, stats, out, base, mapping, 0.3, 2.0, trail});
  const auto& arrow = find(a, "heading");
  EXPECT_EQ(arrow.action, visualization_msgs::Marker::ADD);
  EXPECT_DOUBLE_EQ(arrow.pose.position.x, 1.8);
  EXPECT_NEAR(2 * std::atan2(arrow.pose.orientation.z, arrow.pose.orientation.w), 0.6, 1e-9);
  const auto& fan = find(a, "heading_uncertainty");
  ASSERT_EQ(fan.points.size() % 3, 0u);
  ASSERT_GE(fan.points.size(), 3u);
  const auto angle = [&](const geometry_msgs::Point& p) { return std::atan2(p.y - 1.0, p.x - 1.8); };
  EXPECT_NEAR(angle(fan.points[1]), 0.6 - 1.96 * 0.1, 1e-9);
  EXPECT_NEAR(angle(fan.points[fan.points.size() - 1]), 0.6 + 1.96 * 0.1, 1e-9);
  EXPECT_NEAR(std::hypot(fan.points[1].x - 1.8, fan.points[1].y - 1.0), kHeadingFanRadius, 1e-9);
  base.yaw_variance = 100.0;  // a heading barely known: the whole circle, not more
  const auto wide = buildNoveltyMarkers({header, kAnchors, stats, out, base, mapping, 0.3, 2.0, trail});
  const auto& whole = find(wide, "heading_uncertainty").points;
  EXPECT_NEAR(std::cos(angle(whole[1])), std::cos(0.6 - M_PI), 1e-9);
  EXPECT_NEAR(std::cos(angle(whole.back())), std::cos(0.6 + M_PI), 1e-9);
  base.heading_known = false;
  const auto unknown = buildNoveltyMarkers({header, kAnchors, stats, out, base, mapping, 0.3, 2.0, trail});
  EXPECT_EQ(find(unknown, "heading").action, visualization_msgs::Marker::DELETE);
  EXPECT_EQ(find(unknown, "heading_uncertainty").action, visualization_msgs::Marker::DELETE);
}

// With range error states each anchor's label carries its estimated range error, rounded
// to the centimetre ("A2 +12 cm"); an anchor without a state, or without error states at
// all, keeps the label it had.
TEST(Markers, TheAnchorLabelShowsItsEstimatedRangeErrorInCentimetres)
{
  NoveltyMappingParams mapping;
  std::vector<AnchorStatistics> stats(3);
  for (auto& s : stats)
  {
    s.has_range = true;
    s.last_stamp = 10.0;
  }
  PipelineOutput out;
  BaseEstimate base;
  base.covariance = Eigen::Matrix4d::Identity() * 0.01;
  const std::deque<geometry_msgs::Point> trail;
  std_msgs::Header header;
  header.stamp.fromSec(10.0);
  const auto label = [&](int i) {
    return find(buildNoveltyMarkers({header, kAnchors, stats, out, base, mapping, 0.3, 2.0, trail}), "labels", i)
        .text;
  };
  const std::string without = label(2);
  EXPECT_EQ(without.rfind("A2\n", 0), 0u) << without;

  RangeErrorEstimate a0, a2;
  a0.estimated = a2.estimated = true;
  a0.error = -0.004;  // rounds to 0: "+0 cm", never "-0 cm"
  a2.error = 0.1249;
  out.range_errors = {a0, RangeErrorEstimate{}, a2};
  EXPECT_EQ(label(2).rfind("A2 +12 cm\n", 0), 0u) << label(2);
  EXPECT_EQ(label(2).substr(label(2).find('\n')), without.substr(without.find('\n')));  // the rest as before
  EXPECT_EQ(label(0).rfind("A0 +0 cm\n", 0), 0u) << label(0);
  EXPECT_EQ(label(1).rfind("A1\n", 0), 0u) << label(1);  // no state yet
  out.range_errors[2].error = -0.376;
  EXPECT_EQ(label(2).rfind("A2 -38 cm\n", 0), 0u) << label(2);
  stats[2].last_stamp = 5.0;  // stale
  EXPECT_EQ(label(2).rfind("A2 -38 cm (stale)\n", 0), 0u) << label(2);
}

TEST(Markers, ScoreColourRampsFromNominalToSaturation)
{
  NoveltyMappingParams m;
  m.score_nominal = 0.1;
  m.score_saturation = 0.3;
  const auto half = scoreColour(0.2, m);
  EXPECT_FLOAT_EQ(half.r, 1.0f);
  EXPECT_FLOAT_EQ(half.g, 1.0f);  // yellow half-way
  EXPECT_FLOAT_EQ(scoreColour(std::numeric_limits<double>::quiet_NaN(), m).b, 0.6f);
  EXPECT_FLOAT_EQ(scoreColour(0.05, m, 0.5f).a, 0.5f);
}

// The estimate's messages (estimate_messages.h).
TEST(EstimateMessages, TwistInTheBaseFrameAndTheTransformByFrames)
{
  BaseEstimate base;
  base.position = Eigen::Vector2d(1.0, 2.0);
  base.velocity = Eigen::Vector2d(0.0, 0.5);  // world frame: moving along +y
  base.covariance = Eigen::Matrix4d::Identity() * 0.01;
  base.covariance(2, 2) = 0.04;              // var(vx) world
  base.heading_known = true;
  base.yaw = M_PI / 2;                        // facing +y: forward speed 0.5
  base.yaw_rate = 0.1;
  std_msgs::Header h;
  h.frame_id = "map";
  const nav_msgs::Odometry o = odometryMessage(h, "base_link", base);
  EXPECT_EQ(o.child_frame_id, "base_link");
  EXPECT_NEAR(o.twist.twist.linear.x, 0.5, 1e-12);
  EXPECT_NEAR(o.twist.twist.linear.y, 0.0, 1e-12);
  EXPECT_DOUBLE_EQ(o.twist.twist.angular.z, 0.1);
  EXPECT_NEAR(o.twist.covariance[7], 0.04, 1e-12) << "world vx is the base's sideways axis";
  // the heading and its variance (before, yaw stayed unobserved).
  base.yaw_variance = 0.003;
  const nav_msgs::Odometry with_heading = odometryMessage(h, "base_link", base);
  EXPECT_NEAR(with_heading.pose.pose.orientation.z, std::sin(M_PI / 4), 1e-12);
  EXPECT_NEAR(with_heading.pose.pose.orientation.w, std::cos(M_PI / 4), 1e-12);
  EXPECT_DOUBLE_EQ(with_heading.pose.covariance[35], 0.003);
  base.heading_known = false;
  const nav_msgs::Odometry u = odometryMessage(h, "base_link", base);
  EXPECT_DOUBLE_EQ(u.pose.covariance[35], kUnobservedVariance);  // no heading: yaw unobserved
  EXPECT_DOUBLE_EQ(u.pose.pose.orientation.w, 1.0);
  EXPECT_DOUBLE_EQ(u.twist.twist.linear.y, 0.0);
  EXPECT_DOUBLE_EQ(u.twist.covariance[0], kUnobservedVariance);
  EXPECT_DOUBLE_EQ(worldVelocityMessage(h, base).twist.twist.linear.y, 0.5);

  // Without odom_frame: world -> base; with it: world -> odom only with odometry.
  const auto direct = estimateTransform(h, "", "base_link", base);
  ASSERT_TRUE(direct.has_value());
  EXPECT_EQ(direct->child_frame_id, "base_link");
  EXPECT_DOUBLE_EQ(direct->transform.translation.y, 2.0);
  EXPECT_FALSE(estimateTransform(h, "odom", "base_link", base).has_value());
  base.has_odom = true;
  base.world_to_odom = {3.0, 4.0, 0.5};
  const auto chain = estimateTransform(h, "odom", "base_link", base);
  ASSERT_TRUE(chain.has_value());
  EXPECT_EQ(chain->child_frame_id, "odom");
  EXPECT_DOUBLE_EQ(chain->transform.translation.x, 3.0);
  EXPECT_NEAR(chain->transform.rotation.z, std::sin(0.25), 1e-12);
}
