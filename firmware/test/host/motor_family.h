// The family of DC motors the speed controller must work on (issue 14; docs/firmware.md, "Motor
// family"): gain x0.5 .. x2 of plant.h's 15 mm/s per count, deadband 0 .. 40 counts, time
// constant 0.3 .. 2 s, each able to reach 1.5 m/s. Table-driven tests iterate kMotorFamily: the
// eight corners, the middle, plant.h's own motor and the sim:// / simavr default motor.
#ifndef BM_TEST_MOTOR_FAMILY_H
#define BM_TEST_MOTOR_FAMILY_H

#include <stddef.h>

#include "motor_model.h"

struct MotorParams {
  const char* name;
  double gain_mmps_per_duty;  // steady marker speed per duty count above the deadband
  double deadband_duty;       // duty counts lost to static friction
  double tau_s;               // time constant of the speed
};

static const MotorParams kMotorFamily[] = {
    {"weak-free-fast", 7.5, 0.0, 0.3},     {"weak-free-slow", 7.5, 0.0, 2.0},
    {"weak-sticky-fast", 7.5, 40.0, 0.3},  {"weak-sticky-slow", 7.5, 40.0, 2.0},
    {"strong-free-fast", 30.0, 0.0, 0.3},  {"strong-free-slow", 30.0, 0.0, 2.0},
    {"strong-sticky-fast", 30.0, 40.0, 0.3}, {"strong-sticky-slow", 30.0, 40.0, 2.0},
    {"middle", 15.0, 20.0, 1.0},
    {"plant.h", 15.0, 12.0, 0.8},
    // bmsim / sim:// defaults: vmax 5 m/s at 255, dead 3 % of full duty, tau 0.3 s.
    {"simavr", 5000.0 / (255.0 * 0.97), 0.03 * 255.0, 0.3},
};
static const size_t kMotorFamilySize = sizeof(kMotorFamily) / sizeof(kMotorFamily[0]);
// plant.h's own motor in the table.
static const size_t kPlantHMotor = 9;

// The motor's true model (what a perfect TUNE would store; the dead band in thousandths of a count).
inline bm::MotorModel identifiedModel(const MotorParams& m) {
  bm::MotorModel model;
  model.gain_umps_per_count = (int32_t)(m.gain_mmps_per_duty * 1000.0 + 0.5);
  model.deadband_mcounts = (int32_t)(m.deadband_duty * 1000.0 + 0.5);
  model.tau_ms = (uint16_t)(m.tau_s * 1000.0 + 0.5);
  return model;
}

#endif  // BM_TEST_MOTOR_FAMILY_H
