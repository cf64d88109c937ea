// The nodelet: everything is in NoveltyEkfRos; onInit() only builds it.
#include "uwb_novelty_ekf/ros/novelty_ekf_ros.h"

#include <nodelet/nodelet.h>
#include <pluginlib/class_list_macros.hpp>

namespace uwb_novelty_ekf
{
class NoveltyEkfNodelet : public nodelet::Nodelet
{
  void onInit() override
  {
    ros_ = std::make_unique<NoveltyEkfRos>(getNodeHandle(), getPrivateNodeHandle());
  }
  std::unique_ptr<NoveltyEkfRos> ros_;
};
}  // namespace uwb_novelty_ekf

PLUGINLIB_EXPORT_CLASS(uwb_novelty_ekf::NoveltyEkfNodelet, nodelet::Nodelet)
