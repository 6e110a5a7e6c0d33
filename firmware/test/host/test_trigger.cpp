#include "trigger.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "fake_hal.h"

using namespace bm;

namespace {

struct Recorder : TriggerListener {
  std::vector<TriggerState> states;
  std::vector<TriggerFault> faults;
  std::vector<ShotRecord> shots;
  void onTriggerState(TriggerState s) override { states.push_back(s); }
  void onTriggerFault(TriggerFault f) override { faults.push_back(f); }
  void onShot(const ShotRecord& s) override { shots.push_back(s); }
};

TriggerTiming timing() {
  TriggerTiming t;
  t.delay_us = 12500;
  t.focus_lead_us = 500000;
  t.pulse_us = 100000;
  t.release_us = 200000;
  t.stable_timeout_us = 30000000;
  t.edge_timeout_us = 5000000;
  return t;
}

struct TriggerTest : ::testing::Test {
  FakeHal hal;
  Recorder rec;
  Trigger trig{hal};
  void SetUp() override {
    trig.setListener(&rec);
    trig.setTiming(timing());
  }
  // Runs a full automatic shot from IDLE starting at t0 with the edge at t_edge.
  void arriveAtWaitEdge(uint32_t t0) {
    ASSERT_TRUE(trig.arm(1, t0));
    trig.update(t0, true, false);
    ASSERT_EQ(trig.state(), TRIG_FOCUS);
    trig.update(t0 + 500000, true, true);
    ASSERT_EQ(trig.state(), TRIG_WAIT_EDGE);
  }
};

}  // namespace

TEST_F(TriggerTest, FullAutomaticSequence) {
  const uint32_t t0 = 1000000;
  ASSERT_TRUE(trig.arm(1, t0));
  EXPECT_EQ(trig.state(), TRIG_ARMED);
  trig.update(t0 + 1000, false, false);
  EXPECT_EQ(trig.state(), TRIG_ARMED) << "waits for the ramp to reach the target";
  EXPECT_FALSE(hal.focus);
  trig.update(t0 + 2000, true, false);
  EXPECT_EQ(trig.state(), TRIG_FOCUS);
  EXPECT_TRUE(hal.focus);
  trig.update(t0 + 2000 + 499999, true, true);
  EXPECT_EQ(trig.state(), TRIG_FOCUS) << "focus lead not over";
  trig.update(t0 + 2000 + 500000, true, false);
  EXPECT_EQ(trig.state(), TRIG_WAIT_STABLE);
  trig.update(t0 + 600000, true, true);
  EXPECT_EQ(trig.state(), TRIG_WAIT_EDGE);

  const uint32_t edge = t0 + 700000;
  trig.onEdge(edge);
  EXPECT_EQ(trig.state(), TRIG_DELAY);
  ASSERT_EQ(hal.shots.size(), 1u);
  EXPECT_EQ(hal.shots[0].at_us, edge + 12500) << "scheduled at edge + delay";
  EXPECT_EQ(hal.shots[0].width_us, 100000u);

  trig.onShutterFired(edge + 12540);
  EXPECT_EQ(trig.state(), TRIG_SHUTTER);
  ASSERT_EQ(rec.shots.size(), 1u);
  EXPECT_EQ(rec.shots[0].seq, 1u);
  EXPECT_EQ(rec.shots[0].edge_us, edge);
  EXPECT_EQ(rec.shots[0].start_us, edge + 12540);
  EXPECT_EQ(rec.shots[0].delay_us, 12500u);
  EXPECT_FALSE(rec.shots[0].manual);

  trig.update(edge + 12540 + 99999, true, true);
  EXPECT_EQ(trig.state(), TRIG_SHUTTER);
  trig.update(edge + 12540 + 100000, true, true);
  EXPECT_EQ(trig.state(), TRIG_RELEASE);
  EXPECT_TRUE(hal.focus);
  trig.update(edge + 12540 + 100000 + 199999, true, true);
  EXPECT_TRUE(hal.focus) << "focus held for the release time";
  trig.update(edge + 12540 + 100000 + 200000, true, true);
  EXPECT_EQ(trig.state(), TRIG_IDLE);
  EXPECT_FALSE(hal.focus);
  EXPECT_EQ(trig.shotCount(), 1u);

  std::vector<TriggerState> want = {TRIG_ARMED,   TRIG_FOCUS,   TRIG_WAIT_STABLE, TRIG_WAIT_EDGE,
                                    TRIG_DELAY,   TRIG_SHUTTER, TRIG_RELEASE,     TRIG_IDLE};
  EXPECT_EQ(rec.states, want);
  EXPECT_TRUE(rec.faults.empty());
}

