#include "rig.h"

#include <gtest/gtest.h>
#include <stdio.h>
#include <stdlib.h>

#include <algorithm>

#include <string>
#include <vector>

#include "rig_sim.h"

using namespace bm;

namespace {

double field(const std::string& line, size_t i) { return atof(split(line)[i].c_str()); }

bool hasEvent(const RigSim& s, const std::string& name, const std::string& arg = "") {
  for (const std::string& e : s.hal.events(name))
    if (arg.empty() || (split(e).size() > 3 && split(e)[3] == arg)) return true;
  return false;
}

}  // namespace

TEST(Rig, BannerAtBoot) {
  FakeHal hal;
  Rig rig(hal);
  rig.begin(123);
  rig.poll(200);
  ASSERT_EQ(hal.lines.size(), 2u);
  EXPECT_EQ(hal.lines[0], "#BLURMETER," BM_FW_VERSION ",PROTO,3,SLOTS,20,RADIUS_MM,500");
  EXPECT_EQ(hal.lines[1], "#TUNE,NONE") << "an erased EEPROM: no record, the defaults";
  EXPECT_TRUE(hal.laser) << "the tachometer needs the laser";
  EXPECT_EQ(hal.duty, 0);
  EXPECT_FALSE(hal.focus);
}

TEST(Rig, IgnoresInputBeforeBegin) {
  FakeHal hal;
  Rig rig(hal);
  for (char c : std::string("PING\n")) rig.onByte(c, 0);
  rig.poll(0);
  EXPECT_TRUE(hal.lines.empty());
}

TEST(Rig, ReachesSpeedWithinToleranceAndReportsStable) {
  RigSim s;
  ASSERT_EQ(s.command("SPEED,1.2"), "OK,SPEED,1.200");
  ASSERT_TRUE(s.runUntil([&] { return s.rig.status().stable; }, 30.0));
  EXPECT_TRUE(hasEvent(s, "STABLE", "1"));
  // Once stable, the marker speed stays inside the paper's tolerance.
  double lo = 1e9, hi = 0;
  for (int i = 0; i < 300; ++i) {
    s.run(0.01, i % 50 == 0 ? 0.01 : 0.0);
    lo = fmin(lo, s.plant.v_mmps);
    hi = fmax(hi, s.plant.v_mmps);
  }
  EXPECT_GE(lo, 1190.0);
  EXPECT_LE(hi, 1210.0);
  std::string st = s.command("STATUS");
  EXPECT_NEAR(field(st, 3), 1.2, 0.010) << st;
  EXPECT_EQ(split(st)[6], "1") << st;
}

TEST(Rig, AutomaticShotTimedFromTheEdge) {
  RigSim s;
  s.command("SPEED,1");
  s.command("DELAY,12.5");
  s.command("FOCUS,100");
  size_t before = s.hal.lines.size();
  ASSERT_EQ(s.command("ARM"), "OK,ARM,1");
  ASSERT_GT(s.hal.lines.size(), before + 1);
  EXPECT_EQ(s.hal.lines[before], "OK,ARM,1") << "the reply precedes the events it causes";
  EXPECT_EQ(split(s.hal.lines[before + 1])[2], "TRIG");
  ASSERT_TRUE(s.runUntil([&] { return s.rig.status().shot_count == 1; }, 40.0));
  ASSERT_EQ(s.hal.shots.size(), 1u);
  // The shutter was scheduled exactly delay after one of the beam-break edges.
  uint32_t at = s.hal.shots[0].at_us;
  bool from_edge = false;
  for (uint32_t e : s.edges) from_edge |= (at - e) == 12500u;
  EXPECT_TRUE(from_edge);
  EXPECT_EQ(s.hal.shots[0].width_us, 100000u);
  std::vector<std::string> shot = s.hal.events("SHOT");
  ASSERT_EQ(shot.size(), 1u);
  std::vector<std::string> f = split(shot[0]);
  ASSERT_EQ(f.size(), 10u) << shot[0];
  EXPECT_EQ(f[3], "1");
  EXPECT_NEAR(atof(f[4].c_str()), 1.0, 0.010) << "measured speed at the shot";
  EXPECT_EQ(f[5], "1.000");
  EXPECT_EQ(f[6], "12.500");
  EXPECT_EQ(f[7], "12.500") << "actual delay = confirmed start - edge";
  EXPECT_EQ(f[8], "AUTO");
  // Protocol 2: the speed over the slot interval that ended at the shot's edge.
  const uint32_t edge = at - 12500u;
  const size_t k = (size_t)(std::find(s.edges.begin(), s.edges.end(), edge) - s.edges.begin());
  ASSERT_GT(k, 0u);
  const double slot = bm::kSlotArcNm * 1e-6 / ((edge - s.edges[k - 1]) * 1e-6) / 1000.0;
  EXPECT_NEAR(atof(f[9].c_str()), slot, 0.0015) << shot[0];
  s.run(0.5);
  EXPECT_EQ(s.rig.status().trigger, TRIG_IDLE);
  EXPECT_FALSE(s.hal.focus);
}

