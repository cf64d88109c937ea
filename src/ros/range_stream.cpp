#include "uwb_novelty_ekf/ros/range_stream.h"

#include <ros/console.h>


namespace uwb_novelty_ekf
{
RangeStream::RangeStream(const Config& config, RobotFrames& frames, StreamStatus& status, Process process)
  : config_(config)
  , frames_(frames)
  , status_(status)
  , process_(std::move(process))
  , reorder_(config.node.reorder_window, config.params.time_jump_reset)
{
}

void RangeStream::accept(const std_msgs::Header& header, const std::vector<RangeInput>& ranges)
{
  const ros::Time now = ros::Time::now();  // zero while a simulated clock has not started
  const bool zero = header.stamp.isZero();
  if (zero || (!now.isZero() && (header.stamp - now).toSec() > config_.node.max_stamp_ahead))
  {
    ++(zero ? status_.zero_stamps : status_.ahead_stamps);
    ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: range message stamped %.3f %s: refused (%llu zero, %llu ahead so far)",
                      header.stamp.toSec(), zero ? "(zero: does the driver set header.stamp?)"
                                                 : "ahead of ROS time by more than max_stamp_ahead",
                      static_cast<unsigned long long>(status_.zero_stamps),
                      static_cast<unsigned long long>(status_.ahead_stamps));
    return;
  }
  const double stamp = header.stamp.toSec();
  // The arrival clock is ROS time, as a bag's record time is (the bag's clock under
  // rosbag play --clock): the buffer's silence and jump rules then decide as in replay_bag.
  const ReorderVerdict verdict =
      reorder_.push(stamp, now.toSec(), Message{header, ranges, ros::WallTime::now()},
                    [this](double, Message& m) { whenOdometryIsThere(std::move(m)); });
  if (const std::size_t strays = reorder_.takeStrays())
  {
    // Not given to the pipeline: older than its last message by more than time_jump_reset,
    // it would take them for a new stream.
    status_.late_messages += strays;
    ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: %zu range message(s) stamped more than time_jump_reset (%.1f s) before "
                      "the stream, which went on after them: dropped as stale (%llu so far)", strays,
                      config_.params.time_jump_reset, static_cast<unsigned long long>(status_.late_messages));
  }
  if (verdict == ReorderVerdict::kTooLate)
  {
    ++status_.late_messages;
    ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: range message stamped %.3f arrived after newer ones beyond the reorder "
                      "window (%.3f s): dropped as stale (%llu so far)", stamp, reorder_.window(),
                      static_cast<unsigned long long>(status_.late_messages));
    process_(header, ranges);  // the pipeline counts it stale and touches nothing
    return;
  }
  releaseInOrder(false);
}

void RangeStream::release()
{
  releaseInOrder(true);
  if (config_.params.motion_model == MotionModel::kOdometry)
    processWaiting();
}

void RangeStream::releaseInOrder(bool timer)
{
  // By stamp, as replay_bag: a message waits for one stamped a window after it, or for the
  // input's silence (ReorderBuffer::silence, on ROS time), which the timer checks.
  const auto release = [this](double, Message& m) { whenOdometryIsThere(std::move(m)); };
  if (timer)
    reorder_.releaseIfSilent(ros::Time::now().toSec(), release);
  while (auto m = reorder_.popReady())
    release(m->first, m->second);
}

void RangeStream::whenOdometryIsThere(Message message)
{
  if (config_.params.motion_model != MotionModel::kOdometry)
  {
    process_(message.header, message.ranges);
    return;
  }
  waiting_.push_back(std::move(message));
  processWaiting();
}

void RangeStream::processWaiting()
{
  // In stamp order: a message waits for the odometry past its stamp (interpolated there),
  // or until odom_max_age has passed (the latest odometry, or none: counted, and the
  // filter predicts with constant velocity).
  const ros::WallTime now = ros::WallTime::now();
  while (!waiting_.empty())
  {
    const Message& w = waiting_.front();
    if (frames_.lastOdometryStamp() < w.header.stamp.toSec() && (now - w.arrived).toSec() <= config_.node.odom_max_age)
      return;
    const Message m = std::move(waiting_.front());
    waiting_.pop_front();
    process_(m.header, m.ranges);
  }
  frames_.dropOldOdometry();
  status_.odometry_track = frames_.odometryPoses();
}
}  // namespace uwb_novelty_ekf