TEST_F(TriggerTest, DelayAcrossMicrosWrap) {
  const uint32_t t0 = 0xFFFFFFFFu - 600000u;
  arriveAtWaitEdge(t0);
  uint32_t edge = 0xFFFFFFFFu - 5000u;
  trig.onEdge(edge);
  ASSERT_EQ(hal.shots.size(), 1u);
  EXPECT_EQ(hal.shots[0].at_us, (uint32_t)(edge + 12500u)) << "wraps to a small value";
  trig.onShutterFired(edge + 12500u);
  trig.update(edge + 12500u + 100000u, true, true);
  EXPECT_EQ(trig.state(), TRIG_RELEASE);
  trig.update(edge + 12500u + 300000u, true, true);
  EXPECT_EQ(trig.state(), TRIG_IDLE);
}

TEST_F(TriggerTest, EdgeBeforeWaitEdgeIsIgnored) {
  const uint32_t t0 = 1000000;
  arriveAtWaitEdge(t0);
  trig.onEdge(t0 + 400000) ;  // captured before WAIT_EDGE began, processed late
  EXPECT_EQ(trig.state(), TRIG_WAIT_EDGE);
  EXPECT_TRUE(hal.shots.empty());
}

TEST_F(TriggerTest, LosingStabilityReturnsToWaitStable) {
  arriveAtWaitEdge(1000000);
  trig.update(1600000, true, false);
  EXPECT_EQ(trig.state(), TRIG_WAIT_STABLE);
  trig.onEdge(1700000);
  EXPECT_TRUE(hal.shots.empty()) << "edges do not count while unstable";
}

TEST_F(TriggerTest, StableTimeoutAborts) {
  ASSERT_TRUE(trig.arm(1, 0));
  trig.update(1000, true, false);
  trig.update(600000, true, false);
  ASSERT_EQ(trig.state(), TRIG_WAIT_STABLE);
  trig.update(30000000, true, false);
  EXPECT_EQ(trig.state(), TRIG_WAIT_STABLE);
  trig.update(30000001, true, false);
  EXPECT_EQ(trig.state(), TRIG_IDLE);
  ASSERT_EQ(rec.faults.size(), 1u);
  EXPECT_EQ(rec.faults[0], TRIG_FAULT_STABLE_TIMEOUT);
  EXPECT_FALSE(hal.focus);
}

TEST_F(TriggerTest, StableTimeoutAlsoCoversTheRamp) {
  ASSERT_TRUE(trig.arm(1, 0));
  trig.update(30000001, false, false);
  EXPECT_EQ(trig.state(), TRIG_IDLE);
  ASSERT_EQ(rec.faults.size(), 1u);
  EXPECT_EQ(rec.faults[0], TRIG_FAULT_STABLE_TIMEOUT);
}

TEST_F(TriggerTest, EdgeTimeoutAborts) {
  arriveAtWaitEdge(1000000);
  trig.update(1500000 + 5000000, true, true);
  EXPECT_EQ(trig.state(), TRIG_WAIT_EDGE);
  trig.update(1500000 + 5000001, true, true);
  EXPECT_EQ(trig.state(), TRIG_IDLE);
  ASSERT_EQ(rec.faults.size(), 1u);
  EXPECT_EQ(rec.faults[0], TRIG_FAULT_EDGE_TIMEOUT);
}

TEST_F(TriggerTest, ZeroTimeoutsWaitForEver) {
  TriggerTiming t = timing();
  t.stable_timeout_us = 0;
  t.edge_timeout_us = 0;
  trig.setTiming(t);
  arriveAtWaitEdge(0);
  trig.update(2000000000u, true, true);
  EXPECT_EQ(trig.state(), TRIG_WAIT_EDGE);
  EXPECT_TRUE(rec.faults.empty());
}

TEST_F(TriggerTest, MissingShutterConfirmationAborts) {
  arriveAtWaitEdge(1000000);
  trig.onEdge(1600000);
  ASSERT_EQ(trig.state(), TRIG_DELAY);
  const uint32_t planned = 1600000 + 12500;
  trig.update(planned + 100000 + 99999, true, true);
  EXPECT_EQ(trig.state(), TRIG_DELAY);
  trig.update(planned + 100000 + 100000, true, true);
  EXPECT_EQ(trig.state(), TRIG_IDLE);
  ASSERT_EQ(rec.faults.size(), 1u);
  EXPECT_EQ(rec.faults[0], TRIG_FAULT_NO_SHUTTER);
  EXPECT_FALSE(hal.shutter_pending) << "cancelled";
}

