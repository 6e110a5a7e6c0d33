#include "tachometer.h"

#include <gtest/gtest.h>
#include <math.h>

using namespace bm;

namespace {

// Slot period (us) for a marker speed (m/s) on the configured rig.
double periodUs(double mps) {
  const double arc_m = 2.0 * M_PI * (MARKER_RADIUS_MM / 1000.0) / (SLOTS_PER_REV * GEAR_RATIO);
  return arc_m / mps * 1e6;
}

// Feeds n edges at a constant speed starting at t0; returns the time of the last edge.
uint32_t spin(Tachometer& t, double mps, int n, uint32_t t0) {
  double p = periodUs(mps);
  uint32_t last = t0;
  for (int i = 0; i < n; ++i) {
    last = t0 + (uint32_t)llround(i * p);
    t.onEdge(last);
  }
  return last;
}

}  // namespace

TEST(Tachometer, SlotArcIsTwoPiROverSlots) {
  EXPECT_NEAR(kSlotArcNm, 2.0 * M_PI * 0.5 / 20 * 1e9, 1.0);
}

TEST(Tachometer, NoSpeedBeforeTwoEdges) {
  Tachometer t;
  EXPECT_EQ(t.speedMmps(), 0);
  t.onEdge(1000);
  EXPECT_EQ(t.speedMmps(), 0);
  EXPECT_TRUE(t.hasReference());
}

TEST(Tachometer, ExactWithinOneMillimetrePerSecond) {
  for (double v : {0.1, 0.5, 1.0, 1.234, 2.0, 3.0, 4.999}) {
    Tachometer t;
    spin(t, v, 25, 5000);
    EXPECT_NEAR(t.speedMmps(), v * 1000.0, 1.0) << v;
    EXPECT_EQ(t.samples(), TACH_MAX_WINDOW);
  }
}

TEST(Tachometer, AveragingCancelsSlotSpacingErrors) {
  // Slots alternate 10 % long and short: single periods are off by 10 %, one revolution is exact.
  Tachometer t;
  double p = periodUs(2.0);
  double time = 1000;
  t.onEdge((uint32_t)time);
  for (int i = 0; i < 40; ++i) {
    time += p * ((i % 2) ? 1.1 : 0.9);
    t.onEdge((uint32_t)llround(time));
  }
  EXPECT_NEAR(t.speedMmps(), 2000, 1);

  Tachometer single;
  single.configure(1, 3000, 40);
  time = 1000;
  single.onEdge((uint32_t)time);
  time += p * 1.1;
  single.onEdge((uint32_t)llround(time));
  EXPECT_NEAR(single.speedMmps(), 2000 / 1.1, 1);
}

TEST(Tachometer, SurvivesMicrosWrap) {
  Tachometer t;
  uint32_t start = 0xFFFFFFFFu - (uint32_t)(periodUs(1.5) * 5);  // wraps after 5 edges
  spin(t, 1.5, 30, start);
  EXPECT_NEAR(t.speedMmps(), 1500, 1);
  EXPECT_EQ(t.rejectedEdges(), 0u);
}

TEST(Tachometer, RejectsBounceAndShortGlitches) {
  Tachometer t;
  double p = periodUs(1.0);
  uint32_t last = spin(t, 1.0, 21, 1000);
  EXPECT_FALSE(t.onEdge(last + 200)) << "closer than the absolute minimum interval";
  EXPECT_FALSE(t.onEdge(last + (uint32_t)(p * 0.3))) << "within 40 % of the last period";
  EXPECT_TRUE(t.onEdge(last + (uint32_t)llround(p)));
  EXPECT_EQ(t.rejectedEdges(), 2u);
  EXPECT_NEAR(t.speedMmps(), 1000, 1) << "glitches must not disturb the measurement";
}

TEST(Tachometer, TimeoutDropsToZeroAndRestarts) {
  Tachometer t;
  t.configure(20, 500, 40);
  uint32_t last = spin(t, 2.0, 21, 1000);
  EXPECT_FALSE(t.poll(last + 400000));
  EXPECT_GT(t.speedMmps(), 0);
  EXPECT_TRUE(t.poll(last + 500001));
  EXPECT_EQ(t.speedMmps(), 0);
  EXPECT_FALSE(t.hasReference());
  // The next edge only re-establishes the reference; no bogus speed from the long gap.
  t.onEdge(last + 900000);
  EXPECT_EQ(t.speedMmps(), 0);
  t.onEdge(last + 900000 + (uint32_t)periodUs(0.5));
  EXPECT_NEAR(t.speedMmps(), 500, 1);
}

TEST(Tachometer, TimeoutAcrossWrap) {
  Tachometer t;
  t.configure(20, 500, 40);
  uint32_t last = spin(t, 2.0, 21, 0xFFFFFFFFu - 600000u);
  EXPECT_FALSE(t.poll(last + 499000u));  // wraps through zero
  EXPECT_TRUE(t.poll(last + 501000u));
  EXPECT_EQ(t.speedMmps(), 0);
}

