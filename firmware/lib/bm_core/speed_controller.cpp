#include "speed_controller.h"

#include "config.h"
#include "defaults.h"
#include "tachometer.h"

namespace bm {

namespace {

// The motor is only reversed once the rod has (almost) stopped: driving against a spinning rod
// would brake it through the H-bridge and the supply.
const int32_t kReverseBelowMmps = 100;
// Travel the corrected model may run ahead of the last beam break (per mille of a slot) before the
// rod counts as slower than modelled and the breakaway search raises the duty.
const int32_t kSearchAfterPermille = 1250;


// For a model whose time constant is not known (ms): it is steered with the family's shortest and
// predicted with a longer one (bench, without a record: predicting with the family's longest,
// 2 s, the family overshot by at most 6 % but the harness motor needed 36 s to settle at 0.5 m/s;
// with 1 s: 17.7 % and 19 s; with 0.5 s: 29 %).
const uint16_t kMotorTauMinFamilyMs = 300;
const uint16_t kUnknownLearnTauMs = 1000;
// Modelled travel is counted up to this (8 slots; int32 nm).
const int32_t kTravelCapNm = 8 * (int32_t)kSlotArcNm;
// tau / steering lag: the model is steered to the wanted speed in a quarter of its time constant.
const int32_t kSteerGain = 4;

// a * b / 1000 without overflow for |a| <= 5e7 and |b| <= 2e6 (the remainder term truncates).
__attribute__((noinline)) int32_t mulMilli(int32_t a, int32_t b) { return (a / 1000) * b + (a % 1000) * b / 1000; }

__attribute__((noinline)) int32_t clampI(int32_t v, int32_t lo, int32_t hi) { return v < lo ? lo : (v > hi ? hi : v); }

int32_t absI(int32_t v) { return v < 0 ? -v : v; }

// A first-order lag over one control period: v moves towards `to` by k / 10000.
int32_t follow(int32_t v, int32_t to, int32_t k) {
  const int32_t d = to - v;
  return v + (d / 10000) * k + (d % 10000) * k / 10000;
}

// 1 - exp(-CONTROL_PERIOD_MS / tau) in 1/10000, as dt / (tau + dt / 2) (within 0.03 % for tau
// >= 0.3 s; Euler's dt / tau decayed the model 0.5 % faster than the rod over a 2 s coast: 2.5 mm/s
// learned as an error at 0.5 m/s).
uint16_t lagStep(uint16_t tau_ms) {
  return (uint16_t)(CONTROL_PERIOD_MS * 10000L / (tau_ms + CONTROL_PERIOD_MS / 2));
}

}  // namespace

SpeedController::SpeedController() {
  gains_.ramp_mmps_per_s = DEFAULT_RAMP_MMPS_PER_S;
  gains_.max_speed_mmps = DEFAULT_MAX_SPEED_MMPS;
  gains_.max_duty = DEFAULT_MAX_DUTY;
  setMotorModel(kDefaultMotorModel);
  target_mmps_ = 0;
  target_ccw_ = false;
  ccw_ = false;
  learn_umps_ = 0;
  corr_at_mmps_ = 0;
  stopNow();
}

void SpeedController::setGains(const ControllerGains& g) {
  gains_ = g;
  gains_.ramp_mmps_per_s = clampI(gains_.ramp_mmps_per_s, 0, 100000L);
  gains_.max_speed_mmps = clampI(gains_.max_speed_mmps, 0, MAX_SPEED_MMPS);
  if (target_mmps_ > gains_.max_speed_mmps) target_mmps_ = gains_.max_speed_mmps;
}

void SpeedController::setMotorModel(const MotorModel& m) {
  model_ = m;
  model_.gain_umps_per_count =
      clampI(m.gain_umps_per_count, kMotorGainMinUmpsPerCount, kMotorGainMaxUmpsPerCount);
  model_.deadband_mcounts = clampI(m.deadband_mcounts, 0, kMotorDeadbandMaxMcounts);
  if (m.tau_ms != 0) model_.tau_ms = (uint16_t)clampI(m.tau_ms, kMotorTauMinMs, kMotorTauMaxMs);
  // Time constant unknown (no TUNE record): the model is steered with the family's shortest, so
  // it never asks for more push than any motor takes, but what the tachometer should see is
  // predicted with a longer one (kUnknownLearnTauMs), and a surplus is only learned from a slot
  // through which that prediction was settled. Steered and predicted with 0.3 s, a tau = 2 s rod's
  // spin-up lag was learned as a missing speed and it overshot 1 m/s by 38 %; learning a surplus
  // at once, a tau = 0.3 s rod's spin-up slowed it to 0.035 m/s at 0.05 m/s.
  steer_tau_ms_ = m.tau_ms != 0 ? model_.tau_ms : kMotorTauMinFamilyMs;
  learn_tau_ms_ = m.tau_ms != 0 ? model_.tau_ms : kUnknownLearnTauMs;
  learn_k_ = lagStep(learn_tau_ms_);
}

void SpeedController::setTarget(int32_t mmps, bool ccw) {
  target_mmps_ = clampI(mmps, 0, gains_.max_speed_mmps);
  target_ccw_ = ccw;
  if (target_mmps_ > 0) safe_stop_ = false;
  // From rest, a correction learned at a higher speed is scaled down with the speed: with a model
  // gain at or above the motor's (the default model's is the family's highest) that keeps the
  // first duty at or below what the new speed needs. Kept as it is it restarted 1 m/s -> 0.05 m/s
  // on a weak, sticky motor at 0.76 m/s. While turning it is kept: then a step down settles from
  // above and a step up from below, both without overshoot.
  if (setpoint_umps_ == 0 && target_mmps_ > 0 && target_mmps_ < corr_at_mmps_) {
    corr_umps_ = corr_umps_ / 100 * target_mmps_ / corr_at_mmps_ * 100;
    corr_at_mmps_ = target_mmps_;
  }
}

void SpeedController::safeStop() {
  target_mmps_ = 0;
  safe_stop_ = true;
}

void SpeedController::stopNow() {
  target_mmps_ = 0;
  setpoint_umps_ = 0;
  // A correction pushed up against a jam must not greet the next start (HALT, STALL).
  corr_umps_ = 0;
  dist_nm_ = 0;
  exp_nm_ = 0;
  dither_mdty_ = 0;
  u_mdty_ = 0;
  duty_ = 0;
  safe_stop_ = false;
  searching_ = false;
  settled_slot_ = false;
}

bool SpeedController::onTarget() const {
  return ccw_ == target_ccw_ && setpoint_umps_ == target_mmps_ * 1000L;
}

void SpeedController::onSlot(uint32_t period_us, int32_t after_step_us) {
  // The predicted travel is cut at the edge, not at the last control step (or, after TUNE, at
  // TUNE's last beam break, up to a slot at 0.16 m/s before; 1 s at 1.5 m/s is < 2^31 nm).
  after_step_us = clampI(after_step_us, -1000000L, 80000L);
  const int32_t part = absI(learn_umps_) / 1000 * after_step_us;
  const bool lost = dist_nm_ >= kTravelCapNm;
  dist_nm_ += part;
  if (period_us != 0 && setpoint_umps_ > 0 && target_mmps_ > 0) {
    // Measured minus predicted mean speed over the slot, (arc - predicted travel) / period: nm per
    // ms is um/s. A prediction that ran far ahead (a rod breaking loose after a long search) is
    // not known over the slot any more: its speed now stands in for its mean.
    // nm * 100 / (10 us) is um/s; in 10 us steps, because with a large correction (a weak motor
    // without a record) the predicted travel is 4 slots per slot, and 1 ms steps left a 5 mm/s
    // bias at 1 m/s.
    const int32_t p10 = (int32_t)(period_us / 10u);  // 100 .. 6e6: the tachometer's bounds
    const int32_t diff = (int32_t)kSlotArcNm - (lost ? 0 : dist_nm_);
    const int32_t e = diff / p10 * 100 + diff % p10 * 100 / p10 - (lost ? learn_umps_ : 0);
    const int32_t p_ms = p10 / 100;
    // A slot much longer than the rod's time constant measures the steady error cleanly and is
    // taken nearly whole; short ones are averaged over about one time constant.
    const int32_t w = p_ms * 1000L / (p_ms + (int32_t)learn_tau_ms_);
    // Without a known time constant the prediction is slow, so a rod still accelerating is rarely
    // behind it: a deficit is learned at once, a surplus only from a slot all through which the
    // prediction was settled.
    if (model_.tau_ms != 0 || settled_slot_ || e < corr_umps_) corr_umps_ += mulMilli(e - corr_umps_, w);
    corr_at_mmps_ = setpoint_umps_ / 1000;
  }
  dist_nm_ = -part;
  // (With the learned correction: a rising edge is confirmed up to a beam break's width late,
  // 0.1 s at 0.05 m/s, and counting that at the uncorrected model's 1.25 m/s on a 40-count rod
  // without a record started the breakaway search in every slot: +10 % at 0.05 m/s.)
  exp_nm_ = -(absI(learn_umps_ + corr_umps_) / 1000 * after_step_us);
  settled_slot_ = true;
  searching_ = false;
}

uint8_t SpeedController::update(int32_t measured_mmps) {
  const int32_t gain = model_.gain_umps_per_count;
  const int32_t dead = model_.deadband_mcounts;

  // 1. The model over the period that just ended, driven by the duty that was applied in it (with
  // the new duty instead it led the rod by a period, and the slot of a 0.2 -> 0.05 m/s step
  // learned a 1.8 mm/s error that was not there): the rod's speed follows gain * (duty - deadband)
  // with the time constant (a motor that is off coasts down the same way). Travel since the last
  // beam break, predicted and expected with the correction (um/s * 20 ms / 1000 = nm * 20).
  const int32_t drive = u_mdty_ > dead ? mulMilli(gain, u_mdty_ - dead) : 0;
  learn_umps_ = follow(learn_umps_, drive, learn_k_);
  // Without a known time constant a slot is only learned from if the prediction stayed settled
  // all through it: within 1/16 (and 2 mm/s) of the steady speed of the duty.
  if (absI(drive - learn_umps_) > drive / 16 + 2000) settled_slot_ = false;
  dist_nm_ = clampI(dist_nm_ + absI(learn_umps_) * CONTROL_PERIOD_MS, -kTravelCapNm, kTravelCapNm);
  if (target_mmps_ > 0) {
    exp_nm_ = clampI(exp_nm_ + absI(learn_umps_ + corr_umps_) * CONTROL_PERIOD_MS, -kTravelCapNm, kTravelCapNm);
  }

  // 2. Setpoint ramp. A direction change first ramps to zero, reverses once stopped, then ramps up.
  const bool reversing = ccw_ != target_ccw_;
  const int32_t goal = reversing ? 0 : target_mmps_ * 1000L;
  int32_t ramp = gains_.ramp_mmps_per_s;
  if (safe_stop_ && ramp > 0 && ramp < SAFE_STOP_RAMP_MMPS_PER_S) ramp = SAFE_STOP_RAMP_MMPS_PER_S;
  // mm/s per s over one period: um/s.
  const int32_t step = ramp > 0 ? ramp * CONTROL_PERIOD_MS : 0x7fffffffL;
  setpoint_umps_ += clampI(goal - setpoint_umps_, -step, step);
  // What the rod's inertia needs to follow the ramp in the coming period: tau times the slope the
  // setpoint will have (applying the full tau * ramp in the period that reached the goal overshot
  // 0.05 m/s by 14 % on the tau = 0.3 s motors).
  const int32_t boost = ramp > 0 ? clampI(goal - setpoint_umps_, -step, step) / CONTROL_PERIOD_MS * steer_tau_ms_ : 0;
  if (reversing && setpoint_umps_ <= 0 && measured_mmps < kReverseBelowMmps) {
    ccw_ = target_ccw_;
    // The rod still turns the old way: in the new direction that is a negative speed.
    learn_umps_ = -learn_umps_;
  }

  int32_t u = 0;  // mean duty, milli-duty
  const int32_t max_mdty = (int32_t)gains_.max_duty * 1000L;
  if (setpoint_umps_ <= 0) {
    // 3. Zero setpoint: motor off at once. The correction is kept for the next start.
    setpoint_umps_ = 0;
    if (target_mmps_ == 0) safe_stop_ = false;
    searching_ = false;
  } else {
    // 4. Breakaway search: the corrected model has run well past the next beam break and none came,
    // so the rod turns slower than modelled (from rest: static friction above the model's
    // deadband). The correction then falls at a pace that lets the speed overshoot by at most a
    // quarter when the rod breaks loose a full slot before it can be seen: the commanded speed
    // climbs at (1.25 v)^2 / (2 arc) = 5 v^2 um/s per s (v in mm/s), times a safety half, and at
    // most 0.3 v per time constant (a rod that lags its drive by tau is still accelerating when
    // it is first seen: at 2.5 v^2 alone a tau = 2 s, 40-count rod was pushed to 1.86 m/s on its
    // way to 1 m/s). Without a record, the 40-count corners reach 0.05 m/s after 110-190 s
    // (peak +6 %), bench/step_response.py --no-record.
    const int32_t sp_mmps = setpoint_umps_ / 1000;
    searching_ = exp_nm_ > (int32_t)(kSlotArcNm / 1000u) * kSearchAfterPermille;
    if (searching_) {
      int32_t pace = sp_mmps * sp_mmps / 400;
      const int32_t lag_pace = sp_mmps * 300 / (int32_t)learn_tau_ms_;
      if (lag_pace < pace) pace = lag_pace;
      corr_umps_ -= pace * CONTROL_PERIOD_MS;
    }
    // Anti-windup: the correction may not ask for more than the duty range can give.
    const int32_t want_max = mulMilli(gain, max_mdty - dead);
    if (setpoint_umps_ - corr_umps_ > want_max) corr_umps_ = setpoint_umps_ - want_max;
    // 5. Feed-forward through the inverted model. The model is steered to the speed wanted less
    // the learned correction within a quarter of its time constant (plus tau * slope while the
    // setpoint ramps): the duty that takes the modelled rod there, saturated, so a step down coasts
    // with the motor off until the model is there and then holds. With the static duty instead a
    // tau = 2 s rod crept the last 0.3 m/s of a 1 -> 0.1 m/s step and was 2.5 mm/s off 8 s after
    // it. Only the noise-free model is fed back, never the tachometer: a rod slower than its model
    // (the default model's tau is the family's shortest) gets less push, never more. Below the
    // deadband the inversion continues linearly (a motor whose deadband is smaller than the
    // model's needs a duty below it), never below 0.
    const int32_t aim = setpoint_umps_ - corr_umps_;
    int32_t want = aim + boost;
    if (model_.tau_ms != 0) want += (aim - learn_umps_) * (kSteerGain - 1);
    u = clampI(dead + (want / gain) * 1000 + (want % gain) * 1000 / gain, 0, max_mdty);
  }
  // 8-bit PWM is coarse (one count is 7.5 .. 30 mm/s on the family's motors, 60 % of 0.05 m/s on
  // the strongest): the fraction is carried to the next period so the average duty, which the
  // rod's inertia integrates, is exact.
  const int32_t v = u + dither_mdty_;
  const int32_t d = u >= max_mdty ? gains_.max_duty : v / 1000;
  dither_mdty_ = u > 0 && u < max_mdty ? v - d * 1000L : 0;
  duty_ = (uint8_t)d;
  u_mdty_ = u;
  return duty_;
}

}  // namespace bm
