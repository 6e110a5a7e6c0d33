#include "stability_gate.h"

namespace bm {

StabilityGate::StabilityGate() {
  tolerance_mmps_ = 10;
  hold_count_ = 1;
  hold_ms_ = 0;
  reset();
}

void StabilityGate::configure(int32_t tolerance_mmps, uint16_t hold_count, uint32_t hold_ms) {
  if (hold_count < 1) hold_count = 1;
  if (tolerance_mmps != tolerance_mmps_ || hold_count != hold_count_ || hold_ms != hold_ms_) {
    tolerance_mmps_ = tolerance_mmps;
    hold_count_ = hold_count;
    hold_ms_ = hold_ms;
    reset();
  }
}

void StabilityGate::reset() {
  count_ = 0;
  since_us_ = 0;
  target_mmps_ = 0;
  have_target_ = false;
  stable_ = false;
}

bool StabilityGate::update(int32_t target_mmps, int32_t measured_mmps, uint32_t now_us) {
  if (!have_target_ || target_mmps != target_mmps_) {
    count_ = 0;
    stable_ = false;
    target_mmps_ = target_mmps;
    have_target_ = true;
  }
  int32_t err = measured_mmps - target_mmps;
  if (err < 0) err = -err;
  // A stopped rod matches a zero target trivially; "stable at 0" would let a trigger fire on noise.
  if (target_mmps <= 0 || err > tolerance_mmps_) {
    count_ = 0;
    stable_ = false;
    return false;
  }
  const int16_t m = (int16_t)measured_mmps;  // within tolerance (<= 1 m/s) of a target <= 5 m/s
  if (m < lo_mmps_) lo_mmps_ = m;
  if (m > hi_mmps_) hi_mmps_ = m;
  if (count_ == 0 || hi_mmps_ - lo_mmps_ > tolerance_mmps_) {
    count_ = 0;
    lo_mmps_ = hi_mmps_ = m;
    since_us_ = now_us;
  }
  if (count_ < 0xFFFF) ++count_;
  return evaluate(now_us);
}

bool StabilityGate::poll(uint32_t now_us) {
  if (count_ == 0) return false;
  return evaluate(now_us);
}

bool StabilityGate::evaluate(uint32_t now_us) {
  bool held = hold_ms_ == 0 || (uint32_t)(now_us - since_us_) >= hold_ms_ * 1000UL;
  stable_ = count_ >= hold_count_ && held;
  return stable_;
}

}  // namespace bm
