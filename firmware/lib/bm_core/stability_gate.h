// Stability gate: the speed counts as stable when, for hold_count consecutive readings and (if
// hold_ms > 0) for at least hold_ms, every reading is within the tolerance of the target (the rod
// is AT the set speed) and their spread, the highest minus the lowest, is within the tolerance too
// (it is steady there, not drifting through the band). An excursion or a change of target starts
// over; a reading that widens the spread beyond the tolerance starts a new streak with itself.
#ifndef BM_STABILITY_GATE_H
#define BM_STABILITY_GATE_H

#include <stdint.h>

namespace bm {

class StabilityGate {
 public:
  StabilityGate();
  void configure(int32_t tolerance_mmps, uint16_t hold_count, uint32_t hold_ms);
  void reset();
  // One reading. Returns stable().
  bool update(int32_t target_mmps, int32_t measured_mmps, uint32_t now_us);
  // Re-evaluates the hold time without a new reading (a hold_ms may expire between readings).
  bool poll(uint32_t now_us);
  bool stable() const { return stable_; }
  uint16_t inTolerance() const { return count_; }

 private:
  bool evaluate(uint32_t now_us);

  int32_t tolerance_mmps_;
  int32_t target_mmps_;
  uint32_t hold_ms_;
  uint32_t since_us_;
  uint16_t hold_count_;
  uint16_t count_;
  int16_t lo_mmps_;  // lowest and highest reading of the streak
  int16_t hi_mmps_;
  bool have_target_;
  bool stable_;
};

}  // namespace bm

#endif  // BM_STABILITY_GATE_H
