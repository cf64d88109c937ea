# One ranging epoch: one or several anchors.
std_msgs/Header header          # stamp = measurement time; frame_id = tag frame
AnchorRange[] ranges
