#include "shutter_timer.h"

#include <Arduino.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "pins.h"

#if PIN_SHUTTER != 9
#error "the shutter is OC1A, which is D9: adapt shutter_timer.cpp together with PIN_SHUTTER"
#endif

// Set while a delay-0 edge shot is armed and due: the beam-break ISR's entry stub raises the
// shutter at once (main.cpp).
extern "C" volatile uint8_t bm_zero_armed __attribute__((used, externally_visible));
extern "C" volatile uint8_t bm_short_ticks __attribute__((used, externally_visible));
volatile uint8_t bm_zero_armed;
volatile uint8_t bm_short_ticks;  // the delay in ticks from the stub's TCNT1 read

namespace bm {
namespace shutter {

namespace {

// Timer1 ticks from the beam edge to the stub's TCNT1 read (interrupt response, vector jump and
// four instructions, ~14 cycles), and from that read to its sbi raising a delay-0 shutter.
const uint32_t kBeamLatencyTicks = 2;
// Delays up to this (ticks) are spun out by the stub itself: the C handler gets to its own spin
// only ~25 us after the edge.
const uint32_t kStubMaxTicks = 100;

enum State : uint8_t { IDLE = 0, WAIT_START, HIGH_PULSE };

const uint8_t kTicksPerUs = 2;  // F_CPU / 8 at 16 MHz
// The compare interrupt is set this many ticks (10 us) before the target and spins the rest on
// TCNT1, so it absorbs another interrupt running when the match comes (Timer0's millis() update,
// a UART byte: a few us each) and the pin moves on the target tick.
const uint32_t kSpinTicks = 20;
// A target closer than this is reached by spinning at once (setting up the compare takes time).
const uint32_t kInlineTicks = kSpinTicks + 8;
const uint32_t kMaxDelayUs = 1000000000UL;  // keeps delay * 2 ticks inside int32_t

volatile uint16_t g_hi;        // Timer1 overflow count: bits 16..31 of the tick counter
volatile State g_state = IDLE;
volatile uint32_t g_target;    // tick of the next pin action (rise or fall)
volatile uint32_t g_width_ticks;
volatile uint32_t g_ref_tick;  // the shot's reference: the beam edge, or the micros() mapping point
volatile uint32_t g_ref_us;    // ... in micros()
volatile uint32_t g_fired_rel;  // ticks from the reference to the rise
volatile bool g_fired;

// Beam-edge shot, set up by the main loop so the ISR only adds and compares.
volatile bool g_edge_armed;
volatile bool g_edge_taken;     // taken and not yet collected by disarmEdge()
volatile bool g_edge_shot;      // the pending shot came from a beam edge
volatile uint32_t g_edge_not_before;  // tick
volatile uint32_t g_edge_delay_us;
volatile uint32_t g_edge_width_ticks;
volatile uint32_t g_edge_min_ticks;
volatile uint32_t g_edge_tick;  // edge of the taken shot
volatile uint32_t g_edge_us;

inline void pinHigh() { SHUTTER_PORT |= _BV(SHUTTER_BIT); }
inline void pinLow() { SHUTTER_PORT &= (uint8_t)~_BV(SHUTTER_BIT); }

// 32-bit tick count; call with interrupts disabled. TCNT1 must be read before TOV1: in one
// expression the compiler read TIFR1 first, and a wrap between the two reads gave a tick one lap
// (32.768 ms) early, so the compare ISR took its lap for an earlier one and fired a lap late.
inline uint32_t ticksNow() {
  const uint16_t tcnt = TCNT1;
  const bool ovf = (TIFR1 & _BV(TOV1)) != 0;
  return extendTicks(tcnt, ovf);
}

// Spins until the target tick (at most kInlineTicks away); returns the tick the pin moves on:
// the target, or later if it was already past.
inline uint32_t spinTo(uint32_t target) {
  uint32_t now = ticksNow();
  if ((int32_t)(now - target) >= 0) return now;
  const uint16_t t = (uint16_t)target;
  while ((int16_t)(t - TCNT1) > 0) {
  }
  return target;
}

void armLocked(uint32_t target);

// The pending pin action, now.
void actLocked(uint32_t target) {
  if (g_state == WAIT_START) {
    const uint32_t rise = spinTo(target);
    pinHigh();
    g_fired_rel = rise - g_ref_tick;  // the start as the pin shows it
    g_fired = true;
    g_state = HIGH_PULSE;
    armLocked(rise + g_width_ticks);
  } else if (g_state == HIGH_PULSE) {
    spinTo(target);
    pinLow();
    TIMSK1 &= (uint8_t)~_BV(OCIE1A);
    g_state = IDLE;
    g_edge_shot = false;
  }
}

// The next pin action at `target`: by the compare interrupt, or at once if it is that close.
void armLocked(uint32_t target) {
  g_target = target;
  if ((int32_t)(target - ticksNow()) <= (int32_t)kInlineTicks) {
    actLocked(target);
    return;
  }
  OCR1A = (uint16_t)(target - kSpinTicks);
  // No TIFR1 write to drop a stale match flag: simavr (1.6) clears a pending TOV1 with it, and
  // the lost overflow put every later tick one lap (32.768 ms) behind, so the compare ISR took
  // the target's lap for an earlier one and fired a lap late. A stale flag only runs the ISR at
  // once, which checks the lap and returns (or spins to a target at most 84 ticks away).
  TIMSK1 |= _BV(OCIE1A);
}

// Drops the pin if it is high and forgets the shot.
void stopLocked() {
  bm_zero_armed = 0;
  TIMSK1 &= (uint8_t)~_BV(OCIE1A);
  pinLow();
  g_state = IDLE;
  g_edge_shot = false;
}

uint32_t widthTicks(uint32_t width_us) {
  return (width_us > kMaxDelayUs ? kMaxDelayUs : width_us) * kTicksPerUs;
}

// Interrupts off: a shot at target (ticks), reported relative to ref_tick/ref_us.
void startLocked(uint32_t target, uint32_t width_ticks, uint32_t ref_tick, uint32_t ref_us) {
  stopLocked();
  g_width_ticks = width_ticks;
  g_ref_tick = ref_tick;
  g_ref_us = ref_us;
  g_state = WAIT_START;
  armLocked(target);
}

}  // namespace

uint32_t extendTicks(uint16_t tcnt, bool overflow_pending) {
  uint16_t hi = g_hi;
  if (overflow_pending && tcnt < 0x8000) ++hi;
  return ((uint32_t)hi << 16) | tcnt;
}

void begin() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    SHUTTER_DDR |= _BV(SHUTTER_BIT);
    pinLow();
    TCCR1A = 0;            // normal mode, OC1A/OC1B disconnected (D9 is driven through PORTB)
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
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    // micros() and TCNT1 read together map at_us onto the tick counter (micros' 4 us steps are
    // the error of this mapping; beam-edge shots do not use it).
    uint32_t now_us = micros();
    uint32_t now_ticks = ticksNow();
    int32_t lead_us = (int32_t)(at_us - now_us);
    if (lead_us < 0) lead_us = 0;
    if ((uint32_t)lead_us > kMaxDelayUs) lead_us = (int32_t)kMaxDelayUs;
    startLocked(now_ticks + (uint32_t)lead_us * kTicksPerUs, width_ticks, now_ticks, now_us);
  }
}

