#include "speed_controller.h"

#include <gtest/gtest.h>
#include <math.h>
#include <stdlib.h>

#include <algorithm>
#include <vector>

#include "defaults.h"
#include "motor_family.h"
#include "plant.h"
#include "tachometer.h"

using namespace bm;

namespace {

const uint32_t kDt = CONTROL_PERIOD_MS * 1000u;

ControllerGains defaultGains() {
  SpeedController c;
  return c.gains();
}

// The controller with what it sees of a plant: a control step every 20 ms, and a beam break with
// its slot period (onSlot) whenever the marker passes a slot (1 ms resolution).
struct Loop {
  SpeedController c;
  Plant p;
  double pos_mm = 0;
  uint32_t now_us = 0, last_step_us = 0, last_edge_us = 0;
  bool have_edge = false;
  std::vector<double> speeds;  // true speed every ms

  void run(double seconds) {
    const double arc_mm = kSlotArcNm * 1e-6;
    const int ms = (int)lround(seconds * 1000);
    for (int i = 0; i < ms; ++i) {
      if (now_us - last_step_us >= kDt || now_us == 0) {
        c.update(p.measured());
        last_step_us = now_us;
      }
      p.step(c.duty(), 1e-3, c.ccw());
      const double before = pos_mm;
      pos_mm += p.v_mmps * 1e-3;
      now_us += 1000;
      if (floor(pos_mm / arc_mm) > floor(before / arc_mm)) {
        const double frac = ((floor(before / arc_mm) + 1) * arc_mm - before) / (pos_mm - before);
        const uint32_t edge = now_us - 1000 + (uint32_t)lround(frac * 1000);
        const uint32_t period = have_edge && edge - last_edge_us < 6000000u ? edge - last_edge_us : 0;
        c.onSlot(period, (int32_t)(edge - last_step_us));
        last_edge_us = edge;
        have_edge = true;
      }
      speeds.push_back(p.v_mmps);
    }
  }
  double mean(double last_s) const {
    const size_t n = (size_t)(last_s * 1000);
    double sum = 0;
    for (size_t i = speeds.size() - n; i < speeds.size(); ++i) sum += speeds[i];
    return sum / n;
  }
  double peak() const { return *std::max_element(speeds.begin(), speeds.end()); }
};

MotorModel modelOf(const Plant& p) {
  MotorModel m = MotorModel();
  m.gain_umps_per_count = (int32_t)lround(p.gain_mmps_per_duty * 1000);
  m.deadband_mcounts = (int32_t)(p.deadband_duty * 1000);
  m.tau_ms = (uint16_t)lround(p.tau_s * 1000);
  return m;
}

}  // namespace

TEST(SpeedController, ConvergesOnTheModelledMotor) {
  for (int32_t target : {300, 1000, 2500}) {
    Loop l;
    l.c.setMotorModel(modelOf(l.p));
    l.c.setTarget(target, false);
    l.run(10.0);
    EXPECT_NEAR(l.mean(2.0), target, fmax(2.0, 0.005 * target)) << target;
    EXPECT_LE(l.peak(), target * 1.10) << target;
    EXPECT_TRUE(l.c.onTarget());
  }
}

TEST(SpeedController, FeedForwardIsTheInvertedModel) {
  // A rod that does what the model says is driven with the inverted model and nothing learned:
  // deadband + speed / gain = 12 + 300 / 15 = 32 counts on average.
  Loop l;
  l.c.setMotorModel(modelOf(l.p));
  l.c.setTarget(300, false);
  int sum = 0;
  l.run(10.0);
  for (int i = 0; i < 100; ++i) {
    l.run(0.02);
    sum += l.c.duty();
  }
  EXPECT_NEAR(sum / 100.0, 32.0, 0.1);
  EXPECT_LT(abs(l.c.correctionUmps()), 300);
}

