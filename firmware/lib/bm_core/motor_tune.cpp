#include "motor_tune.h"

#include <string.h>

#include "pgm.h"
#include "tachometer.h"

namespace bm {

namespace {

const char kFailureNames[] BM_PROGMEM = {
    "NONE" BM_NEXT "ABORTED" BM_NEXT "NO_MOTION" BM_NEXT "STALL" BM_NEXT "TOO_FAST" BM_NEXT "TIMEOUT" BM_NEXT
    "BAD_FIT"};

// Duty counts per s, from 0 until the rod reaches the low level. Slow, because the rod lags the
// duty by tau and its speed overshoots what the duty at the first beam break gives by
// gain * rate * tau: 25/s left a fast motor no room above its first level, 10/s then 30/s none to
// one with a large dead band. 10/s gets through a 40-count dead band in 4 s.
const uint16_t kRampPerS = 10;
const uint16_t kNoMotionMs = 3000;   // at max_duty this long without a beam break: NO_MOTION
const uint16_t kStallMs = 3000;      // moving, then no beam break this long: STALL
const uint16_t kWindowMs = 1000;     // averaging window, and at least 2 slots ...
const uint8_t kWindowMaxSlots = 16;  // ... or this many (16 arcs in um fit easily)
const uint16_t kPhaseMaxMs = 9000;   // a level that has not settled by then is taken as it is
const uint16_t kLowMmps = 200;
const uint16_t kHighCapMmps = 1500;
const uint8_t kMinStep = 20;         // duty counts between the two levels, at least
const int32_t kMinSpeedStepMmps = 20;
// Window speeds (v1, v2, their differences) are kept in 1/kSpeedScale mm/s.
const uint16_t kSpeedScale = 16;

}  // namespace

const char* MotorTune::failureName(Failure f) {
  if ((unsigned)f >= (unsigned)FAIL_COUNT) f = FAIL_NONE;
  return pgmNth(kFailureNames, (uint8_t)f);
}

uint16_t MotorTune::msSince(uint32_t t_us) const {
  const int32_t d = (int32_t)(t_us - start_us_);
  // 65.5 s saturate: far beyond kTuneMaxMs.
  return d <= 0 ? 0 : (d >= 65535000L ? 0xFFFFu : (uint16_t)((uint32_t)d / 1000u));
}

void MotorTune::start(uint32_t now_us, uint8_t max_duty, int32_t max_speed_mmps) {
  // Every field starts at 0 (one memset: flash is tight on the AVR), then the few that do not.
  memset(this, 0, sizeof(*this));
  start_us_ = now_us;
  max_duty_ = max_duty;
  vmax_mmps_ = (uint16_t)(max_speed_mmps < kHighCapMmps ? max_speed_mmps : kHighCapMmps);
  phase_ = PHASE_RAMP;
}

void MotorTune::abort() {
  if (phase_ == PHASE_IDLE) return;
  phase_ = PHASE_IDLE;
  failure_ = FAIL_ABORTED;
}

void MotorTune::enter(uint8_t phase, uint16_t t) {
  phase_ = phase;
  phase_ms_ = t;
  win_open_ = false;
  win_n_ = 0;
  prev_v16_ = 0;
  diff_v16_ = 0;
  settled_ = false;
}

void MotorTune::onEdge(uint32_t edge_us) {
  if (phase_ == PHASE_IDLE || failure_ != FAIL_NONE) return;
  const uint16_t t = msSince(edge_us);
  const uint16_t period = (uint16_t)(t - last_edge_ms_);
  last_edge_ms_ = t;
  if (!moved_) {
    moved_ = true;
    base_duty_ = duty_;
    return;
  }
  // um per ms is mm/s.
  const uint16_t slot = period ? (uint16_t)(kSlotArcUm / period) : 0xFFFFu;
  // Faster than the rig may go (max_speed, or 1.5 m/s): the test ends there.
  if (slot > vmax_mmps_) failure_ = FAIL_TOO_FAST;
  if (phase_ == PHASE_RAMP) {
    // The low level: 0.2 m/s, or a third of max_speed below 0.6 m/s (vmax is max_speed there).
    if (slot >= (vmax_mmps_ / 3 < kLowMmps ? vmax_mmps_ / 3 : kLowMmps)) {
      d1_ = duty_;
      enter(PHASE_LOW, t);
      // LOW's first window starts at this beam break (HIGH's at its first one).
      win_open_ = true;
      win_us_ = edge_us;
    }
    return;
  }
  ++edges_;
  if (!win_open_) {
    win_open_ = true;
    win_us_ = edge_us;
    return;
  }
  ++win_n_;
  const uint32_t span_us = edge_us - win_us_;
  const uint16_t span = (uint16_t)(span_us / 1000u);
  if ((span >= kWindowMs && win_n_ >= 2) || win_n_ >= kWindowMaxSlots) {
    // In 1/16 mm/s (1.5 m/s is 24000) over the window's span in 16 us steps (16 slots of arc in
    // um, x 1000, fit in 32 bits): each level's final speed is extrapolated from the last two
    // windows (tailMmps), and the tau a level gives is the area over the speed step, so whole
    // mm/s over whole ms (up to 1 mm/s off per window at 0.9 m/s) made tau 3.5 % short on the
    // strong tau = 2 s motors.
    const uint16_t v = (uint16_t)(kSlotArcUm * win_n_ * 1000u / (span_us >> 4));
    const int16_t diff = (int16_t)(v - prev_v16_);
    if (prev_v16_ != 0 && (diff < 0 ? -diff : diff) <= (int16_t)(v / 256 + kSpeedScale)) settled_ = true;
    diff_v16_ = prev_v16_ != 0 ? diff : 0;
    span_ms_ = span;
    prev_v16_ = v;
    win_us_ = edge_us;
    win_n_ = 0;
  }
}

MotorTune::Outcome MotorTune::fail(Failure f) {
  failure_ = f;
  phase_ = PHASE_IDLE;
  return TUNE_FAILED;
}

// The second level. The duty at the first beam break (base) is above the dead band, so
// v(d) / v1 = (d - db) / (d1 - db) is bounded by (d - base) / (d1 - base): a step up to
// d1 + (d1 - base) (k - 1) stays below k v1, a step down to base + (d1 - base) k stays above k v1.
// A slow first level steps up (to at most 0.9 of the test's ceiling), a fast one steps down, to
// at least half its speed when that bound is known, else by a quarter.
uint8_t MotorTune::secondLevel() const {
  const int16_t span = (int16_t)(d1_ - base_duty_);
  int16_t up = (int16_t)(d1_ + (d1_ / 2 > kMinStep ? d1_ / 2 : kMinStep));
  if (span >= 4) {
    const int16_t room =
        (int16_t)((int32_t)span * ((int32_t)vmax_mmps_ * (kSpeedScale * 9 / 10) - v1_v16_) / v1_v16_);
    if (up > d1_ + room) up = (int16_t)(d1_ + room);
  }
  if (up > max_duty_) up = max_duty_;
  if (up >= d1_ + 4) return (uint8_t)up;
  return (uint8_t)(span >= 8 ? base_duty_ + span / 2 : d1_ - (d1_ / 4 > 4 ? d1_ / 4 : 4));
}

namespace {

// What a level declared settled still has to go: a first-order rod's window means approach the
// final speed by e^(-W/tau) per window of W ms, so after a last step of diff the rest is
// diff / (e^(W/tau) - 1) ~ diff (tau/W - 1/2 + W/(12 tau)) (W <= 2 tau; beyond, the rest is small).
// Without it tau came out 9-14 % short on tau = 2 s motors and a 30 mm/s-per-count motor's dead
// band a count high.
int32_t tailMmps(int16_t diff, uint16_t w_ms, int32_t tau_ms) {
  if (diff == 0 || tau_ms <= 0 || w_ms == 0 || (int32_t)w_ms > 2 * tau_ms) return 0;
  return (int32_t)diff * tau_ms / w_ms - diff / 2 + (int32_t)diff * w_ms / (12 * tau_ms);
}

}  // namespace

// gain = dv / dd, deadband = d1 - v1 / gain, tau = area / dv (see motor_tune.h), three times: then
// with each level's final speed extrapolated with the tau before (tailMmps).
bool MotorTune::fit(MotorModel* m) const {
  const int32_t dd = (int32_t)d2_ - d1_;
  int32_t v1 = 0, dv = 0, tau = 0;
  for (uint8_t pass = 0; pass < 3; ++pass) {
    v1 = v1_v16_ + tailMmps(diff1_v16_, span1_ms_, tau);
    const int32_t v2 = prev_v16_ + tailMmps(diff_v16_, span_ms_, tau);
    dv = v2 - v1;
    // um (mm/s x ms) over mm/s is ms (both speeds in 1/16 mm/s).
    const int32_t area = v1 * (uint16_t)(step_ms_ - edge_e_ms_) + v2 * (uint16_t)(last_edge_ms_ - step_ms_) -
                         (int32_t)edges_ * (int32_t)(kSlotArcUm * kSpeedScale);
    tau = dv == 0 ? 0 : (area + dv / 2) / dv;
  }
  if ((dd > 0 ? dv : -dv) < kMinSpeedStepMmps * kSpeedScale) return false;
  // dv / 16 * 1000 / dd, rounded.
  m->gain_umps_per_count = (dv * (2000 / kSpeedScale) + dd) / (2 * dd);
  // d1 - v1 / gain in thousandths of a count: v1 in um/s (x 1000 / 16) times 1000 is < 2^31.
  const int32_t db_milli = (int32_t)d1_ * 1000 - v1 * (1000000L / kSpeedScale) / m->gain_umps_per_count;
  m->deadband_mcounts = db_milli <= 0 ? 0 : db_milli;
  m->tau_ms = tau < 0 || tau > 0xFFFF ? 0 : (uint16_t)tau;
  return motorModelValid(*m);
}

MotorTune::Outcome MotorTune::update(uint32_t now_us, uint8_t* duty, MotorModel* result) {
  *duty = 0;
  if (phase_ == PHASE_IDLE) return failure_ == FAIL_NONE ? TUNE_DONE : TUNE_FAILED;
  if (failure_ != FAIL_NONE) return fail((Failure)failure_);
  const uint16_t t = msSince(now_us);
  if (t >= kTuneMaxMs) return fail(FAIL_TIMEOUT);
  if (moved_ && (uint16_t)(t - last_edge_ms_) > kStallMs) return fail(FAIL_STALL);
  if (phase_ == PHASE_RAMP) {
    uint32_t d = (uint32_t)t * kRampPerS / 1000u;
    if (d >= max_duty_) {
      d = max_duty_;
      // The ramp reached max_duty at max_duty * 1000 / kRampPerS ms.
      if (!moved_ && t >= (uint32_t)max_duty_ * (1000u / kRampPerS) + kNoMotionMs)
        return fail(FAIL_NO_MOTION);
    }
    duty_ = (uint8_t)d;
  } else if (settled_ || ((uint16_t)(t - phase_ms_) > kPhaseMaxMs && prev_v16_ != 0)) {
    if (phase_ == PHASE_HIGH) {
      phase_ = PHASE_IDLE;
      if (!fit(result)) return fail(FAIL_BAD_FIT);
      return TUNE_DONE;
    }
    v1_v16_ = prev_v16_;
    diff1_v16_ = diff_v16_;
    span1_ms_ = span_ms_;
    edge_e_ms_ = last_edge_ms_;
    step_ms_ = t;
    edges_ = 0;
    d2_ = secondLevel();
    if (d2_ < d1_ + 4 && d2_ + 4 > d1_) return fail(FAIL_BAD_FIT);
    enter(PHASE_HIGH, t);
    duty_ = d2_;
  }
  *duty = duty_;
  return TUNE_RUNNING;
}

}  // namespace bm
