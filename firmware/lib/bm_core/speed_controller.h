// Closed-loop PI speed controller with feed-forward, anti-windup, setpoint ramp, speed and duty
// clamps, and direction changes through zero. Runs once per control period. Integer arithmetic
// only (no float library on the AVR): duty is carried in thousandths (milli-duty) and the
// integrator in millionths of a duty count.
#ifndef BM_SPEED_CONTROLLER_H
#define BM_SPEED_CONTROLLER_H

#include <stdint.h>

#include "motor_model.h"

namespace bm {

// Gains are limited to 0 .. kMaxGainMilli so the 32-bit products cannot overflow.
static const int32_t kMaxGainMilli = 1000000L;  // 1000 duty per m/s
// The integrator sees the error clipped to this (mm/s); beyond it the loop is saturated anyway.
static const int32_t kIntegralErrorClipMmps = 2000;

struct ControllerGains {
  int32_t kp_milli;         // duty per m/s of error, x1000
  int32_t ki_milli;         // duty per (m/s * s) of integrated error, x1000
  int32_t ff_gain_milli;    // duty per m/s of setpoint, x1000
  int32_t ff_offset_milli;  // duty added whenever the setpoint is above zero, x1000
  int32_t ramp_mmps_per_s;  // setpoint slew limit (mm/s per s); 0 = no ramp (step)
  int32_t max_speed_mmps;   // targets are clamped to this
  uint8_t max_duty;         // output clamp
};

class SpeedController {
 public:
  SpeedController();
  void setGains(const ControllerGains& g);
  const ControllerGains& gains() const { return gains_; }
  // The identified motor (TUNE's record, or kDefaultMotorModel); clamped to motor_model.h's limits.
  // Takes effect at the next update() without a jolt.
  void setMotorModel(const MotorModel& m);
  const MotorModel& motorModel() const { return model_; }
  // Requested final speed (mm/s, >= 0, clamped to max_speed) and direction. A direction change
  // while moving ramps the setpoint to zero first, then reverses.
  void setTarget(int32_t mmps, bool ccw);
  // One control step: dt_us since the previous step, measured speed (mm/s). Returns the duty.
  // measured_valid false (no slot period measured yet: starting from rest) runs on the
  // feed-forward alone: a speed of 0 that only means "no slot has passed yet" would wind the
  // integrator up and kick the proportional term (0 -> 0.2 m/s overshot by 197 %).
  uint8_t update(int32_t measured_mmps, uint32_t dt_us, bool measured_valid = true);
  // Immediate motor off: setpoint, target, integrator and duty to zero (direction kept).
  void stopNow();
  // Target 0, ramped down at least at SAFE_STOP_RAMP_MMPS_PER_S (the host-silence watchdog): fast,
  // but not the jolt of stopNow(). A later non-zero target ends it.
  void safeStop();
  bool safeStopping() const { return safe_stop_; }

  int32_t targetMmps() const { return target_mmps_; }
  bool targetCcw() const { return target_ccw_; }
  // Ramped setpoint the loop is currently tracking (mm/s) and the direction being driven.
  int32_t setpointMmps() const { return (setpoint_umps_ + 500) / 1000; }
  bool ccw() const { return ccw_; }
  uint8_t duty() const { return duty_; }
  // True when the setpoint has reached the target in the target's direction.
  bool onTarget() const;
  // Integrator contribution in duty counts (for tests and diagnostics).
  float integratorDuty() const { return (float)integ_udty_ * 1e-6f; }

 private:
  ControllerGains gains_;
  MotorModel model_;
  int32_t setpoint_umps_;  // ramped setpoint, um/s
  int32_t reference_umps_; // setpoint through kReferenceLagMs: what the PI loop compares with
  int32_t integ_udty_;     // integrator contribution, millionths of a duty count
  int32_t dither_mdty_;    // fractional duty carried to the next period (error diffusion)
  int32_t target_mmps_;
  bool target_ccw_;
  bool ccw_;
  bool safe_stop_;
  uint8_t duty_;
};

}  // namespace bm

#endif  // BM_SPEED_CONTROLLER_H