TEST(SpeedController, DitherBeatsDutyQuantisationAtLowSpeed) {
  // One duty count is 30 mm/s on the family's strongest motor, 60 % of 0.05 m/s: without carrying
  // the fraction the speed would be stuck a whole count away (and protocol 1's controller
  // truncated small errors to zero below 1.5 m/s). The mean must be within 2 mm/s, here with a
  // model whose gain is 10 % off.
  Loop l;
  l.p = Plant(kMotorFamily[4]);  // strong-free-fast: 30 mm/s per count, no deadband, 0.3 s
  MotorModel m = modelOf(l.p);
  m.gain_umps_per_count = 33000;
  l.c.setMotorModel(m);
  l.c.setTarget(50, false);
  l.run(30.0);
  EXPECT_NEAR(l.mean(8.0), 50.0, 2.0);
  EXPECT_NE(l.c.correctionUmps(), 0) << "the 10 % gain error must have been learned";
}

TEST(SpeedController, SetpointRampIsLimited) {
  ControllerGains g = defaultGains();
  g.ramp_mmps_per_s = 500;
  SpeedController c;
  c.setGains(g);
  c.setTarget(2000, false);
  int32_t prev = 0;
  for (int i = 0; i < 50; ++i) {  // 1 s
    c.update(0);
    int32_t sp = c.setpointMmps();
    EXPECT_LE(sp - prev, 10 + 1) << "0.5 m/s per s at 20 ms = 10 mm/s per step";
    EXPECT_GE(sp, prev);
    prev = sp;
  }
  EXPECT_NEAR(prev, 500, 1);
  EXPECT_FALSE(c.onTarget());
}

TEST(SpeedController, ZeroRampSteps) {
  ControllerGains g = defaultGains();
  g.ramp_mmps_per_s = 0;
  SpeedController c;
  c.setGains(g);
  c.setTarget(1500, false);
  c.update(0);
  EXPECT_EQ(c.setpointMmps(), 1500);
  c.setTarget(0, false);
  EXPECT_EQ(c.update(1500), 0) << "target 0 without ramp: motor off at the next step";
}

TEST(SpeedController, TargetZeroRampsDownThenMotorOff) {
  Loop l;
  l.c.setTarget(1000, false);
  l.run(10.0);
  ASSERT_GT(l.c.duty(), 0);
  l.c.setTarget(0, false);
  int steps = 0;
  uint8_t d = 1;
  while (l.c.setpointMmps() > 0 && steps < 1000) {
    d = l.c.update(l.p.measured());
    ++steps;
  }
  // 1 m/s at 0.5 m/s per s is 2 s = 100 steps; the duty is 0 as soon as the setpoint is.
  EXPECT_NEAR(steps, 100, 1);
  EXPECT_EQ(d, 0);
  EXPECT_EQ(l.c.update(l.p.measured()), 0);
}

TEST(SpeedController, DirectionChangeGoesThroughZero) {
  Loop l;
  l.c.setMotorModel(modelOf(l.p));
  l.c.setTarget(1000, false);
  l.run(10.0);
  ASSERT_FALSE(l.c.ccw());
  l.c.setTarget(1000, true);
  bool saw_zero_duty_before_flip = false;
  int32_t max_sp_before_flip = l.c.setpointMmps();
  for (int i = 0; i < 10000 && !l.c.ccw(); ++i) {
    l.run(0.001);
    if (l.c.duty() == 0) saw_zero_duty_before_flip = true;
    EXPECT_LE(l.c.setpointMmps(), max_sp_before_flip) << "ramps down while still CW";
  }
  ASSERT_TRUE(l.c.ccw());
  EXPECT_TRUE(saw_zero_duty_before_flip);
  EXPECT_LT(l.p.v_mmps, 100.0) << "reverses only once the rod has almost stopped";
  EXPECT_GT(l.p.vel_mmps, 0.0) << "still turning the old way";
  l.run(10.0);
  EXPECT_NEAR(l.p.vel_mmps, -1000.0, 5.0) << "the new way, at the speed";
  EXPECT_LE(l.peak(), 1100.0);
  EXPECT_TRUE(l.c.onTarget());
}