TEST(Rig, ShotsAreTakenByTheBeamInterrupt) {
  RigSim s;
  s.command("SPEED,1");
  s.command("DELAY,0");
  s.command("FOCUS,100");
  s.command("SET,shots,2");
  s.command("ARM");
  ASSERT_TRUE(s.runUntil([&] { return s.rig.status().shot_count == 2; }, 40.0));
  ASSERT_EQ(s.isr_shots.size(), 2u) << "both shots scheduled by the INT1 path";
  ASSERT_EQ(s.hal.shots.size(), 2u) << "and by nothing else";
  for (size_t i = 0; i < 2; ++i) EXPECT_EQ(s.hal.shots[i].at_us, s.isr_shots[i]) << "delay 0";
  std::vector<std::string> shot = s.hal.events("SHOT");
  ASSERT_EQ(shot.size(), 2u);
  EXPECT_EQ(split(shot[0])[6], "0.000");
  EXPECT_EQ(split(shot[0])[7], "0.000") << "fired at the edge itself";
}

TEST(Rig, ShotFallsBackToTheLoopWithoutTheInterrupt) {
  RigSim s;
  s.glue_isr = false;  // e.g. the edge came before the glue was armed
  s.command("SPEED,1");
  s.command("DELAY,12.5");
  s.command("ARM");
  ASSERT_TRUE(s.runUntil([&] { return s.rig.status().shot_count == 1; }, 40.0));
  ASSERT_EQ(s.hal.shots.size(), 1u);
  bool from_edge = false;
  for (uint32_t e : s.edges) from_edge |= (s.hal.shots[0].at_us - e) == 12500u;
  EXPECT_TRUE(from_edge);
}

// Glitch pulses of 200 us at every phase of a slot period, while the rig waits for the edge: the
// width rule rejects them (at 10 % the glitch falls into a real beam break and only shortens it),
// so they never time the shot, never change the measured speed and never break the stability.
TEST(Rig, GlitchesAtAnyPhaseNeitherTimeTheShotNorChangeTheSpeed) {
  for (double phase : {0.10, 0.40, 0.60, 0.80, 0.95}) {
    RigSim s, twin;  // the twin sees no glitch
    for (RigSim* r : {&s, &twin}) {
      r->command("SPEED,1");
      r->command("DELAY,5");
      r->command("FOCUS,0");
      r->command("SET,hold_n,5");
      r->command("SET,wdog_ms,0");  // the twin is not fed
      r->command("ARM");
    }
    // In 1 ms steps: the state comes ~7 ms after an edge (once the beam break has proved not to be
    // a glitch), and the 10 % phase is only 16 ms after it.
    for (int i = 0; i < 40000 && s.rig.status().trigger != TRIG_WAIT_EDGE; ++i)
      s.run(0.001, i % 500 == 0 ? 0.001 : 0.0);
    ASSERT_EQ(s.rig.status().trigger, TRIG_WAIT_EDGE);
    while (twin.now_us != s.now_us) twin.run(0.001);
    const uint32_t last = s.edges.back();
    const uint32_t period = last - s.edges[s.edges.size() - 2];
    const uint32_t glitch = last + (uint32_t)(phase * period);
    ASSERT_GT((int32_t)(glitch - s.now_us), 0) << phase;
    while ((int32_t)(s.now_us + 1000 - glitch) < 0) {
      s.run(0.001);
      twin.run(0.001);
    }
    s.glitch(glitch, 200);
    for (int i = 0; i < 2000 && s.rig.status().shot_count == 0; ++i) {
      s.run(0.001);
      twin.run(0.001);
    }
    ASSERT_EQ(s.rig.status().shot_count, 1u) << phase;
    for (int i = 0; i < 20; ++i) {  // both have confirmed the edge the shot came from
      s.run(0.001);
      twin.run(0.001);
    }
    ASSERT_EQ(s.hal.shots.size(), 1u) << phase;
    ASSERT_EQ(s.isr_shots.size(), 1u) << phase;
    EXPECT_TRUE(std::find(s.edges.begin(), s.edges.end(), s.isr_shots[0]) != s.edges.end())
        << phase << ": timed from a real edge";
    EXPECT_EQ(s.hal.shots[0].at_us, s.isr_shots[0] + 5000u) << phase;
    EXPECT_EQ(s.rig.status().measured_mmps, twin.rig.status().measured_mmps) << phase;
    EXPECT_EQ(s.hal.duty, twin.hal.duty) << phase;
    EXPECT_TRUE(s.hal.events("STABLE").size() == 1u) << phase << ": stability never broke";
    EXPECT_TRUE(s.hal.events("FAULT").empty()) << phase;
  }
}

