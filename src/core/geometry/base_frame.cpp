#include "uwb_novelty_ekf/geometry/base_frame.h"

#include "uwb_novelty_ekf/errors.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Geometry>
#include <string>

namespace uwb_novelty_ekf
{
namespace
{
// A new fit sample once the tag has moved this far in the odom frame: a robot standing
// still adds nothing to the fit, and must not push the moving part out of the window.
constexpr double kSampleSpacing = 0.1;  // m
// Successive samples 0.1 m apart are far from independent (the filter's error is
// correlated over metres of path): the fit's variance assumes one independent sample
// in this many.
constexpr double kCorrelatedSamples = 10.0;
// s: how long the last odometry heading is extrapolated when odometry misses estimates,
// and the turn-rate uncertainty that grows its variance meanwhile.
constexpr double kHeadingCoast = 1.0;
constexpr double kCoastYawRateStddev = 0.5;  // rad/s
// Once the heading is used, it stays used until the fit is this much worse than needed
// to start: a heading that flickers would move the base by the lever arm each time.
constexpr double kTrustHysteresis = 2.0;
// Sample additions and removals after which the fit's running sums are rebuilt.
constexpr int kSumsRebuildPeriod = 1000;
}  // namespace

Eigen::Matrix2d rotate(double yaw)
{
  return Eigen::Rotation2Dd(yaw).toRotationMatrix();
}

Eigen::Vector2d rotate(double yaw, const Eigen::Vector2d& a)
{
  return rotate(yaw) * a;
}

double wrapAngle(double a)
{
  a = std::remainder(a, 2.0 * M_PI);
  return a <= -M_PI ? a + 2.0 * M_PI : a;
}

bool OdometryTrack::add(double stamp, const Pose2D& pose)
{
  if (!std::isfinite(stamp) || !std::isfinite(pose.x) || !std::isfinite(pose.y) || !std::isfinite(pose.yaw) ||
      (!stamps_.empty() && !(stamp > stamps_.back())))
  {
    ++refused_;
    return false;
  }
  stamps_.push_back(stamp);
  poses_.push_back(pose);
  return true;
}

void OdometryTrack::dropBefore(double stamp)
{
  const auto first = std::lower_bound(stamps_.begin(), stamps_.end(), stamp);
  const std::size_t n = static_cast<std::size_t>(first - stamps_.begin());
  if (n <= 1)
    return;
  stamps_.erase(stamps_.begin(), stamps_.begin() + static_cast<std::ptrdiff_t>(n - 1));
  poses_.erase(poses_.begin(), poses_.begin() + static_cast<std::ptrdiff_t>(n - 1));
}

void OdometryTrack::clear()
{
  stamps_.clear();
  poses_.clear();
}

std::optional<std::pair<Pose2D, double>> OdometryTrack::at(double stamp, double max_age) const
{
  if (stamps_.empty() || stamp < stamps_.front())
    return std::nullopt;
  if (stamp >= stamps_.back())
  {
    if (stamp - stamps_.back() > max_age)
      return std::nullopt;
    return std::make_pair(poses_.back(), stamps_.back());
  }
  const std::size_t i = static_cast<std::size_t>(std::upper_bound(stamps_.begin(), stamps_.end(), stamp) - stamps_.begin());
  const Pose2D& a = poses_[i - 1];
  const Pose2D& b = poses_[i];
  const double span = stamps_[i] - stamps_[i - 1];
  if (span > max_age)
  {
    // A gap: what a live driver had at `stamp` was the pose before it.
    if (stamp - stamps_[i - 1] > max_age)
      return std::nullopt;
    return std::make_pair(a, stamps_[i - 1]);
  }
  const double f = span > 0.0 ? (stamp - stamps_[i - 1]) / span : 0.0;
  Pose2D p{a.x + f * (b.x - a.x), a.y + f * (b.y - a.y), wrapAngle(a.yaw + f * wrapAngle(b.yaw - a.yaw))};
  return std::make_pair(p, stamp);
}

void BaseFrameParams::validate() const
{
  if (!tag_offset.allFinite() || tag_offset.norm() > 100.0)
    throw ConfigError("tag_offset: must be finite and within 100 m of the base");
  if (!std::isfinite(alignment_path_length) || !(alignment_path_length > 0.0))
    throw ConfigError("alignment_path_length: must be > 0 m");
  if (!std::isfinite(alignment_min_spread) || !(alignment_min_spread > 0.0))
    throw ConfigError("alignment_min_spread: must be > 0 m");
  if (!std::isfinite(alignment_max_stddev) || !(alignment_max_stddev > 0.0))
    throw ConfigError("alignment_max_stddev: must be > 0 rad");
}

BaseFrameEstimator::BaseFrameEstimator(const BaseFrameParams& params) : params_(params)
{
  params_.validate();
}

void BaseFrameEstimator::reset()
{
  samples_.clear();
  sums_ = PathSums{};
  has_fit_ = fit_trusted_ = fit_spread_ = false;
  fit_yaw_ = fit_variance_ = 0.0;
  has_last_odom_ = false;
  yaw_rate_ = 0.0;
}

const BaseEstimate& BaseFrameEstimator::update(double stamp, const Eigen::Vector4d& tag_state,
                                               const Eigen::Matrix4d& tag_covariance,
                                               const std::optional<Pose2D>& odom_base, double odom_stamp)
{
  const std::optional<Pose2D> odom = usableOdometry(odom_base, odom_stamp);
  if (odom)
    recordOdometry(*odom, odom_stamp, tag_state, tag_covariance, stamp);
  out_ = compose(stamp, tag_state, tag_covariance, odom, odom_stamp);
  return out_;
}

BaseEstimate BaseFrameEstimator::preview(double stamp, const Eigen::Vector4d& tag_state,
                                         const Eigen::Matrix4d& tag_covariance,
                                         const std::optional<Pose2D>& odom_base, double odom_stamp) const
{
  return compose(stamp, tag_state, tag_covariance, usableOdometry(odom_base, odom_stamp), odom_stamp);
}

std::optional<Pose2D> BaseFrameEstimator::usableOdometry(const std::optional<Pose2D>& odom_base, double odom_stamp)
{
  // Non-finite odometry (pose or stamp) is no odometry: it must not reach the fit or the
  // published transform.
  const bool ok = odom_base && std::isfinite(odom_base->x) && std::isfinite(odom_base->y) &&
                  std::isfinite(odom_base->yaw) && std::isfinite(odom_stamp);
  return ok ? odom_base : std::nullopt;
}

BaseEstimate BaseFrameEstimator::compose(double stamp, const Eigen::Vector4d& tag_state,
                                         const Eigen::Matrix4d& tag_covariance, const std::optional<Pose2D>& odom,
                                         double odom_stamp) const
{
  BaseEstimate out;
  out.covariance = tag_covariance;
  out.velocity = tag_state.tail<2>();
  out.has_odom = odom.has_value();
  if (!odom)
    odom_stamp = stamp;
  // The estimate at odometry's instant (no-op when equal), where the heading applies.
  const Eigen::Vector2d shift = out.velocity * (odom_stamp - stamp);
  Eigen::Vector2d base = tag_state.head<2>() + shift;
  out.yaw_rate = has_last_odom_ ? yaw_rate_ : 0.0;
  if (fit_trusted_ && odom)
  {
    out.heading_known = true;
    out.yaw = wrapAngle(fit_yaw_ + odom->yaw);
    out.yaw_variance = fit_variance_;
  }
  else if (fit_trusted_ && has_last_odom_ && stamp - last_odom_stamp_ <= kHeadingCoast)
  {
    // Odometry missed this estimate: coast on its last heading and turn rate for a
    // moment rather than drop the lever arm (a 0.3 m jump) for one message.
    const double dt = stamp - last_odom_stamp_;
    out.heading_known = true;
    out.yaw = wrapAngle(fit_yaw_ + last_odom_yaw_ + yaw_rate_ * dt);
    out.yaw_variance = fit_variance_ + std::pow(kCoastYawRateStddev * dt, 2);
  }
  if (out.heading_known)
  {
    const Eigen::Vector2d arm = rotate(out.yaw, params_.tag_offset);  // tag - base, world frame
    base -= arm;
    // v_tag = v_base + omega x arm
    out.velocity -= out.yaw_rate * Eigen::Vector2d(-arm.y(), arm.x());
    // The heading's uncertainty moves the base around the tag: d(base)/d(yaw) = -(z x arm).
    const Eigen::Vector2d d_base(arm.y(), -arm.x());
    out.covariance.topLeftCorner<2, 2>() += d_base * d_base.transpose() * out.yaw_variance;
    out.lever_arm_applied = params_.tag_offset.squaredNorm() > 0.0;
  }
  if (odom)
  {
    // world -> odom: the fitted rotation (0 until there is a fit), and the translation
    // that maps odom's base position onto the estimate.
    out.world_to_odom.yaw = has_fit_ ? fit_yaw_ : 0.0;
    const Eigen::Vector2d t = base - rotate(out.world_to_odom.yaw, Eigen::Vector2d(odom->x, odom->y));
    out.world_to_odom.x = t.x();
    out.world_to_odom.y = t.y();
  }
  out.position = base - shift;  // back to the ranges' stamp
  return out;
}

void BaseFrameEstimator::recordOdometry(const Pose2D& odom_base, double odom_stamp, const Eigen::Vector4d& tag_state,
                                        const Eigen::Matrix4d& tag_covariance, double stamp)
{
  if (has_last_odom_ && odom_stamp > last_odom_stamp_)
    yaw_rate_ = wrapAngle(odom_base.yaw - last_odom_yaw_) / (odom_stamp - last_odom_stamp_);
  else if (has_last_odom_ && odom_stamp < last_odom_stamp_)
    reset();  // odometry went back in time: a restarted robot or a looping bag
  if (!has_last_odom_ || odom_stamp != last_odom_stamp_)
  {
    last_odom_yaw_ = odom_base.yaw;
    last_odom_stamp_ = odom_stamp;
    has_last_odom_ = true;
  }
  const Eigen::Vector2d tag = tag_state.head<2>() + tag_state.tail<2>() * (odom_stamp - stamp);
  const Eigen::Vector2d tag_in_odom = Eigen::Vector2d(odom_base.x, odom_base.y) + rotate(odom_base.yaw, params_.tag_offset);
  addSample(tag, tag_in_odom, tag_covariance(0, 0) + tag_covariance(1, 1));
}

void BaseFrameEstimator::addSample(const Eigen::Vector2d& world, const Eigen::Vector2d& odom, double position_variance)
{
  if (!(position_variance > 0.0) || !std::isfinite(position_variance) || !world.allFinite() || !odom.allFinite())
    return;
  const double step = samples_.empty() ? 0.0 : (odom - samples_.back().odom).norm();
  if (!samples_.empty() && step < kSampleSpacing)
    return;
  const double path = samples_.empty() ? 0.0 : samples_.back().path + step;
  if (samples_.empty())
    sums_ = PathSums{world, odom};  // the origin of the sums: the window's first sample
  samples_.push_back({path, world, odom, 2.0 / position_variance});
  sums_.add(samples_.back(), 1.0);
  while (path - samples_.front().path > params_.alignment_path_length)
  {
    sums_.add(samples_.front(), -1.0);
    samples_.pop_front();
  }
  if (sums_.changes > kSumsRebuildPeriod)
    sums_.rebuild(samples_);
  fit();
}

void BaseFrameEstimator::PathSums::add(const Sample& s, double sign)
{
  const Eigen::Vector2d w = s.world - world_origin, o = s.odom - odom_origin;
  const double k = sign * s.weight;
  weight += k;
  world += k * w;
  odom += k * o;
  world_sq += k * w.squaredNorm();
  odom_sq += k * o.squaredNorm();
  odom_world += k * o * w.transpose();
  ++changes;
}

void BaseFrameEstimator::PathSums::rebuild(const std::deque<Sample>& samples)
{
  *this = PathSums{samples.front().world, samples.front().odom};
  for (const Sample& s : samples)
    add(s, 1.0);
  changes = 0;
}

void BaseFrameEstimator::fit()
{
  // The rotation (about the centroids) that best maps the odom-frame path onto the world
  // path (2D Procrustes, without scaling).
  if (samples_.size() < 3)
  {
    fit_trusted_ = fit_spread_ = false;
    return;
  }
  // Weighted 2D Procrustes (Umeyama's rotation without scaling) from the running sums,
  // each sample k weighted by its inverse variance: about the weighted centroids, the
  // rotation maximising sum k w_c^T R o_c has tan(yaw) = b / a below, and what it leaves
  // unexplained is sum k (|w_c|^2 + |o_c|^2) - 2 hypot(a, b), a chi-square.
  const double n = static_cast<double>(samples_.size());
  const double total = sums_.weight;
  const Eigen::Vector2d world_mean = sums_.world / total, odom_mean = sums_.odom / total;
  const Eigen::Matrix2d cross = sums_.odom_world - total * odom_mean * world_mean.transpose();  // sum k o_c w_c^T
  const double a = cross(0, 0) + cross(1, 1), b = cross(0, 1) - cross(1, 0);
  const double yaw = std::atan2(b, a);
  const double information = sums_.odom_sq - total * odom_mean.squaredNorm();  // sum k |o_c|^2, 1/rad^2
  if (!(information > 0.0) || !(total > 0.0) || !std::isfinite(yaw))
  {
    fit_trusted_ = fit_spread_ = false;
    return;
  }
  const double world2 = sums_.world_sq - total * world_mean.squaredNorm();
  const double chi2 = std::max(world2 + information - 2.0 * std::hypot(a, b), 0.0);
  // The heading's variance is the inverse of its information (the samples' variances say
  // how well each is known), inflated for the samples' correlation and by the fit's own
  // chi-square per degree of freedom when the residuals are larger than the variances
  // say (odometry drift, a filter that is off), never deflated below it.
  fit_yaw_ = yaw;
  fit_variance_ = kCorrelatedSamples * std::max(chi2 / (2.0 * (n - 1.0)), 1.0) / information;
  has_fit_ = true;
  const double slack = fit_trusted_ ? kTrustHysteresis : 1.0;
  const double spread = std::sqrt(information / total);
  fit_spread_ = spread >= params_.alignment_min_spread;
  fit_trusted_ = spread * slack >= params_.alignment_min_spread &&
                 std::sqrt(fit_variance_) <= params_.alignment_max_stddev * slack;
}

std::optional<std::pair<double, double>> BaseFrameEstimator::odomHeading() const
{
  if (!has_fit_ || !fit_spread_)
    return std::nullopt;
  return std::make_pair(fit_yaw_, fit_variance_);
}
}  // namespace uwb_novelty_ekf
