#include "stability_gate.h"

#include <gtest/gtest.h>

using namespace bm;

TEST(StabilityGate, NeedsKConsecutiveReadings) {
  StabilityGate g;
  g.configure(10, 3, 0);
  EXPECT_FALSE(g.update(1000, 1005, 0));
  EXPECT_FALSE(g.update(1000, 1000, 1000));
  EXPECT_TRUE(g.update(1000, 1010, 2000)) << "tolerance (and spread 10) inclusive";
  EXPECT_TRUE(g.update(1000, 1003, 3000));
}

TEST(StabilityGate, ReadingsMustAlsoBeSteady) {
  // A speed drifting through the band (each reading within 10 mm/s of the target) is not "at the
  // set speed": the spread of the streak must stay within the tolerance too. A reading that
  // widens it starts a new streak with itself.
  StabilityGate g;
  g.configure(10, 3, 0);
  EXPECT_FALSE(g.update(1000, 991, 0));
  EXPECT_FALSE(g.update(1000, 997, 1));
  EXPECT_FALSE(g.update(1000, 1004, 2)) << "spread 13 > 10";
  EXPECT_FALSE(g.update(1000, 1009, 3));
  EXPECT_TRUE(g.update(1000, 1006, 4)) << "1004, 1009, 1006: spread 5";
  EXPECT_FALSE(g.update(1000, 995, 5)) << "spread 14 restarts at 995";
  EXPECT_EQ(g.inTolerance(), 1u);
}

TEST(StabilityGate, ExcursionStartsOver) {
  StabilityGate g;
  g.configure(10, 3, 0);
  g.update(1000, 1000, 0);
  g.update(1000, 1000, 1);
  EXPECT_FALSE(g.update(1000, 1011, 2));
  EXPECT_FALSE(g.update(1000, 1000, 3));
  EXPECT_FALSE(g.update(1000, 1000, 4));
  EXPECT_TRUE(g.update(1000, 1000, 5));
  EXPECT_FALSE(g.update(1000, 989, 6));
  EXPECT_FALSE(g.stable());
}

TEST(StabilityGate, TargetChangeStartsOver) {
  StabilityGate g;
  g.configure(10, 2, 0);
  g.update(1000, 1000, 0);
  EXPECT_TRUE(g.update(1000, 1000, 1));
  EXPECT_FALSE(g.update(1005, 1000, 2)) << "new target, even one inside the old tolerance";
  EXPECT_TRUE(g.update(1005, 1000, 3));
}

TEST(StabilityGate, ZeroTargetIsNeverStable) {
  StabilityGate g;
  g.configure(10, 1, 0);
  EXPECT_FALSE(g.update(0, 0, 0));
  EXPECT_FALSE(g.update(0, 0, 1));
}

TEST(StabilityGate, HoldTimeAlsoRequired) {
  StabilityGate g;
  g.configure(10, 2, 100);  // 100 ms
  g.update(1000, 1000, 0);
  EXPECT_FALSE(g.update(1000, 1000, 50000)) << "count reached, hold time not";
  EXPECT_FALSE(g.poll(99999));
  EXPECT_TRUE(g.poll(100000)) << "the hold time can expire between readings";
}

TEST(StabilityGate, HoldTimeAcrossMicrosWrap) {
  StabilityGate g;
  g.configure(10, 1, 100);
  uint32_t t0 = 0xFFFFFFFFu - 30000u;
  g.update(1000, 1000, t0);
  EXPECT_FALSE(g.poll(t0 + 99000u));
  EXPECT_TRUE(g.poll(t0 + 100000u));
}

TEST(StabilityGate, ReconfigureResets) {
  StabilityGate g;
  g.configure(10, 1, 0);
  EXPECT_TRUE(g.update(1000, 1000, 0));
  g.configure(5, 1, 0);
  EXPECT_FALSE(g.stable());
}
