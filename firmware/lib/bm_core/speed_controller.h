// Speed controller built on a model of the motor (motor_model.h): feed-forward through the
// inverted model, an internal model of the rod's speed that predicts what the tachometer should
// see over each slot, and a correction learned from what it did see (a disturbance observer);
// setpoint ramp, speed and duty clamps, direction changes through zero, a bounded search for the
// breakaway duty when the rod does not turn. Runs once per control period. Integer arithmetic only
// (no float library on the AVR): duty in thousandths (milli-duty), speeds in um/s.
#ifndef BM_SPEED_CONTROLLER_H
#define BM_SPEED_CONTROLLER_H

#include <stdint.h>

#include "motor_model.h"

namespace bm {

// Gains are limited to 0 .. kMaxGainMilli so the 32-bit products cannot overflow.
static const int32_t kMaxGainMilli = 1000000L;  // 1000 duty per m/s

// The host-settable part (GET/SET keys ramp, max_speed, max_duty). Protocol 1's kp, ki, ff_gain
// and ff_offset (a PI loop with a fixed feed-forward) are still stored by Settings for old hosts
// and have no effect: the motor model replaces them (docs/protocol.md §12).
struct ControllerGains {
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
  // A beam break the tachometer accepted: period_us is the slot period it ends, 0 if it only
  // restarts the measurement (the first edge, or one after the tachometer's timeout);
  // after_step_us is its time minus that of the last update() (negative: before it), so the
  // modelled travel is cut at the edge and not at a control step (20 ms is 13 % of a slot at
  // 1 m/s).
  void onSlot(uint32_t period_us, int32_t after_step_us);
  // One control step, every CONTROL_PERIOD_MS exactly (the model's clock; the rig keeps the steps
  // on that grid); measured_mmps is only used to decide when a reversing rod has (almost)
  // stopped. Returns the duty.
  uint8_t update(int32_t measured_mmps);
  // The rod turns at mmps (in the driven direction) though this controller did not drive it: TUNE
  // ran the motor open loop and left the rod coasting. The model starts from there, so a SPEED
  // straight after TUNE steers the coasting rod instead of pushing it as if from rest (it then
  // learned the coasting rod as a surplus, braked it below the dead band and faulted STALL);
  // onSlot(0, last beam break - now) then counts the travel since the last beam break.
  void setRodSpeed(int32_t mmps) { learn_umps_ = mmps * 1000L; }
  // Immediate motor off: setpoint, target, correction and duty to zero (direction kept).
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
  // The rod's speed the model predicts, with the learned correction (mm/s, in the driven
  // direction): what the stall rule expects the tachometer to show.
  int32_t expectedMmps() const { return (learn_umps_ + corr_umps_) / 1000; }
  // Learned correction (um/s): measured minus modelled speed (for tests and diagnostics).
  int32_t correctionUmps() const { return corr_umps_; }
  // True while the rod turns less than the model says and the duty is being raised to find out
  // (the breakaway search): the rod is "not moving yet", not jammed.
  bool searching() const { return searching_; }

 private:
  ControllerGains gains_;
  MotorModel model_;
  int32_t setpoint_umps_;  // ramped setpoint, um/s
  int32_t corr_umps_;      // learned correction: true minus modelled speed
  int32_t corr_at_mmps_;   // target the correction was learned at
  int32_t dist_nm_;        // predicted travel since the last beam break
  int32_t exp_nm_;         // the same with the correction: the travel expected
  uint16_t steer_tau_ms_;  // time constant the model is steered with
  uint16_t learn_tau_ms_;  // time constant of the prediction the slots are compared with
  uint16_t learn_k_;       // its step per control period, 1/10000
  int32_t learn_umps_;     // that prediction: the rod's speed (driven direction; negative =
                           // still turning back)
  int32_t u_mdty_;         // mean duty applied since the last update(), milli-duty
  int32_t dither_mdty_;    // fractional duty carried to the next period (error diffusion)
  int32_t target_mmps_;
  bool target_ccw_;
  bool ccw_;
  bool safe_stop_;
  bool searching_;
  bool settled_slot_;      // the prediction stayed settled since the last beam break
  uint8_t duty_;
};

}  // namespace bm

#endif  // BM_SPEED_CONTROLLER_H
