// Speed steps of the whole rig (tachometer, controller, stall rules) on a motor of the family,
// judged on the plant's TRUE speed: overshoot, the mean error from 8 s after the step on, the
// time it takes to settle, and any fault. Used by test_motor_family.cpp (the table of
// docs/firmware.md, "Motor family").
#ifndef BM_TEST_FAMILY_STEPS_H
#define BM_TEST_FAMILY_STEPS_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include <string>
#include <vector>

#include "motor_family.h"
#include "rig_sim.h"

struct StepResult {
  double overshoot_pct = 0;  // beyond the new set speed, in the step's direction, % of it
  double error_mmps = 0;     // |mean true speed - set| over the last 8 s (8 s to 16 s after the step)
  double settle_s = 0;       // after this the 1 s mean stays within the tolerance (-1: never)
  bool fault = false;        // any EVT,...,FAULT
};

// Issue 14's limits: overshoot <= 10 %, |mean - set| <= max(2 mm/s, 0.5 %).
inline double stepTolerance(double set_mmps) { return fmax(2.0, 0.005 * set_mmps); }

// Runs the sim total_s (16 s) after commanding `command` (a SPEED or DIR line) towards set_mmps
// from the current true speed; the error is the mean over the last 8 s.
inline StepResult runStep(RigSim& s, const std::string& command, double set_mmps, int total_s = 16) {
  const double from = s.plant.v_mmps;
  const bool up = set_mmps >= from || command[0] == 'D';
  const size_t faults_before = s.hal.events("FAULT").size();
  s.command(command);
  StepResult r;
  const int ms = total_s * 1000;
  const int mean_from = ms - 8000;
  double sum = 0, peak = 0, window = 0;
  double last_out = 0;
  double hist[1000] = {0};
  for (int i = 0; i < ms; ++i) {
    s.run(0.001, i % 500 == 0 ? 0.001 : 0.0);
    const double v = s.plant.v_mmps;
    const double beyond = up ? v - set_mmps : set_mmps - v;
    // A reversal passes through zero: "beyond" only counts once the rod turns the new way.
    const bool old_way = command[0] == 'D' && (s.plant.vel_mmps < 0) != s.rig.status().target_ccw;
    if (beyond > peak && !old_way) peak = beyond;
    if (i >= mean_from) sum += v;
    window += v - hist[i % 1000];
    hist[i % 1000] = v;
    if (i >= 999 && fabs(window / 1000.0 - set_mmps) > stepTolerance(set_mmps)) last_out = (i + 1) * 1e-3;
  }
  r.overshoot_pct = 100.0 * peak / set_mmps;
  r.error_mmps = fabs(sum / (ms - mean_from) - set_mmps);
  r.settle_s = last_out >= ms * 1e-3 - 0.0015 ? -1.0 : last_out;
  r.fault = s.hal.events("FAULT").size() != faults_before;
  if (r.fault && getenv("BM_DEBUG_FAULT")) printf("DEBUG %s\n", s.hal.events("FAULT").back().c_str());
  return r;
}

inline bool stepPasses(const StepResult& r, double set_mmps) {
  return r.overshoot_pct <= 10.0 && r.error_mmps <= stepTolerance(set_mmps) && !r.fault;
}

inline void setupFamilySim(RigSim& s, const MotorParams& m, bool identified) {
  s.plant = Plant(m);
  s.rig.setMotorModel(identified ? identifiedModel(m) : bm::kDefaultMotorModel);
}

// One TUNE of motor m through the rig, as a lab does once (the firmware's own identification,
// not the plant's true parameters); returns the TUNED event ("" if it failed) and leaves the
// EEPROM it wrote in *eeprom.
inline std::string tuneOnce(const MotorParams& m, std::vector<uint8_t>* eeprom) {
  RigSim s;
  s.plant = Plant(m);
  s.rig.setMotorModel(bm::kDefaultMotorModel);
  if (s.command("TUNE") != "OK,TUNE") return "";
  for (int i = 0; i < 350 && s.hal.events("TUNED").empty() && s.hal.events("TUNE_FAIL").empty(); ++i)
    s.run(0.1, 0.05);
  *eeprom = s.hal.eeprom;
  return s.hal.events("TUNED").empty() ? "" : s.hal.events("TUNED").back();
}

// The rig booted with that EEPROM (#TUNE,OK: the model TUNE learned), on motor m at rest.
inline void setupTunedSim(RigSim& s, const MotorParams& m, const std::vector<uint8_t>& eeprom) {
  s.plant = Plant(m);
  s.hal.eeprom = eeprom;
  s.rig.begin(s.now_us);
  s.rig.poll(s.now_us);
  s.hal.clear();
}

#endif  // BM_TEST_FAMILY_STEPS_H