// With a delay shorter than a glitch the shutter opens before the glitch can be told from an
// edge: the image is then flagged, not passed off as a good one.
TEST(Rig, AShotTimedFromAGlitchIsFlagged) {
  RigSim s;
  s.command("SPEED,1");
  s.command("FOCUS,0");
  s.command("SET,hold_n,5");
  s.command("ARM");
  ASSERT_TRUE(s.runUntil([&] { return s.rig.status().trigger == TRIG_WAIT_EDGE; }, 40.0));
  const uint32_t last = s.edges.back();
  const uint32_t glitch = last + (uint32_t)(0.8 * (last - s.edges[s.edges.size() - 2]));
  while ((int32_t)(s.now_us + 1000 - glitch) < 0) s.run(0.001);
  s.glitch(glitch, 200);
  ASSERT_TRUE(s.runUntil([&] { return s.rig.status().shot_count == 1; }, 1.0));
  EXPECT_EQ(s.isr_shots.at(0), glitch) << "delay 0: the shutter opened at the glitch";
  ASSERT_TRUE(hasEvent(s, "FAULT", "GLITCH_SHOT"));
}

namespace {

// Three automatic shots from boot; returns every line the rig sent.
std::vector<std::string> threeShots(uint32_t start_us, uint32_t* first_shot_us,
                                    uint32_t* last_shot_us) {
  RigSim s(start_us);
  s.command("SPEED,1.5");
  s.command("SET,shots,3");
  s.command("DELAY,5");
  s.command("ARM");
  s.runUntil([&] { return s.rig.status().shot_count == 3; }, 60.0);
  if (s.fired.size() == 3) {
    *first_shot_us = s.fired.front() - start_us;
    *last_shot_us = s.fired.back() - start_us;
  }
  return s.hal.lines;
}

}  // namespace

TEST(Rig, ShotSequenceIsInvariantUnderMicrosWrap) {
  uint32_t first = 0, last = 0;
  std::vector<std::string> plain = threeShots(1000000u, &first, &last);
  ASSERT_GT(last, first);
  auto is_shot = [](const std::string& l) { return l.find(",SHOT,") != std::string::npos; };
  ASSERT_EQ(std::count_if(plain.begin(), plain.end(), is_shot), 3);
  // Same run with micros() wrapping between the first and the last shot.
  uint32_t start = 0u - (first + (last - first) / 2u);
  uint32_t f2 = 0, l2 = 0;
  std::vector<std::string> wrapped = threeShots(start, &f2, &l2);
  EXPECT_EQ(wrapped, plain);
  EXPECT_EQ(f2, first);
  EXPECT_EQ(l2, last);
}

TEST(Rig, WatchdogRampsDownFastWhenTheHostFallsSilent) {
  for (const char* speed : {"1", "3"}) {
    RigSim s;
    s.command(std::string("SPEED,") + speed);
    s.run(1.9);
    EXPECT_FALSE(hasEvent(s, "FAULT", "WATCHDOG"));
    const uint32_t last_line = s.now_us - 1900000u;
    while (!hasEvent(s, "FAULT", "WATCHDOG")) s.run(0.001);
    EXPECT_NEAR((double)(s.now_us - last_line), 2.0e6, 2000.0);
    EXPECT_EQ(s.rig.status().target_mmps, 0);
    EXPECT_GT(s.hal.duty + s.rig.status().setpoint_mmps, 0) << "ramps down, not an emergency stop";
    // Off within wdog_ms + 0.5 s from any speed (the normal 0.5 m/s per s ramp took 2-6 s).
    while (s.hal.duty != 0 && s.now_us - last_line < 3000000u) s.run(0.001);
    EXPECT_EQ(s.hal.duty, 0) << speed;
    EXPECT_LE(s.now_us - last_line, 2500000u) << speed;
    s.run(5.0);
    EXPECT_EQ(s.hal.events("FAULT").size(), 1u) << "reported once";
    EXPECT_EQ(s.hal.duty, 0);
    EXPECT_FALSE(s.rig.status().fault_latched) << "not latched: a new SPEED restarts";
    EXPECT_EQ(s.command("SPEED,1"), "OK,SPEED,1.000");
    EXPECT_EQ(s.command("GET,ramp"), "OK,GET,ramp,0.500") << "the normal ramp is back";
  }
}

