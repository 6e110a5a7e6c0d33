// TUNE's identification on a family of motors (first-order plants that differ in gain, dead band
// and time constant), judged against each plant's true parameters; bounded duration; limits;
// failures (no motion, a jam, abort).
#include "motor_tune.h"

#include <gtest/gtest.h>
#include <math.h>

#include "plant.h"
#include "tachometer.h"

using namespace bm;

namespace {

struct TuneRun {
  MotorTune::Outcome outcome = MotorTune::TUNE_RUNNING;
  MotorModel model = {0, 0, 0};
  double seconds = 0;
  uint8_t max_duty_seen = 0;
  double max_speed_seen = 0;
  MotorTune::Failure failure = MotorTune::FAIL_NONE;
};

// The tuner against a plant, beam breaks at the exact slot crossings, control every 20 ms.
TuneRun runTune(Plant plant, uint8_t max_duty = 255, int32_t max_speed = 5000,
                uint32_t start_us = 5000000u, double jam_at_s = -1) {
  MotorTune tune;
  TuneRun r;
  uint32_t now = start_us;
  tune.start(now, max_duty, max_speed);
  const double arc_mm = kSlotArcNm * 1e-6;
  double pos = 0.37 * arc_mm;  // somewhere inside a slot
  uint8_t duty = 0;
  for (int ms = 0; ms < 40000; ++ms) {
    if (jam_at_s >= 0 && ms >= jam_at_s * 1000) plant.blocked = true;
    plant.step(duty, 1e-3);
    const double before = pos;
    pos += plant.v_mmps * 1e-3;
    const double next = (floor(before / arc_mm) + 1.0) * arc_mm;
    if (pos >= next) {
      const double frac = (next - before) / (pos - before);
      tune.onEdge(now + (uint32_t)lround(frac * 1000.0));
    }
    now += 1000;
    if (plant.v_mmps > r.max_speed_seen) r.max_speed_seen = plant.v_mmps;
    if (ms % 20 == 19) {
      r.outcome = tune.update(now, &duty, &r.model);
      if (duty > r.max_duty_seen) r.max_duty_seen = duty;
      if (r.outcome != MotorTune::TUNE_RUNNING) {
        r.seconds = (ms + 1) / 1000.0;
        r.failure = tune.failure();
        EXPECT_EQ(duty, 0);
        return r;
      }
    }
  }
  r.seconds = 40;
  return r;
}

Plant plant(double gain, double dead, double tau) {
  Plant p;
  p.gain_mmps_per_duty = gain;
  p.deadband_duty = dead;
  p.tau_s = tau;
  return p;
}

}  // namespace

// The documented tolerances (docs/firmware.md, "Tuning"): gain within 1 %, dead band within 0.25
// counts, tau within 3 %, in at most 30 s (the controller needs about that: a dead band 0.3 counts
// high overshoots 0.05 m/s by 19 % on a 30 mm/s-per-count motor, a tau 5 % off leaves a tau = 2 s
// motor 4 mm/s off 1 -> 0.1 m/s; bench: worst over this grid 0.4 %, 0.1 counts, 2.0 %).
TEST(MotorTune, IdentifiesEveryMotorOfTheFamily) {
  const double gains[] = {7.5, 10.6, 15, 21.2, 30};
  const double deads[] = {0, 5, 12, 25, 40};
  const double taus[] = {0.3, 0.55, 0.8, 1.4, 2.0};
  double worst_g = 0, worst_d = 0, worst_t = 0, longest = 0;
  for (double g : gains)
    for (double d : deads)
      for (double tau : taus) {
        TuneRun r = runTune(plant(g, d, tau));
        EXPECT_EQ(r.outcome, MotorTune::TUNE_DONE)
            << "g=" << g << " db=" << d << " tau=" << tau << " failure " << MotorTune::failureName(r.failure);
        if (r.outcome != MotorTune::TUNE_DONE) continue;
        const double eg = fabs(r.model.gain_umps_per_count / 1000.0 / g - 1.0);
        const double ed = fabs(r.model.deadband_mcounts / 1000.0 - d);
        const double et = fabs(r.model.tau_ms / 1000.0 / tau - 1.0);
        EXPECT_LE(eg, 0.01) << "g=" << g << " db=" << d << " tau=" << tau << " got " << r.model.gain_umps_per_count;
        EXPECT_LE(ed, 0.25) << "g=" << g << " db=" << d << " tau=" << tau << " got " << r.model.deadband_mcounts;
        EXPECT_LE(et, 0.03) << "g=" << g << " db=" << d << " tau=" << tau << " got " << r.model.tau_ms;
        EXPECT_LE(r.seconds, 30.0);
        EXPECT_LE(r.max_speed_seen, 1500.0 * 1.02) << "g=" << g << " db=" << d << " tau=" << tau;
        worst_g = fmax(worst_g, eg);
        worst_d = fmax(worst_d, ed);
        worst_t = fmax(worst_t, et);
        longest = fmax(longest, r.seconds);
      }
  printf("family: worst gain error %.1f %%, dead band %.1f counts, tau %.1f %%, longest %.1f s\n",
         worst_g * 100, worst_d, worst_t * 100, longest);
}