void cancel() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    stopLocked();
    g_fired = false;
    g_edge_armed = false;
    g_edge_taken = false;
  }
}

void armEdge(uint32_t not_before_us, uint32_t delay_us, uint32_t width_us, uint32_t min_pulse_us) {
  uint32_t width_ticks = widthTicks(width_us);
  if (delay_us > kMaxDelayUs) delay_us = kMaxDelayUs;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (g_edge_taken) return;
    uint32_t now_us = micros();
    uint32_t now_ticks = ticksNow();
    int32_t ahead = (int32_t)(not_before_us - now_us);
    g_edge_not_before = now_ticks + (ahead > 0 ? (uint32_t)ahead * kTicksPerUs : 0);
    g_edge_delay_us = delay_us;
    g_edge_width_ticks = width_ticks;
    g_edge_min_ticks = widthTicks(min_pulse_us);
    g_edge_armed = true;
    bm_zero_armed = 0;  // poll() sets it again once the edge is due
  }
}

bool disarmEdge(uint32_t* edge_us, uint32_t* at_us) {
  bool taken;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    g_edge_armed = false;
    bm_zero_armed = 0;
    taken = g_edge_taken;
    g_edge_taken = false;
    *edge_us = g_edge_us;
    // Not re-armed while taken, so the delay is still the one the shot was scheduled with.
    *at_us = g_edge_us + g_edge_delay_us;
  }
  return taken;
}