TEST(Rig, AnyLineFeedsTheWatchdog) {
  RigSim s;
  s.command("SPEED,1");
  for (int i = 0; i < 10; ++i) {
    s.run(1.5);
    s.send(i % 2 ? "PING\n" : "GARBAGE\n");
  }
  EXPECT_FALSE(hasEvent(s, "FAULT"));
  EXPECT_EQ(s.rig.status().target_mmps, 1000);
}

TEST(Rig, WatchdogIdleWhileStopped) {
  RigSim s;
  s.run(10.0);
  EXPECT_TRUE(s.hal.events("FAULT").empty());
}

TEST(Rig, StallCutsTheMotorAndLatches) {
  RigSim s;
  s.plant.blocked = true;
  s.command("SPEED,1");
  ASSERT_TRUE(s.runUntil([&] { return hasEvent(s, "FAULT", "STALL"); }, 10.0));
  EXPECT_EQ(s.hal.duty, 0) << "motor off at once";
  EXPECT_TRUE(s.rig.status().fault_latched);
  EXPECT_EQ(s.rig.status().last_fault, FAULT_STALL);
  EXPECT_EQ(s.command("SPEED,1"), "ERR,10,fault latched");
  EXPECT_EQ(s.command("DIR,CCW"), "ERR,10,fault latched");
  EXPECT_EQ(s.command("ARM"), "ERR,10,fault latched");
  EXPECT_EQ(s.command("1,5,0,1"), "ERR,10,fault latched");
  EXPECT_EQ(s.command("SPEED,0"), "OK,SPEED,0.000") << "stopping is always allowed";
  EXPECT_EQ(split(s.command("STATUS"))[10], "STALL");
  EXPECT_EQ(s.command("CLEAR"), "OK,CLEAR");
  EXPECT_EQ(split(s.command("STATUS"))[10], "NONE");
  s.plant.blocked = false;
  EXPECT_EQ(s.command("SPEED,1"), "OK,SPEED,1.000");
  s.run(8.0, 0.5);
  EXPECT_EQ(s.hal.events("FAULT").size(), 1u) << "a turning rod does not stall";
}

TEST(Rig, StallNeedsTheConfiguredTime) {
  RigSim s;
  s.plant.blocked = true;
  s.command("SET,stall_ms,5000");
  s.command("SPEED,1");
  s.run(4.0, 0.5);
  EXPECT_FALSE(hasEvent(s, "FAULT", "STALL"));
  s.run(3.0, 0.5);
  EXPECT_TRUE(hasEvent(s, "FAULT", "STALL"));
}

TEST(Rig, OverspeedCutsTheMotorAndLatches) {
  RigSim s;
  s.command("SET,overspeed,1");
  s.command("SET,ramp,0");
  s.command("SPEED,1.5");
  ASSERT_TRUE(s.runUntil([&] { return hasEvent(s, "FAULT", "OVERSPEED"); }, 10.0));
  EXPECT_EQ(s.hal.duty, 0);
  EXPECT_TRUE(s.rig.status().fault_latched);
  EXPECT_EQ(s.rig.status().target_mmps, 0);
}

TEST(Rig, ButtonShortPressArmsAndLongPressStops) {
  RigSim s;
  s.command("SPEED,1");
  s.run(0.1);
  // A bouncing press: the level settles only after the bounces.
  for (int i = 0; i < 5; ++i) {
    s.rig.onButton(i % 2 == 0, s.now_us);
    s.run(0.003);
  }
  s.rig.onButton(true, s.now_us);
  s.run(0.2);
  EXPECT_EQ(s.rig.status().trigger, TRIG_IDLE) << "acts on release";
  s.rig.onButton(false, s.now_us);
  s.run(0.05);
  EXPECT_TRUE(hasEvent(s, "BUTTON", "SHORT"));
  EXPECT_EQ(s.hal.events("BUTTON").size(), 1u) << "bounces are not presses";
  EXPECT_NE(s.rig.status().trigger, TRIG_IDLE) << "short press in IDLE = ARM";

  s.rig.onButton(true, s.now_us);
  s.run(1.4);
  EXPECT_FALSE(hasEvent(s, "BUTTON", "LONG"));
  s.run(0.2);
  EXPECT_TRUE(hasEvent(s, "BUTTON", "LONG")) << "acts at 1.5 s without waiting for release";
  EXPECT_EQ(s.rig.status().target_mmps, 0);
  EXPECT_EQ(s.rig.status().trigger, TRIG_IDLE);
  s.rig.onButton(false, s.now_us);
  s.run(0.1);
  EXPECT_EQ(s.hal.events("BUTTON").size(), 2u) << "the release of a long press is not a short one";
}