TEST_F(TriggerTest, LongDelayIsNotMistakenForMissingConfirmation) {
  TriggerTiming t = timing();
  t.delay_us = 60000000;  // 60 s, the maximum
  trig.setTiming(t);
  arriveAtWaitEdge(1000000);
  trig.onEdge(1600000);
  trig.update(1600000 + 59000000, true, true);
  EXPECT_EQ(trig.state(), TRIG_DELAY);
}

TEST_F(TriggerTest, AbortFromEveryStateReleasesLines) {
  for (int target = TRIG_ARMED; target <= TRIG_RELEASE; ++target) {
    FakeHal h;
    Trigger tr(h);
    tr.setTiming(timing());
    tr.arm(1, 0);
    uint32_t now = 0;
    if (target >= TRIG_FOCUS) tr.update(now, true, false);
    if (target >= TRIG_WAIT_STABLE) tr.update(now += 500000, true, false);
    if (target >= TRIG_WAIT_EDGE) tr.update(now += 1000, true, true);
    if (target >= TRIG_DELAY) tr.onEdge(now += 1000);
    if (target >= TRIG_SHUTTER) tr.onShutterFired(now += 12500);
    if (target >= TRIG_RELEASE) tr.update(now += 100000, true, true);
    ASSERT_EQ(tr.state(), (TriggerState)target);
    int cancels = h.cancels;
    tr.abort();
    EXPECT_EQ(tr.state(), TRIG_IDLE) << target;
    EXPECT_FALSE(h.focus) << target;
    EXPECT_GT(h.cancels, cancels) << target;
    EXPECT_FALSE(h.shutter_pending) << target;
  }
}

TEST_F(TriggerTest, ArmWhileBusyIsRefused) {
  ASSERT_TRUE(trig.arm(1, 0));
  EXPECT_FALSE(trig.arm(1, 10));
}

TEST_F(TriggerTest, MultipleShotsRearm) {
  ASSERT_TRUE(trig.arm(3, 0));
  uint32_t now = 0;
  for (int shot = 0; shot < 3; ++shot) {
    trig.update(now += 1000, true, false);
    ASSERT_EQ(trig.state(), TRIG_FOCUS);
    trig.update(now += 500000, true, true);
    ASSERT_EQ(trig.state(), TRIG_WAIT_EDGE);
    trig.onEdge(now += 1000);
    trig.onShutterFired(now += 12500);
    trig.update(now += 100000, true, true);
    trig.update(now += 200000, true, true);
    EXPECT_EQ(trig.shotsRemaining(), 2 - shot);
    // Re-armed and, the speed being ready, straight on to FOCUS in the same update.
    EXPECT_EQ(trig.state(), shot < 2 ? TRIG_FOCUS : TRIG_IDLE);
  }
  int arms = 0;
  for (TriggerState s : rec.states) arms += s == TRIG_ARMED;
  EXPECT_EQ(arms, 3);
  EXPECT_EQ(trig.shotCount(), 3u);
  ASSERT_EQ(rec.shots.size(), 3u);
  EXPECT_EQ(rec.shots[2].seq, 3u);
}

TEST_F(TriggerTest, ManualFireFromIdleSkipsSpeedAndBeam) {
  ASSERT_TRUE(trig.fire(1000));
  EXPECT_EQ(trig.state(), TRIG_FOCUS);
  EXPECT_TRUE(hal.focus);
  trig.update(1000 + 499999, false, false);
  EXPECT_TRUE(hal.shots.empty());
  trig.update(1000 + 500000, false, false);
  EXPECT_EQ(trig.state(), TRIG_DELAY);
  ASSERT_EQ(hal.shots.size(), 1u);
  EXPECT_EQ(hal.shots[0].at_us, 1000u + 500000u) << "immediately after the focus lead";
  trig.onShutterFired(501010);
  ASSERT_EQ(rec.shots.size(), 1u);
  EXPECT_TRUE(rec.shots[0].manual);
  trig.update(501010 + 100000, false, false);
  trig.update(501010 + 300000, false, false);
  EXPECT_EQ(trig.state(), TRIG_IDLE);
}