TEST(SpeedController, ClampsSpeedAndDuty) {
  ControllerGains g = defaultGains();
  g.max_speed_mmps = 1200;
  g.max_duty = 100;
  SpeedController c;
  c.setGains(g);
  c.setTarget(4000, false);
  EXPECT_EQ(c.targetMmps(), 1200);
  for (int i = 0; i < 500; ++i) EXPECT_LE(c.update(0), 100);
  g.max_speed_mmps = 99999;  // cannot exceed the compile-time ceiling
  c.setGains(g);
  c.setTarget(99999, false);
  EXPECT_EQ(c.targetMmps(), MAX_SPEED_MMPS);
}

TEST(SpeedController, HeldRodRaisesTheDutyBoundedAndRecovers) {
  Loop l;
  l.c.setMotorModel(modelOf(l.p));
  l.c.setTarget(1000, false);
  l.run(10.0);
  const uint8_t running = l.c.duty();
  // Hold the rod: no slot comes, the breakaway search raises the duty (what the rig's stall rules
  // then judge), up to the clamp and no further (anti-windup).
  l.p.blocked = true;
  l.run(3.0);
  EXPECT_TRUE(l.c.searching());
  EXPECT_GT(l.c.duty(), running);
  l.run(30.0);
  EXPECT_EQ(l.c.duty(), l.c.gains().max_duty);
  // Released (which the rig's stall rules do not wait for: they switch the motor off and reset
  // the correction), the loop still finds its way back.
  l.p.blocked = false;
  l.run(20.0);
  EXPECT_NEAR(l.mean(2.0), 1000, 5.0);
}

TEST(SpeedController, BreakawaySearchWithoutARecordOvershootsLittle) {
  // No TUNE record on the family's stickiest, strongest motor (40 counts, 30 mm/s per count): the
  // default model asks for 1.7 counts at 0.05 m/s, the rod needs 41.7. The search finds it
  // without the overshoot that a quick push would give (the rod is seen a slot after it moves).
  Loop l;
  l.p = Plant(kMotorFamily[6]);  // strong-sticky-fast
  l.c.setTarget(50, false);
  l.run(20.0);
  EXPECT_EQ(l.p.v_mmps, 0.0) << "the search is slow at low speed";
  EXPECT_TRUE(l.c.searching());
  l.run(380.0);
  EXPECT_LE(l.peak(), 50 * 1.25);
  EXPECT_NEAR(l.mean(20.0), 50.0, 2.0);
}

TEST(SpeedController, CorrectionScaledDownForASlowerStartFromRest) {
  // Learned at 1 m/s on a weak, sticky motor without a record (a correction of -4.2 m/s), kept as
  // it is it would start 0.05 m/s at 0.76 m/s.
  Loop l;
  l.p = Plant(kMotorFamily[2]);  // weak-sticky-fast
  l.c.setTarget(1000, false);
  l.run(200.0);
  ASSERT_NEAR(l.mean(5.0), 1000.0, 5.0);
  l.c.setTarget(0, false);
  l.run(10.0);
  l.c.setTarget(50, false);
  l.speeds.clear();
  l.run(60.0);
  EXPECT_LE(l.peak(), 50 * 1.25);
}

TEST(SpeedController, StopNowIsImmediate) {
  SpeedController c;
  c.setTarget(2000, true);
  for (int i = 0; i < 100; ++i) c.update(0);
  ASSERT_GT(c.duty(), 0);
  c.stopNow();
  EXPECT_EQ(c.duty(), 0);
  EXPECT_EQ(c.targetMmps(), 0);
  EXPECT_EQ(c.setpointMmps(), 0);
  EXPECT_EQ(c.update(0), 0);
}