TEST(Rig, ButtonWhileArmedFiresManually) {
  RigSim s;
  s.command("SPEED,1");
  s.command("SET,stable_to_ms,0");
  s.command("ARM");
  s.run(0.5);
  ASSERT_NE(s.rig.status().trigger, TRIG_IDLE);
  s.rig.onButton(true, s.now_us);
  s.run(0.1);
  s.rig.onButton(false, s.now_us);
  ASSERT_TRUE(s.runUntil([&] { return s.rig.status().shot_count == 1; }, 5.0));
  std::vector<std::string> shot = s.hal.events("SHOT");
  ASSERT_EQ(shot.size(), 1u);
  EXPECT_EQ(split(shot[0])[8], "MANUAL");
}

TEST(Rig, ManualShotReportsDelayZeroNotTheSetting) {
  // A manual shot is timed from the end of the focus lead, not from a beam edge: its delay field
  // is 0.000 (docs/protocol.md section 11), whatever delay_ms says.
  RigSim s;
  ASSERT_EQ(s.command("DELAY,12.5"), "OK,DELAY,12.500");
  ASSERT_EQ(s.command("FIRE"), "OK,FIRE");
  ASSERT_TRUE(s.runUntil([&] { return s.rig.status().shot_count == 1; }, 2.0));
  std::vector<std::string> f = split(s.hal.events("SHOT").at(0));
  EXPECT_EQ(f[6], "0.000");
  EXPECT_EQ(f[7], "0.000") << "the glue fired it on time";
  EXPECT_EQ(f[8], "MANUAL");
}

TEST(Rig, ButtonIgnoredWithoutSpeed) {
  RigSim s;
  s.rig.onButton(true, s.now_us);
  s.run(0.1);
  s.rig.onButton(false, s.now_us);
  s.run(0.1);
  EXPECT_TRUE(hasEvent(s, "BUTTON", "SHORT"));
  EXPECT_EQ(s.rig.status().trigger, TRIG_IDLE);
}

TEST(Rig, ManualFireWithoutMotor) {
  RigSim s;
  s.command("FOCUS,50");
  ASSERT_EQ(s.command("FIRE"), "OK,FIRE");
  s.run(0.049);
  EXPECT_TRUE(s.hal.shots.empty());
  s.run(0.01);
  ASSERT_EQ(s.hal.shots.size(), 1u);
  s.run(0.5);
  EXPECT_EQ(s.rig.status().shot_count, 1u);
  EXPECT_EQ(s.rig.status().trigger, TRIG_IDLE);
}

TEST(Rig, MissingGlueConfirmationFaults) {
  RigSim s;
  s.glue_fires_shutter = false;
  s.command("FOCUS,0");
  s.command("FIRE");
  s.run(0.3);
  EXPECT_TRUE(hasEvent(s, "FAULT", "NO_SHUTTER"));
  EXPECT_EQ(s.rig.status().trigger, TRIG_IDLE);
  EXPECT_FALSE(s.hal.shutter_pending);
}

TEST(Rig, StableTimeoutFaultsAndAborts) {
  RigSim s;
  s.plant.gain_mmps_per_duty = 3.0;  // too weak to reach the target
  s.command("SPEED,2");
  s.command("SET,stable_to_ms,3000");
  s.command("SET,stall_ms,0");
  s.command("ARM");
  s.run(3.5, 0.5);
  EXPECT_TRUE(hasEvent(s, "FAULT", "STABLE_TIMEOUT"));
  EXPECT_EQ(s.rig.status().trigger, TRIG_IDLE);
}

