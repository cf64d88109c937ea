// From the filter's estimate of the tag to the robot's base (ROS-free; the ROS layer and
// replay_bag both use it). Ranges fix where the tag is, not which way the robot faces, so
// the heading comes from the robot's own odometry: the odom frame's heading in the world
// frame is fitted by comparing the tag's path in the world (the filter) with the same
// point's path in the odom frame (odometry plus the lever arm). With that heading:
// - the tag's lever arm is taken off (base = tag - R(yaw) * tag_offset);
// - the velocity can be expressed in the base frame (nav_msgs/Odometry's twist);
// - world -> odom (REP-105) carries the right rotation.
// Without odometry, or until the robot has moved enough for the fit, the heading is
// unknown: the base is the tag (the offset ignored) and the orientation unobserved.
#pragma once

#include <Eigen/Core>

#include <deque>
#include <limits>
#include <optional>
#include <utility>
#include <vector>

namespace uwb_novelty_ekf
{
/// A pose in the plane: position (m) and heading (rad, counter-clockwise from x).
struct Pose2D
{
  double x = 0.0, y = 0.0, yaw = 0.0;
};

struct BaseFrameParams
{
  /// m, the tag in the base frame (x forward, y left); z is not used (the tag's height in
  /// the world is tag_height).
  Eigen::Vector2d tag_offset = Eigen::Vector2d::Zero();
  /// m of the tag's path on which the odom frame's heading is fitted (odometry drifts
  /// with distance: older samples are dropped; a robot standing still keeps its fit).
  /// Configuration key alignment_path_length.
  double alignment_path_length = 30.0;
  /// m, how far (rms, from the path's centre, each sample weighted as in the fit) the tag
  /// must have moved within the window before the fitted heading is used: a fit over a
  /// shorter path has too few independent samples for its own variance to be believed.
  /// Configuration key alignment_min_spread.
  double alignment_min_spread = 1.0;
  /// rad, the fit's standard deviation above which the heading stays unknown (0.05 rad,
  /// 3 degrees: a heading good enough to publish). Configuration key alignment_max_stddev.
  double alignment_max_stddev = 0.05;
  // No cut on the samples' position variance: each sample is weighted by its inverse
  // variance (the filter's), so an uncertain sample counts little and the fit's own
  // standard deviation decides, at any range noise.

  /// Throws ConfigError naming the first invalid parameter.
  void validate() const;
};

struct BaseEstimate
{
  Eigen::Vector2d position = Eigen::Vector2d::Zero();  ///< m, the base in the world frame
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();  ///< m/s, the base's, world frame
  Eigen::Matrix4d covariance = Eigen::Matrix4d::Zero();  ///< of [x, y, vx, vy]
  bool heading_known = false;
  double yaw = 0.0;           ///< rad, the base's heading in the world frame (when known)
  double yaw_variance = 0.0;  ///< rad^2 (when known)
  double yaw_rate = 0.0;      ///< rad/s, from odometry (0 without)
  bool lever_arm_applied = false;
  bool has_odom = false;
  /// With odometry: world -> odom such that world -> odom -> base puts the base at
  /// `position`; its rotation is the fitted heading offset (0 until there is a fit).
  Pose2D world_to_odom;
};

class BaseFrameEstimator
{
public:
  /// Throws ConfigError for invalid parameters.
  explicit BaseFrameEstimator(const BaseFrameParams& params);

  /// `tag_state` [x, y, vx, vy] and `tag_covariance`: the filter's estimate at `stamp`.
  /// `odom_base`: the base in the odom frame at `odom_stamp`, or nullopt without
  /// odometry for this estimate (a heading known from odometry within the last second is
  /// then extrapolated with its turn rate, its variance growing); when `odom_stamp` differs from `stamp` (the latest odometry is older than
  /// the ranges) the estimate is moved to `odom_stamp` with its velocity for the fit and
  /// world -> odom, so that both poses are of the same instant; `position` is of `stamp`.
  /// The result is valid until the next call.
  const BaseEstimate& update(double stamp, const Eigen::Vector4d& tag_state, const Eigen::Matrix4d& tag_covariance,
                             const std::optional<Pose2D>& odom_base, double odom_stamp);
  /// What update() would give with the fit as it is, recording nothing: for a prediction
  /// that must not change the fit (the silence timer's).
  BaseEstimate preview(double stamp, const Eigen::Vector4d& tag_state, const Eigen::Matrix4d& tag_covariance,
                       const std::optional<Pose2D>& odom_base, double odom_stamp) const;