TEST(Tachometer, DecaysWhenEdgesStop) {
  Tachometer t;
  uint32_t last = spin(t, 1.0, 21, 1000);
  double p = periodUs(1.0);
  t.poll(last + (uint32_t)(p * 0.5));
  EXPECT_NEAR(t.speedMmps(), 1000, 1) << "not yet overdue";
  t.poll(last + (uint32_t)(p * 4));
  EXPECT_NEAR(t.speedMmps(), 250, 1) << "bounded by one slot per elapsed time";
}

TEST(Tachometer, StaleEdgeAfterNowIsNotTimeTravel) {
  Tachometer t;
  uint32_t last = spin(t, 1.0, 21, 1000);
  EXPECT_FALSE(t.poll(last - 10));
  EXPECT_NEAR(t.speedMmps(), 1000, 1);
}

TEST(Tachometer, WindowChangeResets) {
  Tachometer t;
  spin(t, 1.0, 21, 1000);
  t.configure(5, 3000, 40);
  EXPECT_EQ(t.samples(), 0);
  spin(t, 2.0, 6, 5000000);
  EXPECT_EQ(t.samples(), 5);
  EXPECT_NEAR(t.speedMmps(), 2000, 1);
}

TEST(Tachometer, FastSpeedFollowsTheLatestPeriod) {
  Tachometer t;
  uint32_t last = spin(t, 1.0, 21, 1000);
  uint32_t p2 = (uint32_t)llround(periodUs(2.0));
  t.onEdge(last + p2);
  EXPECT_NEAR(t.fastSpeedMmps(), 2000, 1);
  EXPECT_NEAR(t.speedMmps(), 1026, 1) << "20 slots in 19.5 periods: the average moves a little";
  t.poll(last + p2 + 4 * p2);
  EXPECT_NEAR(t.fastSpeedMmps(), 500, 1) << "decays like the averaged speed";
}

// The beam-edge shot in the INT1 ISR skips edges before plausibleEdgeUs(). That bound must never
// admit an edge the tachometer rejects as a glitch (the ISR would time a shot from it), and it
// is 3/4 of a period where the glitch rule is looser.
TEST(Tachometer, PlausibleEdgeIsNeverBeforeTheGlitchBoundary) {
  for (uint32_t start : {5000u, 0xFFFFFFFFu - 400000u}) {
    for (int glitch : {0, 40, 75, 90}) {
      Tachometer a;
      a.configure(TACH_MAX_WINDOW, 3000, (uint8_t)glitch);
      EXPECT_EQ(a.plausibleEdgeUs(start), start) << "no reference: any edge counts";
      uint32_t last = spin(a, 1.0, 5, start);
      uint32_t bound = a.plausibleEdgeUs(last);
      Tachometer at = a;
      EXPECT_TRUE(at.onEdge(bound)) << glitch;
      const double period = periodUs(1.0);
      if (glitch < EDGE_SHOT_MIN_PERIOD_PCT) {
        EXPECT_NEAR(bound - last, EDGE_SHOT_MIN_PERIOD_PCT / 100.0 * period, 200) << glitch;
        Tachometer early = a;
        EXPECT_TRUE(early.onEdge(bound - 5000)) << "the tachometer would take this one";
      } else {
        Tachometer before = a;
        EXPECT_FALSE(before.onEdge(bound - 1)) << "bound = the glitch rule itself";
      }
    }
  }
  Tachometer fast;
  fast.configure(TACH_MAX_WINDOW, 3000, 0);
  spin(fast, 140.0, 4, 1000);  // 1.12 ms slots: 3/4 of one is below the absolute minimum
  EXPECT_EQ(fast.plausibleEdgeUs(0) - fast.lastEdgeUs(), TACH_MIN_INTERVAL_US);
}

// Issue 10, the reversal overspeed: after a stop the last period is long, and the period glitch
// rule threw away the real edges of the rod speeding up again (40 % of 1.5 s > 0.3 s). Once beam
// break widths are known the width rule rejects glitches and every real edge counts.
TEST(Tachometer, EdgesOfARodSpeedingUpAfterAStopAreAccepted) {
  Tachometer t;
  t.configure(20, 3000, 40);
  uint32_t now = 1000000;
  ASSERT_TRUE(t.onEdge(now));
  for (uint32_t period : {157000u, 157000u, 600000u, 1500000u}) {  // slowing to a stop
    now += period;
    ASSERT_TRUE(t.onEdge(now)) << period;
    t.notePulse(period * 3 / 10);
  }
  ASSERT_GT(t.pulseSharePermille(), 0);
  for (uint32_t period : {500000u, 300000u, 200000u, 160000u}) {  // and speeding up again
    now += period;
    EXPECT_TRUE(t.onEdge(now)) << period;
  }
  EXPECT_EQ(t.rejectedEdges(), 0u);
  EXPECT_NEAR(t.fastSpeedMmps(), 982, 2);
  // Without widths the period rule still stands in: the same fast edge after a long period is
  // taken for a glitch.
  Tachometer u;
  u.configure(20, 3000, 40);
  ASSERT_TRUE(u.onEdge(0));
  ASSERT_TRUE(u.onEdge(1500000));
  EXPECT_FALSE(u.onEdge(1500000 + 300000));
}