TEST_F(TriggerTest, ManualFireWhileWaitingForEdge) {
  ASSERT_TRUE(trig.arm(2, 0));
  trig.update(0, true, false);
  trig.update(500000, true, true);
  ASSERT_EQ(trig.state(), TRIG_WAIT_EDGE);
  ASSERT_TRUE(trig.fire(600000));
  EXPECT_EQ(trig.state(), TRIG_DELAY);
  ASSERT_EQ(hal.shots.size(), 1u);
  EXPECT_EQ(hal.shots[0].at_us, 600000u);
  EXPECT_EQ(trig.shotsRemaining(), 0) << "a manual shot drops the remaining automatic ones";
  EXPECT_FALSE(trig.fire(600001)) << "a shot is already scheduled";
}

TEST_F(TriggerTest, ManualFireDuringFocusKeepsTheLeadClock) {
  ASSERT_TRUE(trig.arm(1, 0));
  trig.update(100000, true, false);
  ASSERT_EQ(trig.state(), TRIG_FOCUS);
  ASSERT_TRUE(trig.fire(300000));
  trig.update(599999, false, false);
  EXPECT_EQ(trig.state(), TRIG_FOCUS);
  trig.update(600000, false, false);
  EXPECT_EQ(trig.state(), TRIG_DELAY);
}

TEST_F(TriggerTest, ZeroLeadAndReleaseChainInOneUpdate) {
  TriggerTiming t = timing();
  t.focus_lead_us = 0;
  t.release_us = 0;
  trig.setTiming(t);
  trig.arm(1, 0);
  trig.update(0, true, true);
  EXPECT_EQ(trig.state(), TRIG_WAIT_EDGE) << "ARMED -> FOCUS -> WAIT_STABLE -> WAIT_EDGE";
  trig.onEdge(10);
  trig.onShutterFired(12510);
  trig.update(112510, true, true);
  EXPECT_EQ(trig.state(), TRIG_IDLE);
}

TEST(TriggerNames, WireNames) {
  EXPECT_STREQ(triggerStateName(TRIG_WAIT_STABLE), "WAIT_STABLE");
  EXPECT_STREQ(triggerStateName(TRIG_RELEASE), "RELEASE");
  EXPECT_STREQ(triggerFaultName(TRIG_FAULT_EDGE_TIMEOUT), "EDGE_TIMEOUT");
}

// ---- beam-edge shot: the glue's INT1 ISR schedules the shutter, the trigger adopts it ----------

TEST_F(TriggerTest, EnteringWaitEdgeArmsTheInterruptWithDelayAndPulse) {
  arriveAtWaitEdge(1000000);
  EXPECT_TRUE(hal.edge_armed);
  EXPECT_EQ(hal.edge_delay, 12500u);
  EXPECT_EQ(hal.edge_width, 100000u);
  EXPECT_EQ(hal.edge_not_before, 1500000u) << "no edge from before WAIT_EDGE";
  EXPECT_TRUE(hal.shots.empty()) << "nothing scheduled before an edge";
}

TEST_F(TriggerTest, GlitchBoundIsPassedToTheInterrupt) {
  ASSERT_TRUE(trig.arm(1, 0));
  trig.update(0, true, false, 0);
  trig.update(500000, true, true, 520000);
  ASSERT_EQ(trig.state(), TRIG_WAIT_EDGE);
  EXPECT_EQ(hal.edge_not_before, 520000u) << "the tachometer's bound is later than the entry";
  EXPECT_FALSE(hal.isrEdge(519999)) << "a glitch does not take the shot";
  EXPECT_TRUE(hal.isrEdge(520000));
}

TEST_F(TriggerTest, GlitchBoundBeforeEntryUsesTheEntryTime) {
  ASSERT_TRUE(trig.arm(1, 0));
  trig.update(0, true, false, 0);
  trig.update(500000, true, true, 400000);
  EXPECT_EQ(hal.edge_not_before, 500000u);
}

