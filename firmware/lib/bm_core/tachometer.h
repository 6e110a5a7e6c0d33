// Beam-break tachometer: edge timestamps -> slot period -> marker speed.
// v = 2*pi*R / (SLOTS_PER_REV * GEAR_RATIO) / period, averaged over a window of slots.
#ifndef BM_TACHOMETER_H
#define BM_TACHOMETER_H

#include <stdint.h>

#include "config.h"

namespace bm {

// Arc length travelled by the marker between two slots, in nanometres (exact integer rounding of
// 2*pi*R/(slots*gear) evaluated at compile time).
static const uint32_t kSlotArcNm =
    (uint32_t)((6283185307ULL * (uint64_t)MARKER_RADIUS_MM +
                500ULL * SLOTS_PER_REV * GEAR_RATIO) /
               (1000ULL * SLOTS_PER_REV * GEAR_RATIO));

// The same arc in micrometres (for pulse-rate conversions; 0.4 ppm rounding is irrelevant there).
static const uint32_t kSlotArcUm = (kSlotArcNm + 500u) / 1000u;

class Tachometer {
 public:
  Tachometer();
  // window: slots averaged (1..TACH_MAX_WINDOW); timeout_ms: no edge this long -> speed 0;
  // glitch_percent: an edge sooner than this share of the last accepted period is rejected.
  void configure(uint8_t window, uint32_t timeout_ms, uint8_t glitch_percent);
  void reset();
  // Changes only the timeout (ms, at most 60 s); the rig lengthens it at low setpoints.
  void setTimeoutMs(uint32_t timeout_ms) { timeout_us_ = (timeout_ms > 60000UL ? 60000UL : timeout_ms) * 1000UL; }
  // Feed one beam-break edge. Returns true if accepted (false = glitch).
  bool onEdge(uint32_t edge_us);
  // Applies the timeout and the decay bound; call regularly. Returns true if the speed dropped to
  // zero because of the timeout during this call.
  bool poll(uint32_t now_us);
  // Marker speed (mm/s). Between edges it is bounded by arc/time-since-last-edge, so a stopping
  // rod decays towards 0 instead of holding its last value until the timeout.
  int32_t speedMmps() const { return speed_mmps_; }
  // Averaged speed from the last window of slot periods only (mm/s), without the decay bound.
  int32_t windowSpeedMmps() const { return window_mmps_; }
  // Speed from the latest slot period alone (mm/s), with the same decay bound. The speed loop
  // uses this: a one-revolution average lags by half a revolution (1.6 s at 1 m/s), which makes
  // a PI loop oscillate; the rod's inertia filters the slot-spacing noise instead.
  int32_t fastSpeedMmps() const { return fast_mmps_; }
  // Earliest time the next edge is plausible at the current speed, for the beam-edge shot:
  // EDGE_SHOT_MIN_PERIOD_PCT of the last period after the last edge, and never so early that
  // onEdge() would reject it as a glitch; now_us without a reference.
  uint32_t plausibleEdgeUs(uint32_t now_us) const;
  // Pulse width of the beam break that the last accepted edge started (us), measured at its
  // falling edge: gives the beam-break share of a slot, which the glitch and stall rules use.
  void notePulse(uint32_t width_us);
  // A rising edge the rig rejected by its pulse width (counted with the period glitches).
  void noteGlitch() { ++rejected_; }
  // Shortest beam break that is not a glitch: BEAM_MIN_PULSE_US, or 1/8 of the share measured on
  // the last real pulse times the last period if that is longer.
  uint32_t minPulseUs() const;
  // Beam-break share of a slot period (per mille), 0 until a pulse was measured.
  uint16_t pulseSharePermille() const { return share_permille_; }
  // Speed from the last slot period alone, not decayed (mm/s); 0 without a period.
  int32_t lastSlotMmps() const { return slotMmps(last_period_us_); }
  // Marker speed for one slot period (mm/s, rounded); 0 for a period of 0.
  static int32_t slotMmps(uint32_t period_us);
  uint32_t lastPeriodUs() const { return last_period_us_; }
  bool hasReference() const { return have_ref_; }
  uint32_t lastEdgeUs() const { return last_edge_us_; }
  uint32_t acceptedEdges() const { return accepted_; }
  uint32_t rejectedEdges() const { return rejected_; }
  uint8_t samples() const { return count_; }

 private:
  void recompute();
  // Forget the period window and the speeds derived from it (not the edge reference).
  void clearWindow();
  // Shortest interval after the last accepted edge that is not a glitch.
  uint32_t minIntervalUs() const;

  uint32_t periods_[TACH_MAX_WINDOW];
  uint32_t sum_us_;
  uint32_t last_edge_us_;
  uint32_t last_period_us_;
  uint32_t timeout_us_;
  uint32_t accepted_;
  uint32_t rejected_;
  int32_t window_mmps_;
  int32_t speed_mmps_;
  int32_t fast_mmps_;
  uint16_t share_permille_;
  uint8_t window_;
  uint8_t head_;
  uint8_t count_;
  uint8_t glitch_percent_;
  bool have_ref_;
};

}  // namespace bm

#endif  // BM_TACHOMETER_H
