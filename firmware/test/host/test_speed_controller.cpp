#include "speed_controller.h"

#include <gtest/gtest.h>
#include <math.h>

#include "defaults.h"
#include "plant.h"

using namespace bm;

namespace {

const uint32_t kDt = CONTROL_PERIOD_MS * 1000u;

ControllerGains defaultGains() {
  SpeedController c;
  return c.gains();
}

// Runs the loop for `seconds`, returning min and max measured speed over the last `window_s`.
void run(SpeedController& c, Plant& p, double seconds, double window_s, double* lo, double* hi) {
  int steps = (int)(seconds * 1000 / CONTROL_PERIOD_MS);
  int window = (int)(window_s * 1000 / CONTROL_PERIOD_MS);
  *lo = 1e9;
  *hi = -1e9;
  for (int i = 0; i < steps; ++i) {
    uint8_t d = c.update(p.measured(), kDt);
    p.step(d, kDt * 1e-6);
    if (i >= steps - window) {
      *lo = fmin(*lo, p.v_mmps);
      *hi = fmax(*hi, p.v_mmps);
    }
  }
}

}  // namespace

TEST(SpeedController, ConvergesWithinPaperTolerance) {
  for (int32_t target : {300, 1000, 2500}) {
    SpeedController c;
    Plant p;
    c.setTarget(target, false);
    double lo, hi;
    run(c, p, 20.0, 2.0, &lo, &hi);
    EXPECT_GE(lo, target - 10.0) << target;
    EXPECT_LE(hi, target + 10.0) << target;
    EXPECT_TRUE(c.onTarget());
  }
}

TEST(SpeedController, DitherBeatsDutyQuantisation) {
  // One duty count is 15 mm/s on this plant: without carrying the fraction the speed would be
  // stuck a whole count away. The average over 2 s must sit much closer than half a count.
  SpeedController c;
  Plant p;
  c.setTarget(1007, false);
  double sum = 0;
  int n = 0;
  for (int i = 0; i < 1500; ++i) {
    uint8_t d = c.update(p.measured(), kDt);
    p.step(d, kDt * 1e-6);
    if (i >= 1400) {
      sum += p.v_mmps;
      ++n;
    }
  }
  EXPECT_NEAR(sum / n, 1007.0, 3.0);
}

