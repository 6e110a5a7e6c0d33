// TUNE through the rig: the command, its events, the learned model in GET and in the EEPROM
// record, the record at the next boot (#TUNE,OK|NONE|BAD), and every way the test ends early.
#include <gtest/gtest.h>

#include <stdlib.h>

#include <string>
#include <vector>

#include "motor_family.h"
#include "motor_record.h"
#include "rig_sim.h"

using namespace bm;

namespace {

// Runs until TUNED or TUNE_FAIL, pinging (the host-silence watchdog); returns the event.
std::string runTune(RigSim& s, double timeout_s = 35) {
  for (int i = 0; i < (int)(timeout_s * 10); ++i) {
    s.run(0.1, 0.05);
    if (!s.hal.events("TUNED").empty()) return s.hal.events("TUNED").back();
    if (!s.hal.events("TUNE_FAIL").empty()) return s.hal.events("TUNE_FAIL").back();
  }
  return "";
}

std::string bootLine(RigSim& s, const char* prefix) {
  for (const std::string& l : s.hal.lines)
    if (l.compare(0, strlen(prefix), prefix) == 0) return l;
  return "";
}

}  // namespace

TEST(RigTune, LearnsEachMotorKeepsItInEepromAndBootsWithIt) {
  for (size_t i = 0; i < kMotorFamilySize; ++i) {
    const MotorParams& mp = kMotorFamily[i];
    RigSim s;
    s.plant = Plant(mp);
    EXPECT_EQ(s.command("TUNE"), "OK,TUNE") << mp.name;
    const uint32_t t0 = s.now_us;
    const std::string ev = runTune(s);
    std::vector<std::string> f = split(ev);
    ASSERT_EQ(f.size(), 6u) << mp.name << ": " << ev;
    ASSERT_EQ(f[2], "TUNED") << mp.name << ": " << ev;
    EXPECT_LE((uint32_t)(s.now_us - t0), 30100000u) << mp.name;
    const double gain = atof(f[3].c_str()), dead = atof(f[4].c_str()), tau = atof(f[5].c_str());
    EXPECT_NEAR(gain, mp.gain_mmps_per_duty, 0.05 * mp.gain_mmps_per_duty) << mp.name;
    EXPECT_NEAR(dead, mp.deadband_duty, 2.0) << mp.name;
    EXPECT_NEAR(tau / 1000.0, mp.tau_s, 0.2 * mp.tau_s) << mp.name;
    EXPECT_EQ(s.hal.duty, 0) << mp.name << ": the test ends with the motor off";
    EXPECT_EQ(s.command("GET,motor_gain"), "OK,GET,motor_gain," + f[3]);
    EXPECT_EQ(s.command("GET,motor_deadband"), "OK,GET,motor_deadband," + f[4]);
    EXPECT_EQ(s.command("GET,motor_tau_ms"), "OK,GET,motor_tau_ms," + f[5]);
    // The record, and a reboot with it (the FakeHal's EEPROM survives begin(), like the board's).
    MotorModel m;
    ASSERT_EQ(loadMotorRecord(s.hal, &m), RECORD_OK);
    EXPECT_EQ(m.tau_ms, (uint16_t)atoi(f[5].c_str()));
    s.hal.clear();
    s.rig.begin(s.now_us);
    s.rig.poll(s.now_us);
    EXPECT_EQ(bootLine(s, "#TUNE"), "#TUNE,OK");
    EXPECT_EQ(s.command("GET,motor_gain"), "OK,GET,motor_gain," + f[3]);
    EXPECT_EQ(s.command("GET,motor_tau_ms"), "OK,GET,motor_tau_ms," + f[5]);
  }
}

TEST(RigTune, ABadRecordBootsOnTheDefaultsAndSaysSo) {
  RigSim s;
  MotorModel m = {12345, 17000, 900};
  saveMotorRecord(s.hal, m);
  s.hal.eeprom[6] ^= 0x10;  // one bit of the gain
  s.hal.clear();
  s.rig.begin(s.now_us);
  s.rig.poll(s.now_us);
  EXPECT_EQ(bootLine(s, "#TUNE"), "#TUNE,BAD");
  EXPECT_EQ(s.command("GET,motor_gain"), "OK,GET,motor_gain,30.000");
  EXPECT_EQ(s.command("GET,motor_deadband"), "OK,GET,motor_deadband,0.000");
  // SET changes the model in use, not the record: the next boot is BAD again.
  EXPECT_EQ(s.command("SET,motor_gain,12.345"), "OK,SET,motor_gain,12.345");
  const int writes = s.hal.eeprom_writes;
  s.hal.clear();
  s.rig.begin(s.now_us);
  EXPECT_EQ(s.hal.lines.size(), 1u) << "the banner alone: the glue's #RESET and #LCD come next";
  s.rig.poll(s.now_us);
  s.rig.poll(s.now_us + 1000);
  EXPECT_EQ(s.hal.eeprom_writes, writes);
  ASSERT_EQ(s.hal.lines.size(), 2u) << "#TUNE once";
  EXPECT_EQ(s.hal.lines[0].find("#BLURMETER,"), 0u);
  EXPECT_EQ(s.hal.lines[1], "#TUNE,BAD");
}

