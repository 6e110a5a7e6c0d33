#include "motor_tune.h"

#include "pgm.h"
#include "tachometer.h"

namespace bm {

namespace {

const char kFailureNames[] BM_PROGMEM = {
    "NONE" BM_NEXT "ABORTED" BM_NEXT "NO_MOTION" BM_NEXT "STALL" BM_NEXT "TIMEOUT" BM_NEXT "BAD_FIT"};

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

}  // namespace

const char* MotorTune::failureName(Failure f) {
  if ((unsigned)f >= (unsigned)FAIL_COUNT) f = FAIL_NONE;
  return pgmNth(kFailureNames, (uint8_t)f);
}

uint16_t MotorTune::msSince(uint32_t t_us) const {
  const int32_t d = (int32_t)(t_us - start_us_);
  if (d <= 0) return 0;
  const uint32_t ms = (uint32_t)d / 1000u;
  return ms > 0xFFFFu ? 0xFFFFu : (uint16_t)ms;
}

void MotorTune::start(uint32_t now_us, uint8_t max_duty, int32_t max_speed_mmps) {
  start_us_ = now_us;
  max_duty_ = max_duty;
  vmax_mmps_ = (uint16_t)(max_speed_mmps < kHighCapMmps ? max_speed_mmps : kHighCapMmps);
  vlow_mmps_ = (uint16_t)(max_speed_mmps / 3 < kLowMmps ? max_speed_mmps / 3 : kLowMmps);
  phase_ = PHASE_RAMP;
  failure_ = FAIL_NONE;
  moved_ = false;
  duty_ = 0;
  d2_ = 0;
  last_edge_ms_ = 0;
  edges_ = 0;
  startWindows();
}

void MotorTune::startWindows() {
  win_ms_ = 0xFFFFu;  // the next beam break opens the first window
  win_n_ = 0;
  prev_mmps_ = 0;
  settled_ = false;
}

void MotorTune::abort() {
  if (phase_ == PHASE_IDLE) return;
  phase_ = PHASE_IDLE;
  failure_ = FAIL_ABORTED;
  duty_ = 0;
}

void MotorTune::onEdge(uint32_t edge_us) {
  if (phase_ == PHASE_IDLE || failure_ != FAIL_NONE) return;
  const uint16_t t = msSince(edge_us);
  const uint16_t period = (uint16_t)(t - last_edge_ms_);
  const bool had_edge = moved_;
  last_edge_ms_ = t;
  moved_ = true;
  if (!had_edge) {
    base_duty_ = duty_;
    phase_ms_ = t;
    return;
  }
  // um per ms is mm/s.
  const uint32_t slot = period ? kSlotArcUm / period : 0xFFFFu;
  if (phase_ == PHASE_RAMP) {
    if (slot >= vlow_mmps_) {
      phase_ = PHASE_LOW;
      phase_ms_ = t;
      d1_ = duty_;
      startWindows();
      win_ms_ = t;
    }
    return;
  }
  if (slot > vmax_mmps_) {
    // Too fast for the rig: a smaller step (or a lower first level), measured again.
    if (phase_ == PHASE_HIGH) {
      d2_ = (uint8_t)((d1_ + d2_) / 2);
      if (d2_ < d1_ + 4) failure_ = FAIL_BAD_FIT;
    } else {
      d1_ = (uint8_t)(d1_ - d1_ / 4);
    }
    phase_ = PHASE_LOW;
    phase_ms_ = t;
    startWindows();
    return;
  }
  if (phase_ == PHASE_HIGH && edges_ < 0xFF) ++edges_;
  if (win_ms_ == 0xFFFFu) {
    win_ms_ = t;
    return;
  }
  ++win_n_;
  const uint16_t span = (uint16_t)(t - win_ms_);
  if ((span >= kWindowMs && win_n_ >= 2) || win_n_ >= kWindowMaxSlots) {
    const uint16_t v = (uint16_t)(kSlotArcUm * win_n_ / span);
    const uint16_t tol = v / 256 > 1 ? v / 256 : 1;
    const uint16_t diff = v > prev_mmps_ ? v - prev_mmps_ : prev_mmps_ - v;
    if (prev_mmps_ != 0 && diff <= tol) settled_ = true;
    prev_mmps_ = v;
    win_ms_ = t;
    win_n_ = 0;
  }
}

MotorTune::Outcome MotorTune::fail(Failure f) {
  failure_ = f;
  phase_ = PHASE_IDLE;
  duty_ = 0;
  return TUNE_FAILED;
}

// The second level. The duty at the first beam break (base) is above the dead band, so
// v(d) / v1 = (d - db) / (d1 - db) is bounded by (d - base) / (d1 - base): a step up to
// d1 + (d1 - base) (k - 1) stays below k v1, a step down to base + (d1 - base) k stays above k v1.
// A slow first level steps up (to at most 0.9 of the test's ceiling), a fast one steps down to
// at least half its speed.
void MotorTune::stepUp(uint16_t now_ms) {
  v1_mmps_ = prev_mmps_;
  edge_e_ms_ = last_edge_ms_;
  const int32_t span = (int32_t)d1_ - base_duty_;
  int32_t up = d1_ + (d1_ / 2 > kMinStep ? d1_ / 2 : kMinStep);
  if (span >= 4) {
    const int32_t room = span * ((int32_t)vmax_mmps_ * 9 / 10 - v1_mmps_) / v1_mmps_;
    if (up > d1_ + room) up = d1_ + room;
  }
  if (d2_ > d1_ && d2_ < up) up = d2_;  // a step already halved for speed stays halved
  if (up > max_duty_) up = max_duty_;
  int32_t d2 = up;
  if (up < d1_ + 4) {
    // No room above: down, with the guarantee if the first level is well above the first beam
    // break, else by a quarter (a rod that stops there ends the test as a STALL).
    d2 = span >= 8 ? base_duty_ + span / 2 : d1_ - (d1_ / 4 > 4 ? d1_ / 4 : 4);
  }
  d2_ = (uint8_t)d2;
  phase_ = PHASE_HIGH;
  phase_ms_ = now_ms;
  step_ms_ = now_ms;
  edges_ = 0;
  startWindows();
}

MotorTune::Outcome MotorTune::finish(MotorModel* result) {
  const int32_t v1 = v1_mmps_, v2 = prev_mmps_;
  const int32_t dv = v2 - v1;
  const int32_t dd = (int32_t)d2_ - d1_;
  phase_ = PHASE_IDLE;
  duty_ = 0;
  if ((dd > 0 ? dv : -dv) < kMinSpeedStepMmps) return fail(FAIL_BAD_FIT);
  MotorModel m;
  m.gain_umps_per_count = (dv * 1000 + dd / 2) / dd;
  if (m.gain_umps_per_count <= 0) return fail(FAIL_BAD_FIT);
  const int32_t db_milli = (int32_t)d1_ * 1000 - v1 * dd * 1000 / dv;
  // A first-order plant has an intercept at or above zero; a little below is measurement noise.
  if (db_milli < -5000) return fail(FAIL_BAD_FIT);
  m.deadband_counts = db_milli <= 0 ? 0 : (uint8_t)((db_milli + 500) / 1000);
  // The area between the step response and its final value (um; mm/s x ms) over dv is tau (ms).
  const int32_t area = v1 * (int32_t)(uint16_t)(step_ms_ - edge_e_ms_) +
                       v2 * (int32_t)(uint16_t)(last_edge_ms_ - step_ms_) -
                       (int32_t)edges_ * (int32_t)kSlotArcUm;
  const int32_t tau = (area + dv / 2) / dv;
  if (tau < kMotorTauMinMs || tau > kMotorTauMaxMs) return fail(FAIL_BAD_FIT);
  m.tau_ms = (uint16_t)tau;
  if (!motorModelValid(m)) return fail(FAIL_BAD_FIT);
  *result = m;
  failure_ = FAIL_NONE;
  return TUNE_DONE;
}

MotorTune::Outcome MotorTune::update(uint32_t now_us, uint8_t* duty, MotorModel* result) {
  *duty = 0;
  if (phase_ == PHASE_IDLE) return failure_ == FAIL_NONE ? TUNE_DONE : TUNE_FAILED;
  if (failure_ != FAIL_NONE) return fail((Failure)failure_);
  const uint16_t t = msSince(now_us);
  if (t >= kTuneMaxMs) return fail(FAIL_TIMEOUT);
  if (moved_ && (uint16_t)(t - last_edge_ms_) > kStallMs) return fail(FAIL_STALL);
  Outcome out = TUNE_RUNNING;
  switch (phase_) {
    case PHASE_RAMP: {
      uint32_t d = (uint32_t)t * kRampPerS / 1000u;
      if (d >= max_duty_) {
        d = max_duty_;
        if (!moved_ && (uint16_t)(t - cap_ms_) >= kNoMotionMs) return fail(FAIL_NO_MOTION);
      } else {
        cap_ms_ = t;
      }
      duty_ = (uint8_t)d;
      break;
    }
    case PHASE_LOW:
      duty_ = d1_;
      if (settled_ || ((uint16_t)(t - phase_ms_) > kPhaseMaxMs && prev_mmps_ != 0)) {
        stepUp(t);
        if (d2_ < d1_ + 4 && d2_ + 4 > d1_) return fail(FAIL_BAD_FIT);
        duty_ = d2_;
      }
      break;
    case PHASE_HIGH:
      duty_ = d2_;
      if (settled_ || ((uint16_t)(t - phase_ms_) > kPhaseMaxMs && prev_mmps_ != 0)) {
        out = finish(result);
      }
      break;
    default:
      break;
  }
  *duty = duty_;
  return out;
}

}  // namespace bm