bool onBeamEdge(uint32_t read_tick) {
  const uint32_t edge_tick = read_tick - kBeamLatencyTicks;
  const bool raised = bm_zero_armed;  // the entry stub has raised the shutter already
  bm_zero_armed = 0;
  if (!g_edge_armed || (int32_t)(edge_tick - g_edge_not_before) < 0) {
    if (raised) pinLow();  // cannot happen (armed only once due), but never leave it high
    return false;
  }
  g_edge_armed = false;
  g_edge_taken = true;
  g_edge_tick = edge_tick;
  if (raised) {
    TIMSK1 &= (uint8_t)~_BV(OCIE1A);
    g_width_ticks = g_edge_width_ticks;
    g_ref_tick = edge_tick;
    const uint32_t rise = read_tick + bm_short_ticks;
    g_fired_rel = rise - edge_tick;
    g_fired = true;
    g_state = HIGH_PULSE;
    armLocked(rise + g_width_ticks);
  } else {
    startLocked(edge_tick + g_edge_delay_us * kTicksPerUs, g_edge_width_ticks, edge_tick, 0);
  }
  g_edge_shot = true;
  return true;
}

void poll() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    const uint32_t d = g_edge_delay_us * kTicksPerUs;  // from the edge; the stub counts from its read
    if (g_edge_armed && d <= kStubMaxTicks && !bm_zero_armed &&
        (int32_t)(ticksNow() - g_edge_not_before) >= 0) {
      bm_short_ticks = (uint8_t)(d > kBeamLatencyTicks ? d - kBeamLatencyTicks : 0);
      bm_zero_armed = 1;
    }
  }
}

void takenAt(uint32_t edge_us) {
  g_edge_us = edge_us;
  g_ref_us = edge_us;
}

void onBeamRelease(uint32_t edge_tick) {
  // A glitch that started the shot, caught before the shutter opened: undo and wait for the
  // real edge. (Once the rig has collected the shot it stands; it only does so after the pulse
  // has proved itself, or when the shutter has already opened.)
  if (!g_edge_shot || !g_edge_taken || g_state != WAIT_START) return;
  if ((uint32_t)(edge_tick - g_edge_tick) >= g_edge_min_ticks) return;
  stopLocked();
  g_edge_taken = false;
  g_edge_armed = true;  // poll() re-enables the delay-0 stub path if needed
}

bool busy() { return g_state != IDLE; }

bool takeFired(uint32_t* start_us) {
  bool fired;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    fired = g_fired;
    if (fired) {
      // Relative to the reference in micros() (shift: a 32-bit division would be a library call).
    static_assert(kTicksPerUs == 2, "the shift below divides by 2");
    *start_us = g_ref_us + (g_fired_rel >> 1);
      g_fired = false;
    }
  }
  return fired;
}

}  // namespace shutter
}  // namespace bm

ISR(TIMER1_OVF_vect) { ++bm::shutter::g_hi; }

// Runs on every match of the low 16 bits, kSpinTicks before the target's; acts only on the lap
// of the 32-bit target (it may run late behind another interrupt without missing the edge).
ISR(TIMER1_COMPA_vect) {
  using namespace bm::shutter;
  const uint32_t target = g_target;
  if ((int32_t)(target - ticksNow()) > (int32_t)(kSpinTicks + 64)) return;  // an earlier lap
  actLocked(target);
}
