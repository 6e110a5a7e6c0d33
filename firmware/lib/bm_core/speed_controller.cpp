#include "speed_controller.h"

#include "config.h"
#include "defaults.h"

namespace bm {

namespace {

// The motor is only reversed once the rod has (almost) stopped: driving against a spinning rod
// would brake it through the H-bridge and the supply.
const int32_t kReverseBelowMmps = 100;
// Below this speed the PI gains are scaled down in proportion: the loop only learns the speed once
// per slot (every 0.8 s at 0.2 m/s), and a lag that long with full gains overshoots.
const int32_t kFullGainMmps = 1500;
// The PI loop compares the measurement with the setpoint passed through this lag (ms), roughly the
// rod's time constant plus half a slot period: the speed a rod fed the feed-forward would have by
// now. Against the raw setpoint, the lag of every ramp (and at low speed a slot reading that is
// up to a period old) looks like an error, and pushing on it overshot 0.2 -> 0.5 m/s.
const int32_t kReferenceLagMs = 450;

// a * b / 1000 without overflow for |a| <= kMaxGainMilli and |b| <= 2e6.
int32_t mulMilli(int32_t a, int32_t b) { return (a / 1000) * b + (a % 1000) * b / 1000; }

int32_t clampI(int32_t v, int32_t lo, int32_t hi) { return v < lo ? lo : (v > hi ? hi : v); }

}  // namespace

SpeedController::SpeedController() {
  gains_.kp_milli = DEFAULT_KP_MILLI;
  gains_.ki_milli = DEFAULT_KI_MILLI;
  gains_.ff_gain_milli = DEFAULT_FF_GAIN_MILLI;
  gains_.ff_offset_milli = DEFAULT_FF_OFFSET_MILLI;
  gains_.ramp_mmps_per_s = DEFAULT_RAMP_MMPS_PER_S;
  gains_.max_speed_mmps = DEFAULT_MAX_SPEED_MMPS;
  gains_.max_duty = DEFAULT_MAX_DUTY;
  model_ = kDefaultMotorModel;
  target_mmps_ = 0;
  target_ccw_ = false;
  ccw_ = false;
  safe_stop_ = false;
  stopNow();
}

void SpeedController::setGains(const ControllerGains& g) {
  gains_ = g;
  gains_.kp_milli = clampI(gains_.kp_milli, 0, kMaxGainMilli);
  gains_.ki_milli = clampI(gains_.ki_milli, 0, kMaxGainMilli);
  gains_.ff_gain_milli = clampI(gains_.ff_gain_milli, 0, kMaxGainMilli);
  gains_.ff_offset_milli = clampI(gains_.ff_offset_milli, 0, (int32_t)PWM_MAX * 1000L);
  gains_.ramp_mmps_per_s = clampI(gains_.ramp_mmps_per_s, 0, 100000L);
  gains_.max_speed_mmps = clampI(gains_.max_speed_mmps, 0, MAX_SPEED_MMPS);
  if (target_mmps_ > gains_.max_speed_mmps) target_mmps_ = gains_.max_speed_mmps;
}

void SpeedController::setMotorModel(const MotorModel& m) {
  model_ = m;
  model_.gain_umps_per_count =
      clampI(m.gain_umps_per_count, kMotorGainMinUmpsPerCount, kMotorGainMaxUmpsPerCount);
  if (model_.deadband_counts > kMotorDeadbandMaxCounts) model_.deadband_counts = kMotorDeadbandMaxCounts;
  model_.tau_ms = (uint16_t)clampI(m.tau_ms, kMotorTauMinMs, kMotorTauMaxMs);
}

void SpeedController::setTarget(int32_t mmps, bool ccw) {
  target_mmps_ = clampI(mmps, 0, gains_.max_speed_mmps);
  target_ccw_ = ccw;
  if (target_mmps_ > 0) safe_stop_ = false;
}

void SpeedController::safeStop() {
  target_mmps_ = 0;
  safe_stop_ = true;
}

void SpeedController::stopNow() {
  target_mmps_ = 0;
  setpoint_umps_ = 0;
  reference_umps_ = 0;
  integ_udty_ = 0;
  dither_mdty_ = 0;
  duty_ = 0;
  safe_stop_ = false;
}

bool SpeedController::onTarget() const {
  return ccw_ == target_ccw_ && setpoint_umps_ == target_mmps_ * 1000L;
}

uint8_t SpeedController::update(int32_t measured_mmps, uint32_t dt_us, bool measured_valid) {
  // Longer gaps are the caller's business; capping keeps every product below in range.
  if (dt_us > 80000UL) dt_us = 80000UL;
  const int32_t dt_10us = (int32_t)(dt_us / 10u);

  // 1. Setpoint ramp. A direction change first ramps to zero, reverses once stopped, then ramps up.
  const bool reversing = ccw_ != target_ccw_;
  const int32_t goal = reversing ? 0 : target_mmps_ * 1000L;
  int32_t ramp = gains_.ramp_mmps_per_s;
  if (safe_stop_ && ramp > 0 && ramp < SAFE_STOP_RAMP_MMPS_PER_S) ramp = SAFE_STOP_RAMP_MMPS_PER_S;
  if (ramp <= 0) {
    setpoint_umps_ = goal;
  } else {
    // mm/s per s * s -> um/s: ramp * dt_us / 1000, done in 10 us units to stay in 32 bits.
    const int32_t step = ramp * dt_10us / 100;
    if (setpoint_umps_ < goal) {
      setpoint_umps_ = (goal - setpoint_umps_ <= step) ? goal : setpoint_umps_ + step;
    } else if (setpoint_umps_ > goal) {
      setpoint_umps_ = (setpoint_umps_ - goal <= step) ? goal : setpoint_umps_ - step;
    }
  }
  if (reversing && setpoint_umps_ <= 0 && measured_mmps < kReverseBelowMmps) ccw_ = target_ccw_;

  // 2. Zero setpoint: motor off at once, nothing left in the integrator for the next start.
  if (setpoint_umps_ <= 0) {
    setpoint_umps_ = 0;
    reference_umps_ = 0;
    if (target_mmps_ == 0) safe_stop_ = false;
    integ_udty_ = 0;
    dither_mdty_ = 0;
    duty_ = 0;
    return 0;
  }

  // 3. Feed-forward + PI with conditional integration (anti-windup), in milli-duty.
  const int32_t max_mdty = (int32_t)gains_.max_duty * 1000L;
  const int32_t sp_mmps = setpoint_umps_ / 1000;
  // First-order lag; |diff| / 100 <= 5e4 and dt_10us <= 8000 keep the product below 2^31, and the
  // step is at most dt / lag = 1/5 of diff. Within 1 mm/s the reference joins the setpoint.
  const int32_t diff = setpoint_umps_ - reference_umps_;
  if (diff > -1000 && diff < 1000) {
    reference_umps_ = setpoint_umps_;
  } else {
    reference_umps_ += diff / 100 * dt_10us / kReferenceLagMs;
  }
  const int32_t ref_mmps = reference_umps_ / 1000;
  int32_t err = measured_valid ? clampI(ref_mmps - measured_mmps, -100000L, 100000L) : 0;
  // (Not on a rod measured at rest: there is no lag to fear.) |err| <= 1e5: no overflow.
  if (sp_mmps < kFullGainMmps && measured_mmps > 0) err = err * sp_mmps / kFullGainMmps;
  const bool ramping = setpoint_umps_ != target_mmps_ * 1000L || ccw_ != target_ccw_;
  const int32_t ff = mulMilli(gains_.ff_gain_milli, sp_mmps) + gains_.ff_offset_milli;
  const int32_t p = mulMilli(gains_.kp_milli, err);
  // ki * err in milli-duty per s, times dt: micro-duty = rate * dt_us / 1000.
  const int32_t rate = mulMilli(gains_.ki_milli,
                                clampI(err, -kIntegralErrorClipMmps, kIntegralErrorClipMmps));
  const int32_t di = rate / 100 * dt_10us + (rate % 100) * dt_10us / 100;
  const int32_t unsat = ff + p + integ_udty_ / 1000;
  // Integrate only on target (while the setpoint ramps, the measurement lags it by up to a slot
  // period and the integral of that lag is pure overshoot; the feed-forward follows the ramp), and
  // not when that would push an output that is already saturated further out.
  if (!ramping && !((unsat >= max_mdty && di > 0) || (unsat <= 0 && di < 0))) integ_udty_ += di;
  // The feed-forward carries the bulk of the duty; the integrator only trims it.
  const int32_t integ_max = max_mdty / 2 * 1000L;
  integ_udty_ = clampI(integ_udty_, -integ_max, integ_max);

  const int32_t u = ff + p + integ_udty_ / 1000;
  if (u >= max_mdty) {
    duty_ = gains_.max_duty;
    dither_mdty_ = 0;
  } else if (u <= 0) {
    duty_ = 0;
    dither_mdty_ = 0;
  } else {
    // 8-bit PWM is coarse (one count ~ 0.02 m/s on a typical rig): carry the fraction to the next
    // period so the average duty, which the rod's inertia integrates, is exact.
    const int32_t v = u + dither_mdty_;
    int32_t d = v / 1000;
    if (d > gains_.max_duty) d = gains_.max_duty;
    dither_mdty_ = clampI(v - d * 1000L, 0, 1000);
    duty_ = (uint8_t)d;
  }
  return duty_;
}

}  // namespace bm
