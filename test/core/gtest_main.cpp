// main() of the core gtests (portable: catkin's gtest_main target differs between
// Debian's catkin and Noetic's).
#include <gtest/gtest.h>

int main(int argc, char** argv)
{
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