// The named members of the family (its corners, the middle, plant.h's and the simavr motor).
TEST(MotorTune, IdentifiesTheNamedMotorsOfTheFamily) {
  for (size_t i = 0; i < kMotorFamilySize; ++i) {
    const MotorParams& mp = kMotorFamily[i];
    TuneRun r = runTune(Plant(mp));
    ASSERT_EQ(r.outcome, MotorTune::TUNE_DONE) << mp.name << " " << MotorTune::failureName(r.failure);
    EXPECT_NEAR(r.model.gain_umps_per_count / 1000.0, mp.gain_mmps_per_duty, 0.01 * mp.gain_mmps_per_duty) << mp.name;
    EXPECT_NEAR(r.model.deadband_mcounts / 1000.0, mp.deadband_duty, 0.25) << mp.name;
    EXPECT_NEAR(r.model.tau_ms / 1000.0, mp.tau_s, 0.03 * mp.tau_s) << mp.name;
    EXPECT_LE(r.seconds, 30.0) << mp.name;
  }
}

TEST(MotorTune, StaysWithinMaxDutyAndMaxSpeed) {
  // A strong motor under a low speed ceiling, and a duty ceiling on a weak one.
  TuneRun fast = runTune(plant(30, 0, 0.8), 255, 600);
  ASSERT_EQ(fast.outcome, MotorTune::TUNE_DONE) << MotorTune::failureName(fast.failure);
  EXPECT_LE(fast.max_speed_seen, 600 * 1.05);
  EXPECT_NEAR(fast.model.gain_umps_per_count, 30000, 1500);
  TuneRun capped = runTune(plant(7.5, 40, 0.8), 120);
  ASSERT_EQ(capped.outcome, MotorTune::TUNE_DONE) << MotorTune::failureName(capped.failure);
  EXPECT_LE(capped.max_duty_seen, 120);
  EXPECT_NEAR(capped.model.gain_umps_per_count, 7500, 375);
  EXPECT_NEAR(capped.model.deadband_mcounts, 40000, 2000);
}

TEST(MotorTune, AJammedRodIsNoMotionOnceMaxDutyHasBeenTriedFor3s) {
  Plant p = plant(15, 12, 0.8);
  p.blocked = true;
  TuneRun r = runTune(p, 100);
  EXPECT_EQ(r.outcome, MotorTune::TUNE_FAILED);
  EXPECT_EQ(r.failure, MotorTune::FAIL_NO_MOTION);
  EXPECT_EQ(r.max_duty_seen, 100);
  // 10 s of ramp to duty 100, then 3 s at it.
  EXPECT_NEAR(r.seconds, 13.0, 0.1);
  // A motor too weak to move the rod at the duty ceiling is the same case.
  TuneRun weak = runTune(plant(15, 60, 0.8), 50);
  EXPECT_EQ(weak.failure, MotorTune::FAIL_NO_MOTION);
}

TEST(MotorTune, AJamDuringTheTestIsAStallWithin3s) {
  TuneRun r = runTune(plant(15, 12, 0.8), 255, 5000, 5000000u, 6.0);
  EXPECT_EQ(r.outcome, MotorTune::TUNE_FAILED);
  EXPECT_EQ(r.failure, MotorTune::FAIL_STALL);
  EXPECT_GT(r.seconds, 6.0);
  EXPECT_LE(r.seconds, 6.0 + 3.1 + 0.8);  // the last slot before the jam, then 3 s
}

TEST(MotorTune, RunsAcrossTheMicrosWrap) {
  TuneRun r = runTune(plant(15, 12, 0.8), 255, 5000, 0xFFFFFFFFu - 7000000u);
  ASSERT_EQ(r.outcome, MotorTune::TUNE_DONE) << MotorTune::failureName(r.failure);
  EXPECT_NEAR(r.model.gain_umps_per_count, 15000, 750);
  EXPECT_NEAR(r.model.deadband_mcounts, 12000, 2000);
  EXPECT_NEAR(r.model.tau_ms, 800, 160);
}

TEST(MotorTune, AbortEndsItAtOnceWithDutyZero) {
  MotorTune t;
  t.start(0, 255, 5000);
  uint8_t duty = 0;
  MotorModel m;
  for (uint32_t us = 20000; us <= 3000000; us += 20000) t.update(us, &duty, &m);
  EXPECT_EQ(duty, 30);  // 3 s of the 10 counts/s ramp
  EXPECT_TRUE(t.running());
  t.abort();
  EXPECT_FALSE(t.running());
  EXPECT_EQ(t.failure(), MotorTune::FAIL_ABORTED);
  EXPECT_EQ(t.update(3020000, &duty, &m), MotorTune::TUNE_FAILED);
  EXPECT_EQ(duty, 0);
  EXPECT_STREQ(MotorTune::failureName(MotorTune::FAIL_ABORTED), "ABORTED");
  EXPECT_STREQ(MotorTune::failureName(MotorTune::FAIL_NO_MOTION), "NO_MOTION");
}

TEST(MotorTune, GivesUpAfter30s) {
  // A rod that turns (slowly: 1 slot every 2 s), never reaching the low level before the ramp...
  MotorTune t;
  t.start(0, 20, 5000);  // ... because max_duty holds it there
  uint8_t duty = 0;
  MotorModel m;
  MotorTune::Outcome o = MotorTune::TUNE_RUNNING;
  uint32_t us = 0;
  for (; us <= 40000000u && o == MotorTune::TUNE_RUNNING; us += 20000) {
    if (us % 2000000u == 0) t.onEdge(us);
    o = t.update(us, &duty, &m);
  }
  EXPECT_EQ(o, MotorTune::TUNE_FAILED);
  EXPECT_EQ(t.failure(), MotorTune::FAIL_TIMEOUT);
  EXPECT_NEAR(us / 1e6, 30.0, 0.05);
}