TEST(RigTune, StopHaltAndSpeedZeroEndItWithDutyZeroAndKeepTheOldModel) {
  const char* stops[] = {"STOP", "HALT", "SPEED,0"};
  for (const char* stop : stops) {
    RigSim s;
    ASSERT_EQ(s.command("TUNE"), "OK,TUNE");
    s.run(5.0, 0.2);
    EXPECT_GT(s.hal.duty, 30) << stop << ": ramping (10 counts/s)";
    s.hal.clear();
    s.command(stop);
    EXPECT_EQ(s.hal.duty, 0) << stop << ": at once";
    ASSERT_EQ(s.hal.events("TUNE_FAIL").size(), 1u) << stop;
    EXPECT_EQ(split(s.hal.events("TUNE_FAIL")[0])[3], "ABORTED");
    s.run(1.0, 0.2);
    EXPECT_EQ(s.hal.duty, 0) << stop;
    // The model in use before (RigSim's: plant.h's motor, 15 mm/s per count) stays.
    EXPECT_EQ(s.command("GET,motor_gain"), "OK,GET,motor_gain,15.000") << stop;
    EXPECT_EQ(s.rig.motorModel().tau_ms, 800) << stop;
    MotorModel m;
    EXPECT_EQ(loadMotorRecord(s.hal, &m), RECORD_NONE) << stop << ": nothing written";
  }
}

TEST(RigTune, TheHostSilenceWatchdogEndsIt) {
  RigSim s;
  ASSERT_EQ(s.command("TUNE"), "OK,TUNE");
  s.run(4.0);  // no line from the host
  ASSERT_EQ(s.hal.events("FAULT").size(), 1u);
  EXPECT_EQ(split(s.hal.events("FAULT")[0])[3], "WATCHDOG");
  ASSERT_EQ(s.hal.events("TUNE_FAIL").size(), 1u);
  EXPECT_EQ(split(s.hal.events("TUNE_FAIL")[0])[3], "ABORTED");
  EXPECT_EQ(s.hal.duty, 0);
  // Within wdog_ms (2 s) + one control period of the last line.
  const std::string ev = s.hal.events("FAULT")[0];
  EXPECT_LE(atoi(split(ev)[1].c_str()), 1000 + 2000 + 25);
}

TEST(RigTune, AJammedRodFailsAsNoMotionAndIsNotWritten) {
  RigSim s;
  s.plant.blocked = true;
  ASSERT_EQ(s.command("SET,max_duty,80"), "OK,SET,max_duty,80");
  ASSERT_EQ(s.command("TUNE"), "OK,TUNE");
  const std::string ev = runTune(s);
  EXPECT_EQ(split(ev).at(2), "TUNE_FAIL");
  EXPECT_EQ(split(ev).at(3), "NO_MOTION");
  EXPECT_EQ(s.hal.duty, 0);
  MotorModel m;
  EXPECT_EQ(loadMotorRecord(s.hal, &m), RECORD_NONE);
}

TEST(RigTune, RefusedWhileAFaultIsLatchedOrTheRodTurns) {
  RigSim s;
  s.plant.blocked = true;
  ASSERT_EQ(s.command("SPEED,0.5"), "OK,SPEED,0.500");
  s.runUntil([&] { return s.rig.status().fault_latched; }, 10.0);
  ASSERT_TRUE(s.rig.status().fault_latched);
  EXPECT_EQ(s.command("TUNE"), "ERR,10,fault latched");
  EXPECT_EQ(s.command("CLEAR"), "OK,CLEAR");
  s.plant.blocked = false;
  ASSERT_EQ(s.command("SPEED,0.5"), "OK,SPEED,0.500");
  s.run(6.0, 0.2);
  EXPECT_EQ(s.command("TUNE"), "ERR,8,invalid state") << "the motor runs";
  ASSERT_EQ(s.command("SPEED,0"), "OK,SPEED,0.000");
  s.run(0.3, 0.1);
  EXPECT_EQ(s.command("TUNE"), "ERR,8,invalid state") << "the rod still coasts";
  s.run(8.0, 0.2);
  EXPECT_EQ(s.command("TUNE"), "OK,TUNE") << "at rest";
}

TEST(RigTune, StatusAndTelemetryShowTheTestsDuty) {
  RigSim s;
  ASSERT_EQ(s.command("TUNE"), "OK,TUNE");
  s.run(3.0, 0.2);
  std::vector<std::string> st = split(s.command("STATUS"));
  EXPECT_EQ(atoi(st.at(4).c_str()), s.hal.duty);
  EXPECT_NEAR(s.hal.duty, 30, 1);
}

TEST(RigTune, TheKeysDefaultsAreTheControllersDefaultModel) {
  Settings s;
  EXPECT_EQ(s.get(KEY_MOTOR_GAIN), kDefaultMotorModel.gain_umps_per_count);
  EXPECT_EQ(s.get(KEY_MOTOR_DEADBAND), kDefaultMotorModel.deadband_mcounts);
  EXPECT_EQ(s.get(KEY_MOTOR_TAU), kDefaultMotorModel.tau_ms);
}
