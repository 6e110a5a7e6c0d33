#include "tachometer.h"

namespace bm {

// The speed is computed as (n * arc_nm + sum_us / 2) / sum_us in uint32: with n <= window and
// every period below the 60 s timeout ceiling that cannot overflow.
static_assert((uint64_t)TACH_MAX_WINDOW * kSlotArcNm + (uint64_t)TACH_MAX_WINDOW * 60000000ULL / 2 <
                  4294967296ULL,
              "TACH_MAX_WINDOW * slot arc overflows the tachometer's 32-bit math");

Tachometer::Tachometer() {
  window_ = TACH_MAX_WINDOW;
  timeout_us_ = 3000000UL;
  glitch_percent_ = 40;
  reset();
}

void Tachometer::configure(uint8_t window, uint32_t timeout_ms, uint8_t glitch_percent) {
  if (window < 1) window = 1;
  if (window > TACH_MAX_WINDOW) window = TACH_MAX_WINDOW;
  if (timeout_ms > 60000UL) timeout_ms = 60000UL;
  bool changed = window != window_;
  window_ = window;
  timeout_us_ = timeout_ms * 1000UL;
  glitch_percent_ = glitch_percent;
  if (changed) reset();
}

void Tachometer::reset() {
  clearWindow();
  share_permille_ = 0;
  last_edge_us_ = 0;
  have_ref_ = false;
  accepted_ = 0;
  rejected_ = 0;
}

void Tachometer::clearWindow() {
  head_ = 0;
  count_ = 0;
  sum_us_ = 0;
  last_period_us_ = 0;
  window_mmps_ = 0;
  speed_mmps_ = 0;
  fast_mmps_ = 0;
}

uint32_t Tachometer::minIntervalUs() const {
  // Once beam breaks have been measured (falling edges seen) glitches are rejected by their
  // width, which holds at any acceleration; a period rule would throw away the real edges of a
  // rod speeding up after a stop (the last period spans the stop), so it only stands in for the
  // width rule while no width is known.
  if (share_permille_ != 0) return TACH_MIN_INTERVAL_US;
  uint32_t m = (last_period_us_ / 100u) * glitch_percent_;
  return m > TACH_MIN_INTERVAL_US ? m : TACH_MIN_INTERVAL_US;
}

void Tachometer::notePulse(uint32_t width_us) {
  // Only a pulse inside a measured period says something about the disk.
  if (last_period_us_ == 0 || width_us >= last_period_us_) return;
  // No 64-bit math on the AVR: periods are >= TACH_MIN_INTERVAL_US = 1000 us.
  share_permille_ = (uint16_t)(width_us / (last_period_us_ / 1000u));
}

uint32_t Tachometer::minPulseUs() const {
  uint32_t m = 0;
  if (share_permille_ != 0 && last_period_us_ != 0)
    m = (last_period_us_ / 1000u) * share_permille_ / 8u;
  return m > BEAM_MIN_PULSE_US ? m : BEAM_MIN_PULSE_US;
}

int32_t Tachometer::slotMmps(uint32_t period_us) {
  if (period_us == 0) return 0;
  return (int32_t)((kSlotArcNm + period_us / 2u) / period_us);
}

uint32_t Tachometer::plausibleEdgeUs(uint32_t now_us) const {
  if (!have_ref_) return now_us;
  uint32_t m = minIntervalUs();
  uint32_t p = (last_period_us_ / 100u) * EDGE_SHOT_MIN_PERIOD_PCT;
  return last_edge_us_ + (p > m ? p : m);
}

bool Tachometer::onEdge(uint32_t edge_us) {
  if (!have_ref_) {
    have_ref_ = true;
    last_edge_us_ = edge_us;
    ++accepted_;
    return true;
  }
  uint32_t interval = edge_us - last_edge_us_;
  // An edge older than the reference (a late queue entry after a timeout restart) wraps to a huge
  // interval; like any interval beyond the timeout it only restarts the reference below.
  if (interval < minIntervalUs()) {
    ++rejected_;
    return false;
  }
  ++accepted_;
  last_edge_us_ = edge_us;
  if (interval > timeout_us_) {
    // The rod was (nearly) stopped: this edge starts a new measurement, it is not a period.
    clearWindow();
    return true;
  }
  if (count_ == window_) {
    sum_us_ -= periods_[head_];
  } else {
    ++count_;
  }
  periods_[head_] = interval;
  sum_us_ += interval;
  head_ = (uint8_t)((head_ + 1) % window_);
  last_period_us_ = interval;
  recompute();
  speed_mmps_ = window_mmps_;
  fast_mmps_ = slotMmps(interval);
  return true;
}

void Tachometer::recompute() {
  if (count_ == 0 || sum_us_ == 0) {
    window_mmps_ = 0;
    return;
  }
  // nm / us == mm / s.
  window_mmps_ = (int32_t)(((uint32_t)count_ * kSlotArcNm + sum_us_ / 2u) / sum_us_);
}

bool Tachometer::poll(uint32_t now_us) {
  if (!have_ref_) return false;
  uint32_t elapsed = now_us - last_edge_us_;
  // A "now" slightly before the last edge (edge queued, poll timestamp older) is not elapsed time.
  if ((int32_t)elapsed < 0) return false;
  if (elapsed > timeout_us_) {
    bool was_moving = count_ > 0;
    have_ref_ = false;
    clearWindow();
    return was_moving;
  }
  if (count_ > 0 && elapsed > last_period_us_) {
    // No edge yet although one was due: the marker cannot be faster than one slot per elapsed.
    int32_t bound = (int32_t)(kSlotArcNm / elapsed);
    speed_mmps_ = bound < window_mmps_ ? bound : window_mmps_;
    int32_t fast = slotMmps(last_period_us_);
    fast_mmps_ = bound < fast ? bound : fast;
  } else {
    speed_mmps_ = window_mmps_;
  }
  return false;
}

}  // namespace bm
