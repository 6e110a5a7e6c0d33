// The motor + rod as the speed controller sees it: a first-order system whose steady marker speed
// is gain * (duty - deadband) above the deadband and which follows a duty change with time
// constant tau. TUNE identifies it (GET/SET keys motor_gain, motor_deadband, motor_tau_ms); the
// controller takes it with SpeedController::setMotorModel() and derives its feed-forward, its
// model of the rod's speed and the pace of its corrections from it. Integer fields only (no
// float library on the AVR); the unit is part of each name.
#ifndef BM_MOTOR_MODEL_H
#define BM_MOTOR_MODEL_H

#include <stdint.h>

namespace bm {

struct MotorModel {
  // Marker speed per duty count above the deadband, um/s (motor_gain in mm/s per count x 1000).
  int32_t gain_umps_per_count;
  // Duty (of 255) that static friction eats before the rod turns at all, in thousandths of a count
  // (motor_deadband in counts x 1000): whole counts were too coarse, a 7.65-count dead band stored
  // as 8 made 0.05 m/s from rest overshoot by 15 % on a 20 mm/s-per-count motor.
  int32_t deadband_mcounts;
  // Mechanical time constant of the rod's speed after a duty change, ms; 0 = not known (no TUNE
  // record): the controller then assumes the family's range, 0.3 .. 2 s.
  uint16_t tau_ms;
};

// Limits a model is clamped to by setMotorModel() (a typo must not make the loop divide by 0).
static const int32_t kMotorGainMinUmpsPerCount = 1000;     // 1 mm/s per count: 0.25 m/s at 255
static const int32_t kMotorGainMaxUmpsPerCount = 200000;   // 200 mm/s per count
static const int32_t kMotorDeadbandMaxMcounts = 200000L;  // 200 counts
static const uint16_t kMotorTauMinMs = 20;
static const uint16_t kMotorTauMaxMs = 10000;

// The model without a TUNE record: the family's highest gain, no deadband, time constant unknown
// (docs/firmware.md, "Motor family"). Every feed-forward derived from it is at most what any
// motor of the family needs, so the rod approaches each speed from below and the corrections do
// the rest, only slower.
static const MotorModel kDefaultMotorModel = {30000, 0, 0};

}  // namespace bm

#endif  // BM_MOTOR_MODEL_H
