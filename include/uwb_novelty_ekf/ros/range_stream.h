// The nodelet's input side, between the driver's callbacks and the pipeline: each range
// message's stamp checked against ROS time (zero, or ahead by more than max_stamp_ahead:
// refused and counted), the messages put back in stamp order (ReorderBuffer over
// reorder_window, as replay_bag does), and with motion_model odometry each held until the
// odometry past its stamp has arrived or odom_max_age has passed. What comes out, in stamp
// order, goes to the pipeline through the `process` callback.
#pragma once

#include "uwb_novelty_ekf/configuration/config_file.h"
#include "uwb_novelty_ekf/pipeline/pipeline_types.h"
#include "uwb_novelty_ekf/pipeline/reorder_buffer.h"
#include "uwb_novelty_ekf/ros/diagnostics.h"
#include "uwb_novelty_ekf/ros/robot_frames.h"

#include <ros/time.h>
#include <std_msgs/Header.h>

#include <deque>
#include <functional>
#include <vector>

namespace uwb_novelty_ekf
{
class RangeStream
{
public:
  using Process = std::function<void(const std_msgs::Header&, const std::vector<RangeInput>&)>;

  /// Keeps references to `config`, `frames` and `status`: they outlive it (members of the
  /// same NoveltyEkfRos). Not thread-safe: the ROS layer calls it under its lock.
  RangeStream(const Config& config, RobotFrames& frames, StreamStatus& status, Process process);

  /// One message of the driver.
  void accept(const std_msgs::Header& header, const std::vector<RangeInput>& ranges);
  /// New odometry arrived: the messages that waited for it.
  void odometryArrived() { processWaiting(); }
  /// The timer: the messages held while the input fell silent (ReorderBuffer::silence of
  /// ROS time without a message), and those whose odometry is late.
  void release();
  double window() const { return reorder_.window(); }

private:
  struct Message
  {
    std_msgs::Header header;
    std::vector<RangeInput> ranges;
    ros::WallTime arrived;
  };
  void releaseInOrder(bool timer);
  void whenOdometryIsThere(Message message);
  void processWaiting();

  const Config& config_;
  RobotFrames& frames_;
  StreamStatus& status_;
  Process process_;
  ReorderBuffer<Message> reorder_;
  std::deque<Message> waiting_;  // motion_model odometry: released, waiting for the odometry at their stamp
};
}  // namespace uwb_novelty_ekf
