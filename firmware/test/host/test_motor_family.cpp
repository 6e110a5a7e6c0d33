// The speed controller on every motor of the family (motor_family.h), through the whole rig and
// judged on the plant's true speed: issue 14's table (docs/firmware.md, "Motor family").
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "family_steps.h"

namespace {

const int kSpeeds[] = {50, 100, 200, 500, 1000};

std::string speedCmd(int mmps) {
  char b[32];
  snprintf(b, sizeof b, "SPEED,%d.%03d", mmps / 1000, mmps % 1000);
  return b;
}

void report(const char* what, const MotorParams& m, int set, const StepResult& r) {
  printf("%-18s %-22s %5d mm/s  overshoot %5.1f %%  error %5.2f mm/s  settle %5.2f s%s\n", m.name,
         what, set, r.overshoot_pct, r.error_mmps, r.settle_s, r.fault ? "  FAULT" : "");
}

class MotorFamily : public ::testing::TestWithParam<size_t> {};

// From rest to each of the table's speeds, with the motor's identified model (what TUNE stores).
TEST_P(MotorFamily, FromRestWithTheIdentifiedModel) {
  const MotorParams& m = kMotorFamily[GetParam()];
  for (int set : kSpeeds) {
    RigSim s;
    setupFamilySim(s, m, true);
    StepResult r = runStep(s, speedCmd(set), set);
    report("from rest", m, set, r);
    EXPECT_LE(r.overshoot_pct, 10.0) << m.name << " " << set;
    EXPECT_LE(r.error_mmps, stepTolerance(set)) << m.name << " " << set;
    EXPECT_FALSE(r.fault) << m.name << " " << set;
  }
}

// Between levels, both ways, and a reversal, without stopping in between.
TEST_P(MotorFamily, BetweenLevelsAndReversal) {
  const MotorParams& m = kMotorFamily[GetParam()];
  RigSim s;
  setupFamilySim(s, m, true);
  const int chain[] = {200, 50, 1000, 100, 500};
  for (int set : chain) {
    StepResult r = runStep(s, speedCmd(set), set);
    report("step", m, set, r);
    EXPECT_TRUE(stepPasses(r, set)) << m.name << " -> " << set;
  }
  StepResult r = runStep(s, "DIR,CCW", 500);
  report("reversal", m, 500, r);
  EXPECT_TRUE(stepPasses(r, 500)) << m.name << " reversal";
}

// The same table after one TUNE of each motor (the board boots with the record TUNE wrote):
// issue 14's "after one TUNE", with the identification's own errors in the model.
TEST_P(MotorFamily, AfterOneTune) {
  const MotorParams& m = kMotorFamily[GetParam()];
  std::vector<uint8_t> eeprom;
  const std::string tuned = tuneOnce(m, &eeprom);
  ASSERT_FALSE(tuned.empty()) << m.name;
  printf("%-18s %s\n", m.name, tuned.c_str());
  std::vector<std::string> failed;
  auto judge = [&](const char* what, int set, const StepResult& r) {
    report(what, m, set, r);
    if (!stepPasses(r, set)) failed.push_back(std::string(what) + " " + std::to_string(set));
  };
  for (int set : kSpeeds) {
    RigSim s;
    setupTunedSim(s, m, eeprom);
    ASSERT_NE(s.rig.motorModel().tau_ms, 0) << m.name << ": the record was not loaded";
    judge("tuned, from rest", set, runStep(s, speedCmd(set), set));
  }
  RigSim s;
  setupTunedSim(s, m, eeprom);
  const int chain[] = {200, 50, 1000, 100, 500};
  for (int set : chain) judge("tuned, step", set, runStep(s, speedCmd(set), set));
  judge("tuned, reversal", 500, runStep(s, "DIR,CCW", 500));
  EXPECT_TRUE(failed.empty()) << m.name << ": " << (failed.empty() ? "" : failed[0]);
}

// A SPEED straight after TUNED (a session's tune = "auto" does that): the rod still coasts from
// TUNE's high level (up to 0.9 m/s), so this is a step down, not one from rest. The controller, idle
// during TUNE, thought the rod was at rest: it pushed at the breakaway duty, then learned the
// coasting rod as a surplus and braked it below the dead band; in simavr the strong, sticky, slow
// motor stopped and faulted STALL 6.3 s after SPEED,0.1.
TEST_P(MotorFamily, ASpeedStraightAfterTune) {
  const MotorParams& m = kMotorFamily[GetParam()];
  for (int set : {100, 1000}) {
    RigSim s;
    s.plant = Plant(m);
    s.rig.setMotorModel(bm::kDefaultMotorModel);
    ASSERT_EQ(s.command("TUNE"), "OK,TUNE");
    for (int i = 0; i < 350 && s.hal.events("TUNED").empty(); ++i) s.run(0.1, 0.05);
    ASSERT_FALSE(s.hal.events("TUNED").empty()) << m.name;
    const double coasting = s.plant.v_mmps;
    StepResult r = runStep(s, speedCmd(set), set);
    printf("%-18s after TUNED (rod at %4.0f mm/s) -> %4d mm/s  overshoot %5.1f %%  error %5.2f mm/s%s\n",
           m.name, coasting, set, r.overshoot_pct, r.error_mmps, r.fault ? "  FAULT" : "");
    EXPECT_TRUE(stepPasses(r, set)) << m.name << " -> " << set;
  }
}

// Without a record (kDefaultMotorModel: gain 30, no dead band, tau unknown) the firmware must be
// safe on every motor: overshoot <= 25 %, no false fault, and it reaches the same steady error,
// only slower: within max(2 mm/s, 0.5 %) over the last 8 s of 300 s (the slowest, a 40-count
// motor at 0.05 m/s, settles after ~260 s: docs/firmware.md). Under ASan (5x slower) 40 s, the
// overshoot and faults only.
TEST_P(MotorFamily, FromRestWithoutARecord) {
  const MotorParams& m = kMotorFamily[GetParam()];
#ifdef __SANITIZE_ADDRESS__
  const int seconds = 40;
#else
  const int seconds = 300;
#endif
  for (int set : kSpeeds) {
    RigSim s;
    setupFamilySim(s, m, false);
    StepResult r = runStep(s, speedCmd(set), set, seconds);
    report("no record", m, set, r);
    EXPECT_LE(r.overshoot_pct, 25.0) << m.name << " " << set;
    EXPECT_FALSE(r.fault) << m.name << " " << set;
    if (seconds >= 300) {
      EXPECT_LE(r.error_mmps, stepTolerance(set)) << m.name << " " << set;
    }
  }
}

INSTANTIATE_TEST_CASE_P(Family, MotorFamily, ::testing::Range<size_t>(0, kMotorFamilySize));

}  // namespace
