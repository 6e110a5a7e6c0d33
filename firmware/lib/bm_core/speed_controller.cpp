#include "speed_controller.h"

#include "config.h"
#include "defaults.h"

namespace bm {

namespace {
// The motor is only reversed once the rod has (almost) stopped: driving against a spinning rod
// would brake it through the H-bridge and the supply.
const int32_t kReverseBelowMmps = 100;
}  // namespace

SpeedController::SpeedController() {
  gains_.kp_milli = DEFAULT_KP_MILLI;
  gains_.ki_milli = DEFAULT_KI_MILLI;
  gains_.ff_gain_milli = DEFAULT_FF_GAIN_MILLI;
  gains_.ff_offset_milli = DEFAULT_FF_OFFSET_MILLI;
  gains_.ramp_mmps_per_s = DEFAULT_RAMP_MMPS_PER_S;
  gains_.max_speed_mmps = DEFAULT_MAX_SPEED_MMPS;
  gains_.max_duty = DEFAULT_MAX_DUTY;
  target_mmps_ = 0;
  target_ccw_ = false;
  ccw_ = false;
  stopNow();
}

void SpeedController::setGains(const ControllerGains& g) {
  gains_ = g;
  if (gains_.max_speed_mmps > MAX_SPEED_MMPS) gains_.max_speed_mmps = MAX_SPEED_MMPS;
  if (gains_.max_speed_mmps < 0) gains_.max_speed_mmps = 0;
  if (target_mmps_ > gains_.max_speed_mmps) target_mmps_ = gains_.max_speed_mmps;
}

void SpeedController::setTarget(int32_t mmps, bool ccw) {
  if (mmps < 0) mmps = 0;
  if (mmps > gains_.max_speed_mmps) mmps = gains_.max_speed_mmps;
  target_mmps_ = mmps;
  target_ccw_ = ccw;
}

void SpeedController::stopNow() {
  target_mmps_ = 0;
  setpoint_mmps_ = 0.0f;
  integ_ = 0.0f;
  dither_ = 0.0f;
  duty_ = 0;
}

bool SpeedController::onTarget() const {
  return ccw_ == target_ccw_ && setpoint_mmps_ == (float)target_mmps_;
}

uint8_t SpeedController::update(int32_t measured_mmps, uint32_t dt_us) {
  const float dt_s = (float)dt_us * 1e-6f;

  // 1. Setpoint ramp. A direction change first ramps to zero, reverses once stopped, then ramps up.
  bool reversing = ccw_ != target_ccw_;
  float goal = reversing ? 0.0f : (float)target_mmps_;
  if (gains_.ramp_mmps_per_s <= 0) {
    setpoint_mmps_ = goal;
  } else {
    float step = (float)gains_.ramp_mmps_per_s * dt_s;
    if (setpoint_mmps_ < goal) {
      setpoint_mmps_ = (goal - setpoint_mmps_ <= step) ? goal : setpoint_mmps_ + step;
    } else if (setpoint_mmps_ > goal) {
      setpoint_mmps_ = (setpoint_mmps_ - goal <= step) ? goal : setpoint_mmps_ - step;
    }
  }
  if (reversing && setpoint_mmps_ <= 0.0f && measured_mmps < kReverseBelowMmps) {
    ccw_ = target_ccw_;
  }

  // 2. Zero setpoint: motor off at once, nothing left in the integrator for the next start.
  if (setpoint_mmps_ <= 0.0f) {
    setpoint_mmps_ = 0.0f;
    integ_ = 0.0f;
    dither_ = 0.0f;
    duty_ = 0;
    return 0;
  }

  // 3. Feed-forward + PI with conditional integration (anti-windup).
  const float max_duty = (float)gains_.max_duty;
  const float err_mps = (setpoint_mmps_ - (float)measured_mmps) * 1e-3f;
  const float ff = (float)gains_.ff_gain_milli * 1e-3f * setpoint_mmps_ * 1e-3f +
                   (float)gains_.ff_offset_milli * 1e-3f;
  const float p = (float)gains_.kp_milli * 1e-3f * err_mps;
  const float di = (float)gains_.ki_milli * 1e-3f * err_mps * dt_s;
  const float unsat = ff + p + integ_;
  // Integrate only when that does not push an output that is already saturated further out.
  if (!((unsat >= max_duty && di > 0.0f) || (unsat <= 0.0f && di < 0.0f))) integ_ += di;
  // The feed-forward carries the bulk of the duty; the integrator only trims it.
  const float integ_max = max_duty * 0.5f;
  if (integ_ > integ_max) integ_ = integ_max;
  if (integ_ < -integ_max) integ_ = -integ_max;

  float u = ff + p + integ_;
  if (u >= max_duty) {
    duty_ = gains_.max_duty;
    dither_ = 0.0f;
  } else if (u <= 0.0f) {
    duty_ = 0;
    dither_ = 0.0f;
  } else {
    // 8-bit PWM is coarse (one count ~ 0.02 m/s on a typical rig): carry the fraction to the next
    // period so the average duty, which the rod's inertia integrates, is exact.
    float v = u + dither_;
    uint16_t d = (uint16_t)v;
    if (d > gains_.max_duty) d = gains_.max_duty;
    dither_ = v - (float)d;
    if (dither_ > 1.0f) dither_ = 1.0f;
    duty_ = (uint8_t)d;
  }
  return duty_;
}

}  // namespace bm