  /// Forgets the fit (after a filter reset, a time jump or an odometry reset).
  void reset();

  /// The odom frame's fitted heading in the world frame (rad) and its variance (rad^2)
  /// once the path is spread enough (alignment_min_spread), however uncertain: for a
  /// filter that refines the heading itself (the odometry model), which needs a start
  /// and an honest variance, not a heading good enough to publish.
  std::optional<std::pair<double, double>> odomHeading() const;

  const BaseFrameParams& params() const { return params_; }

private:
  struct Sample
  {
    double path;  // m of odom path before this sample
    Eigen::Vector2d world, odom;  // the tag: filter estimate, and odometry plus lever arm
    double weight;  // 1/m^2: the inverse of the estimate's per-axis position variance
  };
  /// Weighted running sums over samples_ for the fit (O(1) per sample instead of a pass
  /// over the window: the fit runs every 0.1 m of path), relative to an origin near the
  /// path so that the centred sums keep their precision; rebuilt from the samples now and
  /// then so that the additions and removals of a long run cannot accumulate rounding.
  struct PathSums
  {
    Eigen::Vector2d world_origin = Eigen::Vector2d::Zero(), odom_origin = Eigen::Vector2d::Zero();
    double weight = 0.0;                   // sum k
    double world_sq = 0.0, odom_sq = 0.0;  // sum k |w|^2, sum k |o|^2
    Eigen::Vector2d world = Eigen::Vector2d::Zero(), odom = Eigen::Vector2d::Zero();  // sum k w, sum k o
    Eigen::Matrix2d odom_world = Eigen::Matrix2d::Zero();  // sum k o w^T
    int changes = 0;
    void add(const Sample& s, double sign);
    void rebuild(const std::deque<Sample>& samples);
  };
  static std::optional<Pose2D> usableOdometry(const std::optional<Pose2D>& odom_base, double odom_stamp);
  /// The base from the estimate and the fit as it stands.
  BaseEstimate compose(double stamp, const Eigen::Vector4d& tag_state, const Eigen::Matrix4d& tag_covariance,
                       const std::optional<Pose2D>& odom, double odom_stamp) const;
  void recordOdometry(const Pose2D& odom_base, double odom_stamp, const Eigen::Vector4d& tag_state,
                      const Eigen::Matrix4d& tag_covariance, double stamp);
  void addSample(const Eigen::Vector2d& world, const Eigen::Vector2d& odom, double position_variance);
  void fit();

  BaseFrameParams params_;
  std::deque<Sample> samples_;
  PathSums sums_;
  bool has_fit_ = false, fit_trusted_ = false, fit_spread_ = false;
  double fit_yaw_ = 0.0, fit_variance_ = 0.0;
  bool has_last_odom_ = false;
  double last_odom_yaw_ = 0.0, last_odom_stamp_ = 0.0, yaw_rate_ = 0.0;
  BaseEstimate out_;
};

/// A recorded odometry track (the base in the odom frame), for drivers that read it
/// from a bag instead of tf: poses by stamp, interpolated as tf does (linearly, the
/// heading the short way round).
class OdometryTrack
{
public:
  /// Stamps must advance: a pose not newer than the last (a driver that leaves its stamp
  /// at 0 or repeats it) is refused and counted, as is a non-finite one; false then.
  bool add(double stamp, const Pose2D& pose);
  /// Poses refused by add() so far.
  std::size_t refused() const { return refused_; }
  /// The pose at `stamp`, with the stamp it is of: interpolated between the poses around
  /// it when they are at most `max_age` apart; else the pose before it (the last one)
  /// when `stamp` is at most `max_age` after it (a gap in the odometry is missing
  /// odometry, as it was for a driver running live); nullopt otherwise.
  std::optional<std::pair<Pose2D, double>> at(double stamp, double max_age) const;
  bool empty() const { return stamps_.empty(); }
  std::size_t size() const { return stamps_.size(); }
  double lastStamp() const { return stamps_.empty() ? -std::numeric_limits<double>::infinity() : stamps_.back(); }
  /// Forgets the poses before `stamp` but the last of them (a live driver's memory).
  void dropBefore(double stamp);
  void clear();

private:
  std::vector<double> stamps_;
  std::vector<Pose2D> poses_;
  std::size_t refused_ = 0;
};

/// The rotation by `yaw`, and `a` rotated by it.
Eigen::Matrix2d rotate(double yaw);
Eigen::Vector2d rotate(double yaw, const Eigen::Vector2d& a);
/// The angle in (-pi, pi].
double wrapAngle(double a);
}  // namespace uwb_novelty_ekf
