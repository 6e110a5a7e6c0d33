// Speed steps of the whole rig (tachometer, controller, stall rules) on a motor of the family,
// judged on the plant's TRUE speed: overshoot, the mean error from 8 s after the step on, the
// time it takes to settle, and any fault. Used by test_motor_family.cpp (the table of
// docs/firmware.md, "Motor family").
#ifndef BM_TEST_FAMILY_STEPS_H
#define BM_TEST_FAMILY_STEPS_H

#include <math.h>
#include <stdio.h>

#include <string>

#include "motor_family.h"
#include "rig_sim.h"

struct StepResult {
  double overshoot_pct = 0;  // beyond the new set speed, in the step's direction, % of it
  double error_mmps = 0;     // |mean true speed - set| from 8 s to 16 s after the step
  double settle_s = 0;       // after this the 1 s mean stays within the tolerance (-1: never)
  bool fault = false;        // any EVT,...,FAULT
};

// Issue 14's limits: overshoot <= 10 %, |mean - set| <= max(2 mm/s, 0.5 %).
inline double stepTolerance(double set_mmps) { return fmax(2.0, 0.005 * set_mmps); }

// Runs the sim 16 s after commanding `command` (a SPEED or DIR line) towards set_mmps from the
// current true speed.
inline StepResult runStep(RigSim& s, const std::string& command, double set_mmps) {
  const double from = s.plant.v_mmps;
  const bool up = set_mmps >= from || command[0] == 'D';
  const size_t faults_before = s.hal.events("FAULT").size();
  s.command(command);
  StepResult r;
  const int ms = 16000;
  const int mean_from = 8000;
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
  return r;
}

inline bool stepPasses(const StepResult& r, double set_mmps) {
  return r.overshoot_pct <= 10.0 && r.error_mmps <= stepTolerance(set_mmps) && !r.fault;
}

inline void setupFamilySim(RigSim& s, const MotorParams& m, bool identified) {
  s.plant = Plant(m);
  s.rig.setMotorModel(identified ? identifiedModel(m) : bm::kDefaultMotorModel);
}

#endif  // BM_TEST_FAMILY_STEPS_H