TEST(Rig, TelemetryAtTheConfiguredRate) {
  RigSim s;
  s.command("SPEED,1");
  s.command("SET,tel_ms,100");
  s.hal.clear();
  s.run(1.0);
  int tel = 0;
  for (const std::string& l : s.hal.lines) {
    if (l.compare(0, 4, "TEL,") != 0) continue;
    ++tel;
    std::vector<std::string> f = split(l);
    ASSERT_EQ(f.size(), 9u) << l;
    EXPECT_EQ(f[2], "1.000");
    EXPECT_TRUE(f[6] == "CW" || f[6] == "CCW");
  }
  EXPECT_NEAR(tel, 10, 1);
  s.command("SET,tel_ms,0");
  s.hal.clear();
  s.run(1.0);
  for (const std::string& l : s.hal.lines) EXPECT_NE(l.compare(0, 4, "TEL,"), 0);
}

TEST(Rig, BeamEventsOnRequest) {
  RigSim s;
  s.command("SPEED,1");
  s.run(3.0, 0.5);
  EXPECT_TRUE(s.hal.events("BEAM").empty());
  s.command("SET,beam_evt,1");
  size_t edges = s.edges.size();
  s.run(1.0, 0.5);
  EXPECT_EQ(s.hal.events("BEAM").size(), s.edges.size() - edges);
}

TEST(Rig, DirectionChangeStopsBeforeReversing) {
  RigSim s;
  s.command("SPEED,1");
  s.run(8.0, 0.5);
  ASSERT_FALSE(s.hal.ccw);
  s.command("DIR,CCW");
  bool flipped_while_driving = false;
  bool prev = s.hal.ccw;
  for (int i = 0; i < 2000; ++i) {
    s.run(0.01, i % 50 == 0 ? 0.01 : 0.0);
    if (s.hal.ccw != prev && s.hal.duty != 0 && s.plant.v_mmps > 100) flipped_while_driving = true;
    prev = s.hal.ccw;
  }
  EXPECT_FALSE(flipped_while_driving);
  EXPECT_TRUE(s.hal.ccw);
  EXPECT_NEAR(s.plant.v_mmps, 1000, 10);
}

TEST(Rig, LegacyPulseRateDrivesTheRig) {
  RigSim s;
  ASSERT_EQ(s.command("0,5,10,0"), "OK,CSV,0.000,5.000,10.000,1.571");
  s.run(15.0, 0.5);
  EXPECT_NEAR(s.plant.v_mmps, 1571, 10);
}

TEST(Rig, HaltIsImmediateStopRamps) {
  RigSim s;
  s.command("SPEED,1");
  s.run(5.0, 0.5);
  s.command("STOP");
  s.run(0.1);
  EXPECT_GT(s.hal.duty + s.rig.status().setpoint_mmps, 0);
  s.command("SPEED,1");
  s.run(3.0, 0.5);
  s.command("HALT");
  EXPECT_EQ(s.hal.duty, 0);
  EXPECT_EQ(s.rig.status().setpoint_mmps, 0);
}

TEST(Rig, UptimeInEventsSurvivesMicrosWrap) {
  RigSim s(0xFFFFFFFFu - 500000u);
  s.run(1.0);
  s.command("SET,tel_ms,1000");
  s.run(1.1);
  std::vector<std::string> tel;
  for (const std::string& l : s.hal.lines)
    if (l.compare(0, 4, "TEL,") == 0) tel.push_back(l);
  ASSERT_FALSE(tel.empty());
  EXPECT_NEAR(field(tel.back(), 1), 2001, 1) << "milliseconds since boot, not micros()/1000";
}

// The rig's millisecond clock (uptime, the millis() of the protocol) wraps after 49.7 days; the
// host-silence watchdog and the telemetry period compare it by unsigned differences only.
TEST(Rig, WatchdogAndTelemetryAcrossTheMillisecondWrap) {
  RigSim s;
  // Idle polls in 33-minute steps until the uptime is 1.5 s short of the wrap (micros() wraps
  // ~1000 times on the way, too).
  const uint64_t target_ms = (1ull << 32) - 1500u;
  for (int guard = 0; guard < 3000 && s.rig.status().uptime_ms != target_ms; ++guard) {
    uint64_t left_us = (target_ms - s.rig.status().uptime_ms) * 1000u;
    s.now_us += (uint32_t)(left_us > 2000000000u ? 2000000000u : left_us);
    s.rig.poll(s.now_us);
  }
  ASSERT_EQ(s.rig.status().uptime_ms, target_ms);
  EXPECT_TRUE(s.hal.events("FAULT").empty()) << "idle: no watchdog";
  s.command("SET,tel_ms,500");
  s.command("SPEED,1");
  s.hal.clear();
  s.run(1.9);  // the uptime wraps 1.5 s in
  EXPECT_LT(s.rig.status().uptime_ms, 1000u) << "wrapped";
  EXPECT_TRUE(s.hal.events("FAULT").empty()) << "1.9 s of silence is within the 2 s timeout";
  int tel = 0;
  for (const std::string& l : s.hal.lines) tel += l.compare(0, 4, "TEL,") == 0;
  EXPECT_NEAR(tel, 4, 1) << "telemetry keeps its period through the wrap";
  s.run(0.2);
  EXPECT_TRUE(hasEvent(s, "FAULT", "WATCHDOG")) << "and 2.1 s is beyond it";
  EXPECT_EQ(s.rig.status().target_mmps, 0);
}

