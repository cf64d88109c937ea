// The standalone node: the same NoveltyEkfRos as the nodelet, in its own process.
#include "uwb_novelty_ekf/ros/novelty_ekf_ros.h"

int main(int argc, char** argv)
{
  ros::init(argc, argv, "novelty_ekf");
  try
  {
    uwb_novelty_ekf::NoveltyEkfRos node(ros::NodeHandle(), ros::NodeHandle("~"));
    ros::spin();
  }
  catch (const std::exception&)
  {
    return 1;  // the reason was logged as FATAL
  }
  return 0;
}