TEST_F(TriggerTest, ShotTakenByTheInterruptIsAdoptedNotScheduledAgain) {
  arriveAtWaitEdge(1000000);
  const uint32_t edge = 1600000;
  ASSERT_TRUE(hal.isrEdge(edge));
  ASSERT_EQ(hal.shots.size(), 1u);
  trig.onEdge(edge);
  EXPECT_EQ(trig.state(), TRIG_DELAY);
  EXPECT_EQ(hal.shots.size(), 1u) << "scheduled once, by the interrupt";
  EXPECT_FALSE(hal.edge_armed);
  trig.onShutterFired(edge + 12500);
  ASSERT_EQ(rec.shots.size(), 1u);
  EXPECT_EQ(rec.shots[0].edge_us, edge);
  EXPECT_EQ(rec.shots[0].delay_us, 12500u);
  EXPECT_EQ(rec.shots[0].start_us - rec.shots[0].edge_us, 12500u);
  EXPECT_FALSE(rec.shots[0].manual);
}

TEST_F(TriggerTest, EdgeTheInterruptMissedIsScheduledFromTheLoopOnce) {
  arriveAtWaitEdge(1000000);
  // An edge captured after WAIT_EDGE began but before the glue was armed.
  hal.edge_armed = false;
  trig.onEdge(1600000);
  EXPECT_EQ(trig.state(), TRIG_DELAY);
  ASSERT_EQ(hal.shots.size(), 1u);
  EXPECT_EQ(hal.shots[0].at_us, 1600000u + 12500u);
  EXPECT_GE(hal.disarms, 1) << "disarmed before scheduling, so the ISR cannot add a second shot";
  EXPECT_FALSE(hal.isrEdge(1700000));
  EXPECT_EQ(hal.shots.size(), 1u);
}

TEST_F(TriggerTest, ZeroDelayPulseConfirmedBeforeTheEdgeIsProcessed) {
  TriggerTiming t = timing();
  t.delay_us = 0;
  trig.setTiming(t);
  arriveAtWaitEdge(1000000);
  const uint32_t edge = 1600000;
  ASSERT_TRUE(hal.isrEdge(edge));
  EXPECT_EQ(hal.shots[0].at_us, edge) << "the edge starts the pulse at once";
  trig.onShutterFired(edge + 8);  // the glue reports the pulse before the loop saw the edge
  EXPECT_EQ(trig.state(), TRIG_SHUTTER);
  ASSERT_EQ(rec.shots.size(), 1u);
  EXPECT_EQ(rec.shots[0].edge_us, edge);
  EXPECT_EQ(rec.shots[0].start_us, edge + 8);
  trig.onEdge(edge);  // processed afterwards: no effect
  EXPECT_EQ(hal.shots.size(), 1u);
  EXPECT_EQ(trig.state(), TRIG_SHUTTER);
}

TEST_F(TriggerTest, LosingStabilityAfterTheInterruptTookTheShotKeepsIt) {
  arriveAtWaitEdge(1000000);
  ASSERT_TRUE(hal.isrEdge(1600000));
  trig.update(1600100, true, false);  // that edge's own reading left the tolerance
  EXPECT_EQ(trig.state(), TRIG_DELAY) << "a shot under way is not cut short";
  EXPECT_EQ(hal.cancels, 0);
  EXPECT_EQ(hal.shots.size(), 1u);
}

TEST_F(TriggerTest, LosingStabilityDisarmsTheInterrupt) {
  arriveAtWaitEdge(1000000);
  trig.update(1600000, true, false);
  EXPECT_EQ(trig.state(), TRIG_WAIT_STABLE);
  EXPECT_FALSE(hal.edge_armed);
  EXPECT_FALSE(hal.isrEdge(1700000));
  trig.update(1800000, true, true);
  EXPECT_EQ(trig.state(), TRIG_WAIT_EDGE);
  EXPECT_TRUE(hal.edge_armed) << "armed again on re-entering WAIT_EDGE";
  EXPECT_EQ(hal.edge_not_before, 1800000u);
}

TEST_F(TriggerTest, EdgeTimeoutWithATakenShotKeepsTheShot) {
  arriveAtWaitEdge(1000000);
  ASSERT_TRUE(hal.isrEdge(1500000 + 5000000));
  trig.update(1500000 + 5000001, true, true);
  EXPECT_EQ(trig.state(), TRIG_DELAY);
  EXPECT_TRUE(rec.faults.empty());
}

TEST_F(TriggerTest, AbortCancelsAnArmedAndATakenShot) {
  arriveAtWaitEdge(1000000);
  trig.abort();
  EXPECT_FALSE(hal.edge_armed);
  EXPECT_FALSE(hal.isrEdge(1600000));

  arriveAtWaitEdge(2000000);
  ASSERT_TRUE(hal.isrEdge(2600000));
  trig.abort();
  EXPECT_FALSE(hal.shutter_pending);
  EXPECT_EQ(trig.state(), TRIG_IDLE);
  uint32_t e, at;
  EXPECT_FALSE(hal.disarmEdgeShutter(&e, &at)) << "nothing left for a later adoption";
}

