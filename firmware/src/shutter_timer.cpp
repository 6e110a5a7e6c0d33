#include "shutter_timer.h"

#include <Arduino.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "pins.h"

namespace bm {
namespace shutter {

namespace {

enum State : uint8_t { IDLE = 0, WAIT_START, HIGH_PULSE };

const uint8_t kTicksPerUs = 2;      // F_CPU / 8 at 16 MHz
// Edges closer than this are timed by spinning (interrupts off, at most this long) rather than by
// the compare match, which could otherwise be set up after its tick had already passed.
const uint32_t kSpinUs = 40;
const uint32_t kMaxDelayUs = 1000000000UL;  // keeps delay * 2 ticks inside int32_t

volatile uint16_t g_hi;             // Timer1 overflow count: bits 16..31 of the tick counter
volatile State g_state = IDLE;
volatile uint32_t g_target;         // tick of the next edge
volatile uint32_t g_width_ticks;
volatile uint32_t g_at_us;          // micros() time the start was planned for
volatile uint32_t g_start_tick;     // tick of the planned start
volatile uint32_t g_fired_us;
volatile bool g_fired;

// Beam-edge shot, set up by the main loop so the ISR only adds and compares.
volatile bool g_edge_armed;
volatile bool g_edge_taken;
volatile uint32_t g_edge_not_before;
volatile uint32_t g_edge_delay_us;
volatile uint32_t g_edge_width_ticks;
volatile uint32_t g_edge_us;     // edge of the taken shot

inline void pinHigh() { SHUTTER_PORT |= _BV(SHUTTER_BIT); }
inline void pinLow() { SHUTTER_PORT &= (uint8_t)~_BV(SHUTTER_BIT); }

// 32-bit tick count; call with interrupts disabled. An overflow that is pending but not yet
// serviced is counted when TCNT1 has already wrapped (small value).
inline uint32_t ticksNow() {
  uint16_t lo = TCNT1;
  uint16_t hi = g_hi;
  if ((TIFR1 & _BV(TOV1)) && lo < 0x8000) ++hi;
  return ((uint32_t)hi << 16) | lo;
}

inline void armCompare(uint32_t target) {
  g_target = target;
  OCR1A = (uint16_t)target;
  TIFR1 = _BV(OCF1A);  // a stale match flag would fire the ISR immediately
  TIMSK1 |= _BV(OCIE1A);
}

inline void spinUntil(uint32_t tick) {
  while ((int32_t)(ticksNow() - tick) < 0) {
  }
}

inline void finish() {
  pinLow();
  TIMSK1 &= (uint8_t)~_BV(OCIE1A);
  g_state = IDLE;
}

// Rising edge now: record when, relative to the planned start, and time the falling edge.
inline void startPulse(uint32_t now_ticks) {
  pinHigh();
  int32_t late_ticks = (int32_t)(now_ticks - g_start_tick);
  // A shift, not "/ kTicksPerUs": avr-gcc turns a signed 32-bit division into a ~40 us library
  // call, too long for an ISR (gcc shifts signed values arithmetically, so early is negative).
  static_assert(kTicksPerUs == 2, "the shift below divides by 2");
  g_fired_us = g_at_us + (uint32_t)(late_ticks >> 1);
  g_fired = true;
  uint32_t width = g_width_ticks;
  uint32_t end = now_ticks + width;
  if (width < kSpinUs * kTicksPerUs) {
    spinUntil(end);
    finish();
    return;
  }
  g_state = HIGH_PULSE;
  armCompare(end);
}

uint32_t widthTicks(uint32_t width_us) {
  return (width_us > kMaxDelayUs ? kMaxDelayUs : width_us) * kTicksPerUs;
}

// Interrupts off. micros() and TCNT1 are read together to map at_us onto the tick counter.
void scheduleLocked(uint32_t at_us, uint32_t width_ticks) {
  if (g_state == HIGH_PULSE) pinLow();
  TIMSK1 &= (uint8_t)~_BV(OCIE1A);
  g_state = IDLE;

  uint32_t now_us = micros();
  uint32_t now_ticks = ticksNow();
  int32_t lead_us = (int32_t)(at_us - now_us);
  g_width_ticks = width_ticks;
  if (lead_us <= 0) {
    // Already past: fire now. The reported start is the real one.
    at_us = now_us;
    lead_us = 0;
  } else if ((uint32_t)lead_us > kMaxDelayUs) {
    lead_us = (int32_t)kMaxDelayUs;
  }
  uint32_t start = now_ticks + (uint32_t)lead_us * kTicksPerUs;
  g_at_us = at_us;
  g_start_tick = start;
  if (lead_us < (int32_t)kSpinUs) {
    spinUntil(start);
    startPulse(ticksNow());
  } else {
    g_state = WAIT_START;
    armCompare(start);
  }
}

}  // namespace

void begin() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    SHUTTER_DDR |= _BV(SHUTTER_BIT);
    pinLow();
    TCCR1A = 0;            // normal mode, OC1A/OC1B disconnected (the ISR drives D9)
    TCCR1B = _BV(CS11);    // clk/8
    TCNT1 = 0;
    g_hi = 0;
    TIFR1 = _BV(TOV1) | _BV(OCF1A) | _BV(OCF1B) | _BV(ICF1);
    TIMSK1 = _BV(TOIE1);
    g_state = IDLE;
    g_fired = false;
  }
}