// ---- stops that stop ----------------------------------------------------------------------------

// A jam is seen from the beam transitions the commanded speed implies, not from the duty: within
// 2.5 s at 0.05 m/s (one slot every 3.1 s; the rule needed duty >= stall_duty and took 17.9 s),
// and also when max_duty is below stall_duty (never detected before).
TEST(Rig, StallIsSeenFromMissingBeamTransitionsAtAnySpeed) {
  struct Case {
    const char* speed;
    const char* max_duty;
  };
  for (const Case& c : {Case{"0.05", "255"}, Case{"0.5", "50"}, Case{"2", "255"}}) {
    RigSim s;
    s.command(std::string("SET,max_duty,") + c.max_duty);
    s.command(std::string("SPEED,") + c.speed);
    s.run(40.0, 0.5);
    ASSERT_TRUE(s.hal.events("FAULT").empty()) << c.speed << ": a turning rod does not stall";
    ASSERT_GT(s.falls.size(), 5u);
    s.plant.blocked = true;
    const uint32_t jammed = s.now_us;
    ASSERT_TRUE(s.runUntil([&] { return hasEvent(s, "FAULT", "STALL"); }, 5.0)) << c.speed;
    EXPECT_LE(s.now_us - jammed, 2500000u) << c.speed;
    EXPECT_EQ(s.hal.duty, 0) << c.speed;
    EXPECT_TRUE(s.rig.status().fault_latched) << c.speed;
  }
}

TEST(Rig, StoppingTheSpeedOrReversingAbortsAnArmedShot) {
  for (const char* stop : {"SPEED,0", "SET,speed,0", "0,5,0,0", "DIR,CCW"}) {
    RigSim s;
    s.command("SPEED,1");
    s.command("SET,stable_to_ms,0");  // it would otherwise wait for ever
    s.command("SET,hold_ms,600000");
    ASSERT_EQ(s.command("ARM"), "OK,ARM,1");
    s.run(3.0, 0.5);
    ASSERT_EQ(s.rig.status().trigger, TRIG_WAIT_STABLE) << stop;
    ASSERT_TRUE(s.hal.focus);
    const size_t before = s.hal.lines.size();
    ASSERT_EQ(s.command(stop).compare(0, 3, "OK,"), 0) << stop;
    EXPECT_EQ(s.rig.status().trigger, TRIG_IDLE) << stop;
    EXPECT_FALSE(s.hal.focus) << stop;
    ASSERT_GT(s.hal.lines.size(), before + 1);
    EXPECT_EQ(s.hal.lines[before].compare(0, 3, "OK,"), 0) << "the reply comes first";
    EXPECT_EQ(s.hal.lines[before + 1].substr(s.hal.lines[before + 1].find(",TRIG")), ",TRIG,IDLE");
  }
  RigSim s;  // the same direction again is no reversal
  s.command("SPEED,1");
  s.command("ARM");
  s.run(1.0, 0.5);
  s.command("DIR,CW");
  EXPECT_NE(s.rig.status().trigger, TRIG_IDLE);
}

TEST(Rig, HaltAndStallDropStableAtOnce) {
  for (int stall = 0; stall < 2; ++stall) {
    RigSim s;
    s.command("SPEED,1");
    s.command("SET,tel_ms,20");
    ASSERT_TRUE(s.runUntil([&] { return s.rig.status().stable; }, 40.0));
    if (stall) {
      s.plant.blocked = true;
      ASSERT_TRUE(s.runUntil([&] { return hasEvent(s, "FAULT", "STALL"); }, 3.0));
      EXPECT_FALSE(s.rig.status().stable);
    } else {
      ASSERT_EQ(s.command("HALT"), "OK,HALT");
      EXPECT_FALSE(s.rig.status().stable);
      EXPECT_TRUE(hasEvent(s, "STABLE", "0"));
    }
    s.hal.clear();
    s.run(3.0, 0.5);
    for (const std::string& l : s.hal.lines) {
      if (l.compare(0, 4, "TEL,") == 0) {
        EXPECT_EQ(split(l)[7], "0") << l;
      }
    }
  }
}