TEST_F(TriggerTest, DelayChangedWhileWaitingRearmsTheInterrupt) {
  arriveAtWaitEdge(1000000);
  TriggerTiming t = timing();
  t.delay_us = 500;
  t.pulse_us = 2000;
  trig.setTiming(t);
  EXPECT_TRUE(hal.edge_armed);
  EXPECT_EQ(hal.edge_delay, 500u);
  EXPECT_EQ(hal.edge_width, 2000u);
  EXPECT_EQ(hal.edge_not_before, 1500000u);
  ASSERT_TRUE(hal.isrEdge(1600000));
  trig.onEdge(1600000);
  trig.onShutterFired(1600500);
  ASSERT_EQ(rec.shots.size(), 1u);
  EXPECT_EQ(rec.shots[0].delay_us, 500u);
}

TEST_F(TriggerTest, DelayChangedAfterTheInterruptTookTheShotReportsTheDelayUsed) {
  arriveAtWaitEdge(1000000);
  ASSERT_TRUE(hal.isrEdge(1600000));
  TriggerTiming t = timing();
  t.delay_us = 700;
  trig.setTiming(t);  // too late for this shot
  trig.onEdge(1600000);
  EXPECT_EQ(hal.shots.size(), 1u);
  trig.onShutterFired(1600000 + 12500);
  ASSERT_EQ(rec.shots.size(), 1u);
  EXPECT_EQ(rec.shots[0].delay_us, 12500u);
}

TEST_F(TriggerTest, ManualFireAfterTheInterruptTookTheShotDoesNotAddOne) {
  ASSERT_TRUE(trig.arm(3, 0));
  trig.update(0, true, false);
  trig.update(500000, true, true);
  ASSERT_TRUE(hal.isrEdge(600000));
  ASSERT_TRUE(trig.fire(600010));
  EXPECT_EQ(trig.state(), TRIG_DELAY);
  EXPECT_EQ(hal.shots.size(), 1u);
  EXPECT_EQ(trig.shotsRemaining(), 0) << "fire still drops the remaining automatic shots";
}

TEST_F(TriggerTest, ManualFireWhileWaitingDisarmsTheInterrupt) {
  ASSERT_TRUE(trig.arm(1, 0));
  trig.update(0, true, false);
  trig.update(500000, true, true);
  ASSERT_TRUE(trig.fire(600000));
  EXPECT_FALSE(hal.isrEdge(600100));
  EXPECT_EQ(hal.shots.size(), 1u);
  EXPECT_EQ(hal.shots[0].at_us, 600000u);
}

TEST_F(TriggerTest, EdgeShotAcrossMicrosWrap) {
  const uint32_t t0 = 0xFFFFFFFFu - 600000u;
  arriveAtWaitEdge(t0);
  const uint32_t edge = 0xFFFFFFFFu - 5000u;
  EXPECT_FALSE(hal.isrEdge(t0 + 400000u)) << "before the entry, although numerically larger";
  ASSERT_TRUE(hal.isrEdge(edge));
  EXPECT_EQ(hal.shots[0].at_us, (uint32_t)(edge + 12500u));
  trig.onEdge(edge);
  trig.onShutterFired(edge + 12500u);
  ASSERT_EQ(rec.shots.size(), 1u);
  EXPECT_EQ(rec.shots[0].start_us - rec.shots[0].edge_us, 12500u);
}

TEST_F(TriggerTest, EveryShotOfASeriesIsArmedAgain) {
  ASSERT_TRUE(trig.arm(2, 0));
  uint32_t now = 0;
  for (int shot = 0; shot < 2; ++shot) {
    trig.update(now += 1000, true, false);
    trig.update(now += 500000, true, true);
    ASSERT_EQ(trig.state(), TRIG_WAIT_EDGE);
    ASSERT_TRUE(hal.isrEdge(now += 1000)) << shot;
    trig.onEdge(now);
    trig.onShutterFired(now += 12500);
    trig.update(now += 100000, true, true);
    trig.update(now += 200000, true, true);
  }
  EXPECT_EQ(rec.shots.size(), 2u);
  EXPECT_EQ(hal.shots.size(), 2u);
}