void schedule(uint32_t at_us, uint32_t width_us) {
  uint32_t width_ticks = widthTicks(width_us);
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { scheduleLocked(at_us, width_ticks); }
}

void cancel() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    finish();
    g_fired = false;
    g_edge_armed = false;
    g_edge_taken = false;
  }
}

void armEdge(uint32_t not_before_us, uint32_t delay_us, uint32_t width_us) {
  uint32_t width_ticks = widthTicks(width_us);
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (g_edge_taken) return;
    g_edge_not_before = not_before_us;
    g_edge_delay_us = delay_us;
    g_edge_width_ticks = width_ticks;
    g_edge_armed = true;
  }
}

bool disarmEdge(uint32_t* edge_us, uint32_t* at_us) {
  bool taken;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    g_edge_armed = false;
    taken = g_edge_taken;
    g_edge_taken = false;
    *edge_us = g_edge_us;
    // Not re-armed while taken, so the delay is still the one the shot was scheduled with.
    *at_us = g_edge_us + g_edge_delay_us;
  }
  return taken;
}

void onBeamEdge(uint32_t edge_us) {
  if (!g_edge_armed || (int32_t)(edge_us - g_edge_not_before) < 0) return;
  g_edge_armed = false;
  g_edge_taken = true;
  g_edge_us = edge_us;
  scheduleLocked(edge_us + g_edge_delay_us, g_edge_width_ticks);
}

bool busy() { return g_state != IDLE; }

bool takeFired(uint32_t* start_us) {
  bool fired;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    fired = g_fired;
    if (fired) {
      *start_us = g_fired_us;
      g_fired = false;
    }
  }
  return fired;
}

}  // namespace shutter
}  // namespace bm

ISR(TIMER1_OVF_vect) { ++bm::shutter::g_hi; }

// Runs on every match of the low 16 bits; acts only when the full 32-bit target is due. The
// comparison allows the ISR to run late (behind another interrupt) without missing the edge.
ISR(TIMER1_COMPA_vect) {
  using namespace bm::shutter;
  uint32_t now = ticksNow();
  if ((int32_t)(now - g_target) < -64) return;  // an earlier lap of the 16-bit counter
  if (g_state == WAIT_START) {
    startPulse(now);
  } else if (g_state == HIGH_PULSE) {
    finish();
  } else {
    TIMSK1 &= (uint8_t)~_BV(OCIE1A);
  }
}
