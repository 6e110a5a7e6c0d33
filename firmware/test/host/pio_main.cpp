// Entry point of the host suite under `pio test -e native`. PlatformIO's googletest runner links
// GoogleTest without gtest_main, so the suite has to bring its own main(); the CMake build links
// gtest_main instead (and does not compile this file: it globs test_*.cpp only).
#ifdef PIO_UNIT_TESTING
#include <gtest/gtest.h>

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
#endif