TEST(SpeedController, SetpointRampIsLimited) {
  ControllerGains g = defaultGains();
  g.ramp_mmps_per_s = 500;
  SpeedController c;
  c.setGains(g);
  c.setTarget(2000, false);
  int32_t prev = 0;
  for (int i = 0; i < 50; ++i) {  // 1 s
    c.update(0, kDt);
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
  c.update(0, kDt);
  EXPECT_EQ(c.setpointMmps(), 1500);
  c.setTarget(0, false);
  EXPECT_EQ(c.update(1500, kDt), 0) << "target 0 without ramp: motor off at the next step";
}

TEST(SpeedController, TargetZeroRampsDownThenMotorOff) {
  SpeedController c;
  Plant p;
  c.setTarget(1000, false);
  double lo, hi;
  run(c, p, 10.0, 1.0, &lo, &hi);
  c.setTarget(0, false);
  int steps = 0;
  uint8_t d = 1;
  while (c.setpointMmps() > 0 && steps < 1000) {
    d = c.update(p.measured(), kDt);
    p.step(d, kDt * 1e-6);
    ++steps;
  }
  // 1 m/s at 0.5 m/s per s is 2 s = 100 steps; the duty is 0 as soon as the setpoint is.
  EXPECT_NEAR(steps, 100, 1);
  EXPECT_EQ(d, 0);
  EXPECT_EQ(c.integratorDuty(), 0.0f);
  EXPECT_EQ(c.update(p.measured(), kDt), 0);
}

TEST(SpeedController, DirectionChangeGoesThroughZero) {
  SpeedController c;
  Plant p;
  c.setTarget(1000, false);
  double lo, hi;
  run(c, p, 10.0, 1.0, &lo, &hi);
  ASSERT_FALSE(c.ccw());
  c.setTarget(1000, true);
  bool saw_zero_duty_before_flip = false;
  int32_t max_sp_before_flip = c.setpointMmps();
  for (int i = 0; i < 2000 && !c.ccw(); ++i) {
    uint8_t d = c.update(p.measured(), kDt);
    p.step(d, kDt * 1e-6);
    if (d == 0) saw_zero_duty_before_flip = true;
    EXPECT_LE(c.setpointMmps(), max_sp_before_flip) << "ramps down while still CW";
  }
  ASSERT_TRUE(c.ccw());
  EXPECT_TRUE(saw_zero_duty_before_flip);
  EXPECT_LT(p.v_mmps, 100.0) << "reverses only once the rod has almost stopped";
  run(c, p, 15.0, 2.0, &lo, &hi);
  EXPECT_GE(lo, 990.0);
  EXPECT_LE(hi, 1010.0);
  EXPECT_TRUE(c.onTarget());
}

TEST(SpeedController, ClampsSpeedAndDuty) {
  ControllerGains g = defaultGains();
  g.max_speed_mmps = 1200;
  g.max_duty = 100;
  SpeedController c;
  c.setGains(g);
  c.setTarget(4000, false);
  EXPECT_EQ(c.targetMmps(), 1200);
  for (int i = 0; i < 500; ++i) EXPECT_LE(c.update(0, kDt), 100);
  g.max_speed_mmps = 99999;  // cannot exceed the compile-time ceiling
  c.setGains(g);
  c.setTarget(99999, false);
  EXPECT_EQ(c.targetMmps(), MAX_SPEED_MMPS);
}

TEST(SpeedController, AntiWindupRecoversQuickly) {
  SpeedController c;
  Plant p;
  c.setTarget(3000, false);
  double lo, hi;
  run(c, p, 10.0, 1.0, &lo, &hi);
  // Hold the rod for 5 s: the output saturates, the integrator must not wind up without bound.
  const float before = c.integratorDuty();
  p.blocked = true;
  run(c, p, 5.0, 0.1, &lo, &hi);
  EXPECT_EQ(c.duty(), c.gains().max_duty);
  EXPECT_NEAR(c.integratorDuty(), before, 1.0f) << "no integration while saturated";
  EXPECT_LE(c.integratorDuty(), 0.5f * c.gains().max_duty);
  p.blocked = false;
  // After release: bounded overshoot, back inside the tolerance within a few time constants.
  double peak = 0;
  int steps = (int)(8.0 * 1000 / CONTROL_PERIOD_MS);
  int last_outside = 0;
  for (int i = 0; i < steps; ++i) {
    uint8_t d = c.update(p.measured(), kDt);
    p.step(d, kDt * 1e-6);
    peak = fmax(peak, p.v_mmps);
    if (fabs(p.v_mmps - 3000) > 10) last_outside = i;
  }
  EXPECT_LT(peak, 3000 * 1.08) << "a wound-up integrator overshoots far more";
  // Settled (the last step outside +-10 mm/s) no later than a fresh start from rest with a
  // zero integrator and no ramp settles: held at the clamp, the integrator kept its pre-block
  // value instead of winding up (within 0.5 s). (Comparing the step index with the 8 s window, as before,
  // could never fail.)
  SpeedController fresh;
  ControllerGains g = fresh.gains();
  g.ramp_mmps_per_s = 0;
  fresh.setGains(g);
  fresh.setTarget(3000, false);
  Plant q;
  int fresh_last_outside = 0;
  for (int i = 0; i < steps; ++i) {
    uint8_t d = fresh.update(q.measured(), kDt);
    q.step(d, kDt * 1e-6);
    if (fabs(q.v_mmps - 3000) > 10) fresh_last_outside = i;
  }
  EXPECT_GT(last_outside, 0) << "the release must disturb the speed at all";
  EXPECT_LT(fresh_last_outside, steps - 1) << "the fresh start must settle inside the window";
  EXPECT_LE(last_outside, fresh_last_outside + (int)(500 / CONTROL_PERIOD_MS));
}

TEST(SpeedController, StopNowIsImmediate) {
  SpeedController c;
  c.setTarget(2000, true);
  for (int i = 0; i < 100; ++i) c.update(0, kDt);
  ASSERT_GT(c.duty(), 0);
  c.stopNow();
  EXPECT_EQ(c.duty(), 0);
  EXPECT_EQ(c.targetMmps(), 0);
  EXPECT_EQ(c.setpointMmps(), 0);
  EXPECT_EQ(c.update(0, kDt), 0);
}
