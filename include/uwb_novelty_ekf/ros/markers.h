// rviz novelty markers: a pure function of the pipeline's output, the anchors and the
// parameters, so that it is tested without a ROS master (test/ros/test_markers.cpp).
#pragma once

#include "uwb_novelty_ekf/geometry/base_frame.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"

#include <geometry_msgs/Point.h>
#include <std_msgs/ColorRGBA.h>
#include <std_msgs/Header.h>
#include <visualization_msgs/MarkerArray.h>

#include <deque>

namespace uwb_novelty_ekf
{
/// 95 % of a 2-dof Gaussian lies inside sqrt(5.991) sigma: the covariance ellipse's size.
constexpr double kEllipseSigmas = 2.4477;
/// 95 % of a 1-dof Gaussian lies inside 1.96 sigma: the heading fan's half-width.
constexpr double kHeadingSigmas = 1.96;
constexpr double kHeadingArrowLength = 0.5;  ///< m
constexpr double kHeadingFanRadius = 0.4;    ///< m

/// Everything one marker array shows.
struct MarkerInputs
{
  std_msgs::Header header;  ///< stamp of the estimate; frame_id = the world frame
  const AnchorSet& anchors;
  const std::vector<AnchorStatistics>& statistics;  ///< per anchor (NoveltyPipeline::anchorStatistics())
  const PipelineOutput& output;                     ///< the ranges of this message, the tag's state
  const BaseEstimate& base;                         ///< the base's position and covariance (the ellipse)
  const NoveltyMappingParams& mapping;              ///< the colour scale: score_nominal .. score_saturation
  double tag_height;                                ///< m, z of the tag (the rays' start)
  double anchor_timeout;                            ///< s without a range: the anchor is drawn stale (grey)
  const std::deque<geometry_msgs::Point>& trail;    ///< the last base estimates
};

/// Namespaces: anchors (spheres coloured by the last score; grey when stale or without a
/// score), labels (id and, with range error states, its estimated range error in cm
/// ("A2 +12 cm"); score, variance), rays (tag -> anchor of each used range, coloured
/// by its score), rejected_rays (thin grey), covariance (the base's 95 % ellipse), heading
/// (an arrow) and heading_uncertainty (a fan over its 95 % interval) while the heading is
/// known (deleted otherwise), trail.
/// An empty line list is sent as DELETE (rviz flags an empty LINE_LIST as an error).
visualization_msgs::MarkerArray buildNoveltyMarkers(const MarkerInputs& in);

/// green (score_nominal or below) -> yellow -> red (score_saturation or above); grey for
/// a non-finite score (static mode, rejected range).
std_msgs::ColorRGBA scoreColour(double score, const NoveltyMappingParams& m, float alpha = 1.0f);

geometry_msgs::Point point(double x, double y, double z);
}  // namespace uwb_novelty_ekf