TEST(Rig, ClearAfterOverspeedDoesNotRelatchWhileTheRodCoastsDown) {
  RigSim s;
  s.command("SET,overspeed,1");
  s.command("SET,ramp,0");
  s.command("SPEED,1.5");
  ASSERT_TRUE(s.runUntil([&] { return hasEvent(s, "FAULT", "OVERSPEED"); }, 10.0));
  ASSERT_EQ(s.command("CLEAR"), "OK,CLEAR");
  ASSERT_GT(s.plant.v_mmps, 1000) << "still above the limit";
  s.run(3.0, 0.5);
  EXPECT_EQ(s.hal.events("FAULT").size(), 1u);
  EXPECT_FALSE(s.rig.status().fault_latched);
  EXPECT_EQ(s.command("SPEED,0.5"), "OK,SPEED,0.500");
}

// Issue 14: a jam at 0.05 m/s whose last beam transition was a fall took 8.3-9.1 s to report (the
// 3 s tachometer timeout cleared the slot period the stall rule judges by, 3.14 s at that speed).
// At every phase of the slot and every speed of the table it is FAULT,STALL within 2.5 s, with
// the motor off.
TEST(Rig, JamAtAnyPhaseOfTheSlotStallsWithin2500Ms) {
  for (int speed : {50, 100, 200, 1000}) {
    for (double phase : {0.02, 0.15, 0.29, 0.31, 0.5, 0.69, 0.85, 0.98}) {
      RigSim s;
      char cmd[32];
      snprintf(cmd, sizeof cmd, "SPEED,%d.%03d", speed / 1000, speed % 1000);
      s.command("SET,wdog_ms,0");
      s.command(cmd);
      s.run(20.0, 0.5);
      const size_t n = s.edges.size();
      ASSERT_GE(n, 3u) << speed;
      while (s.edges.size() == n) s.run(0.001, 0.0);
      const double period_s = bm::kSlotArcNm * 1e-6 / speed;
      s.run(phase * period_s, 0.5);
      ASSERT_TRUE(s.hal.events("FAULT").empty()) << speed << " " << phase;
      s.plant.blocked = true;
      const uint32_t jammed = s.now_us;
      for (int i = 0; i < 300 && !hasEvent(s, "FAULT", "STALL"); ++i) s.run(0.01, i % 50 == 0 ? 0.01 : 0);
      ASSERT_TRUE(hasEvent(s, "FAULT", "STALL")) << speed << " " << phase;
      EXPECT_LE(s.now_us - jammed, 2500000u) << speed << " mm/s, jammed at " << phase;
      EXPECT_EQ(s.hal.duty, 0);
    }
  }
}

// From rest the rod may not turn yet because static friction is larger than the model says (no
// TUNE record, a 40-count gear motor): the duty then climbs slowly and that is no fault; a jam is
// the duty at stall_duty for stall_ms without a transition (docs/firmware.md, "Stall").
TEST(Rig, FromRestNotMovingYetIsNoStallButAJamIs) {
  RigSim s;
  s.plant = Plant(kMotorFamily[7]);  // strong-sticky-slow: 40 counts, 30 mm/s per count, 2 s
  s.rig.setMotorModel(bm::kDefaultMotorModel);
  s.command("SPEED,0.1");
  s.run(30.0, 0.5);
  EXPECT_EQ(s.plant.v_mmps, 0.0) << "still below its static friction";
  EXPECT_TRUE(s.hal.events("FAULT").empty());
  s.run(120.0, 0.5);
  EXPECT_GT(s.falls.size(), 3u) << "broke loose";
  EXPECT_TRUE(s.hal.events("FAULT").empty());
  // The same from rest against a hand: the duty climbs to stall_duty (60), then 2 s later STALL.
  RigSim j;
  j.plant.blocked = true;
  j.command("SPEED,1");
  uint32_t high_since = 0;
  for (int i = 0; i < 6000 && !hasEvent(j, "FAULT", "STALL"); ++i) {
    j.run(0.01, i % 50 == 0 ? 0.01 : 0);
    if (high_since == 0 && j.hal.duty >= 60) high_since = j.now_us;
  }
  ASSERT_TRUE(hasEvent(j, "FAULT", "STALL"));
  ASSERT_NE(high_since, 0u);
  EXPECT_NEAR((j.now_us - high_since) * 1e-6, 2.0, 0.05);
  EXPECT_EQ(j.hal.duty, 0);
}
