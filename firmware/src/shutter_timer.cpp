#include "shutter_timer.h"

#include <Arduino.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "pins.h"

#if PIN_SHUTTER != 9
#error "the shutter is OC1A, which is D9: adapt shutter_timer.cpp together with PIN_SHUTTER"
#endif

// Set by poll() while a beam-edge shot with a short delay is armed and due: the beam-break ISR's
// entry stub (main.cpp) then sets OCR1A to its TCNT1 count plus this many ticks and connects OC1A
// in set mode itself. 0 = not armed.
extern "C" volatile uint8_t bm_stub_lead __attribute__((used, externally_visible));
volatile uint8_t bm_stub_lead;

namespace bm {
namespace shutter {

namespace {

// Timer1 ticks from the beam edge to the stub's TCNT1 read (interrupt response, vector jump and
// four instructions, ~12 cycles; TCNT1 shows the tick begun before the read, so 1 tick makes the
// shutter rise within +-0.3 us of edge + delay in simavr, 2 made it ~0.5 us early).
const uint32_t kBeamLatencyTicks = 1;
// Delays up to this (ticks) are set up by the stub: the C handler gets to it only ~25 us after
// the edge.
const uint32_t kStubMaxTicks = 100;
// The stub connects OC1A ~21 cycles after its TCNT1 read, when TCNT1 may have moved on by 3: its
// OCR1A lies at least this far beyond the count read, so the compare unit acts on that match.
const uint8_t kStubMinLead = 4;
// The C paths connect OC1A ~60 cycles after their TCNT1 read: a target closer than this is moved
// to the earliest match that can still be set up (delay 0 without the stub, a very short pulse).
const uint32_t kMinLead = 12;
// TCNT1 takes every 16-bit value once per lap: a compare match recurs every 65536 ticks.
const int32_t kLap = 65536;

const uint8_t kComSet = _BV(COM1A1) | _BV(COM1A0);  // OC1A set on compare match
const uint8_t kComClear = _BV(COM1A1);              // OC1A cleared on compare match

enum State : uint8_t { IDLE = 0, WAIT_START, HIGH_PULSE };

const uint8_t kTicksPerUs = 2;  // F_CPU / 8 at 16 MHz
const uint32_t kMaxDelayUs = 1000000000UL;  // keeps delay * 2 ticks inside int32_t

volatile uint16_t g_hi;        // Timer1 overflow count: bits 16..31 of the tick counter
volatile State g_state = IDLE;
volatile uint32_t g_target;    // tick the pin changes at next (TCNT1 stepping to it)
// OC1A is in the mode that acts on g_target's match (set while waiting, clear while high), and
// that match is the next one. Otherwise the target is laps away and OC1A is in the mode that
// leaves the pin alone (disconnected while waiting, set while high) until the lap before.
volatile bool g_acting;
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
volatile uint8_t g_edge_lead;  // what poll() gives the stub (bm_stub_lead) once due; 0: no stub
volatile uint32_t g_edge_width_ticks;
volatile uint32_t g_edge_min_ticks;
volatile uint32_t g_edge_tick;  // edge of the taken shot
volatile uint32_t g_edge_us;

// 32-bit tick count; call with interrupts disabled (also because the stub uses Timer1's 16-bit
// TEMP register). TCNT1 must be read before TOV1: in one expression the compiler read TIFR1
// first, and a wrap between the two reads gave a tick one lap (32.768 ms) early, so the compare
// ISR took its lap for an earlier one and fired a lap late.
inline uint32_t ticksNow() {
  const uint16_t tcnt = TCNT1;
  const bool ovf = (TIFR1 & _BV(TOV1)) != 0;
  return extendTicks(tcnt, ovf);
}

// The next pin change at `target` (ticks), made by the compare unit in `mode`. The match of
// OCR1A = target - 1 moves the pin as TCNT1 steps to target; OC1A gets that mode only when this
// match is the next one (at most a lap ahead), else the compare ISR of the lap before sets it.
// No TIFR1 write to drop a stale match flag: simavr (1.6) clears a pending TOV1 with it, and the
// lost overflow put every later tick one lap behind. A stale flag only runs the ISR, which checks.
void programLocked(uint32_t target, uint8_t mode) {
  OCR1A = (uint16_t)(target - 1);
  const uint32_t now = ticksNow();  // read after the OCR1A write: see the lap test below
  const int32_t ahead = (int32_t)(target - now);
  if (ahead <= (int32_t)kMinLead) {  // due already: the earliest match that can still be set up
    target = now + kMinLead;
    OCR1A = (uint16_t)(target - 1);
  }
  // ahead <= kLap: this lap's match of OCR1A was at or before `now`, the next one is the target
  // (also for the target just moved: ahead is then at most kMinLead).
  const bool acting = ahead <= kLap;
  if (acting) TCCR1A = mode;
  g_acting = acting;
  g_target = target;
  TIMSK1 |= _BV(OCIE1A);
}

// Drops the pin if it is high and forgets the shot. OC1A's own register may hold a high level
// (a pulse, or a rise due this very tick): switching to "clear" and forcing a match two ticks on
// empties it before the pin goes back to PORTB1 (0). (FOC1A would do it at once, but simavr 1.6
// does not model it.) At most 1.5 us.
void stopLocked() {
  bm_stub_lead = 0;
  TIMSK1 &= (uint8_t)~_BV(OCIE1A);
  if (TCCR1A != 0) {
    TCCR1A = kComClear;
    const uint16_t t = TCNT1;
    OCR1A = (uint16_t)(t + 2);
    while ((int16_t)(TCNT1 - (uint16_t)(t + 3)) < 0) {
    }
    TCCR1A = 0;
  }
  g_acting = false;
  g_state = IDLE;
  g_edge_shot = false;
}

// One copy of the clamp (inlined, its four uses cost ~60 bytes of flash more).
__attribute__((noinline)) uint32_t clampUs(uint32_t us) { return us > kMaxDelayUs ? kMaxDelayUs : us; }

uint32_t widthTicks(uint32_t width_us) { return clampUs(width_us) * kTicksPerUs; }

// Interrupts off: a shot at target (ticks), reported relative to ref_tick/ref_us.
void startLocked(uint32_t target, uint32_t width_ticks, uint32_t ref_tick, uint32_t ref_us) {
  stopLocked();
  g_width_ticks = width_ticks;
  g_ref_tick = ref_tick;
  g_ref_us = ref_us;
  g_state = WAIT_START;
  programLocked(target, kComSet);
}

// What the compare unit has done: called by the compare ISR on every match of OCR1A (the pin has
// already moved if OC1A was acting), on a stale match flag, and by the beam ISR once the stub has
// set up a rise (simavr 1.6 runs no ISR for a flag raised while OCIE1A was off, which that rise
// may well have been). Works out from the 32-bit target which of these it is; idempotent.
void serviceLocked() {
  const State state = g_state;
  if (state == IDLE) return;
  const uint32_t target = g_target;
  const int32_t late = (int32_t)(ticksNow() - target);
  if (!g_acting) {
    // An earlier lap's match: from the lap before the target's on, the next match is the target.
    if (late >= -kLap) programLocked(target, state == WAIT_START ? kComSet : kComClear);
    return;
  }
  if (late < 0) return;  // a stale flag: the match is still ahead
  if (state == WAIT_START) {
    g_fired_rel = target - g_ref_tick;  // the start as the pin shows it: the match tick
    g_fired = true;
    g_state = HIGH_PULSE;
    programLocked(target + g_width_ticks, kComClear);  // laps away: "set" keeps it high meanwhile
  } else {
    TCCR1A = 0;  // OC1A is low: back to PORTB1 (0), where ABORT and a reset find the line
    TIMSK1 &= (uint8_t)~_BV(OCIE1A);
    g_acting = false;
    g_state = IDLE;
    g_edge_shot = false;
  }
}

}  // namespace

uint32_t extendTicks(uint16_t tcnt, bool overflow_pending) {
  uint16_t hi = g_hi;
  if (overflow_pending && tcnt < 0x8000) ++hi;
  return ((uint32_t)hi << 16) | tcnt;
}

void begin() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    SHUTTER_PORT &= (uint8_t)~_BV(SHUTTER_BIT);  // what the pin shows while OC1A is disconnected
    SHUTTER_DDR |= _BV(SHUTTER_BIT);
    TCCR1A = 0;            // normal mode, OC1A/OC1B disconnected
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
    startLocked(now_ticks + widthTicks((uint32_t)lead_us), width_ticks, now_ticks, now_us);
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
  delay_us = clampUs(delay_us);
  // The stub's OCR1A offset from its read: the pin rises at read + lead + 1 = edge + delay, or as
  // early as the stub can make it. 0: a delay for the C handler.
  const uint32_t d = delay_us * kTicksPerUs;
  uint8_t lead = 0;
  if (d <= kStubMaxTicks) {
    const int8_t l = (int8_t)d - (int8_t)(kBeamLatencyTicks + 1);
    lead = l > (int8_t)kStubMinLead ? (uint8_t)l : kStubMinLead;
  }
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (g_edge_taken) return;
    uint32_t now_us = micros();
    uint32_t now_ticks = ticksNow();
    int32_t ahead = (int32_t)(not_before_us - now_us);
    g_edge_not_before = now_ticks + (ahead > 0 ? (uint32_t)ahead * kTicksPerUs : 0);
    g_edge_delay_us = delay_us;
    g_edge_width_ticks = width_ticks;
    g_edge_min_ticks = widthTicks(min_pulse_us);
    g_edge_lead = lead;
    g_edge_armed = true;
    bm_stub_lead = 0;  // poll() sets it again once the edge is due
  }
  // Already due (the usual case): the stub at once, not a loop pass later. An edge in between
  // (it came 0.7 ms after WAIT_EDGE in a trial) went the C handler's way, ~20 us late.
  poll();
}

bool disarmEdge(uint32_t* edge_us, uint32_t* at_us) {
  bool taken;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    g_edge_armed = false;
    bm_stub_lead = 0;
    taken = g_edge_taken;
    g_edge_taken = false;
    const uint32_t edge = g_edge_us;  // one volatile read (flash)
    *edge_us = edge;
    // Not re-armed while taken, so the delay is still the one the shot was scheduled with.
    *at_us = edge + g_edge_delay_us;
  }
  return taken;
}

bool onBeamEdge(uint32_t read_tick) {
  const uint32_t edge_tick = read_tick - kBeamLatencyTicks;
  const uint8_t lead = bm_stub_lead;  // non-zero: the entry stub has set up the rise already
  bm_stub_lead = 0;
  if (!g_edge_armed || (int32_t)(edge_tick - g_edge_not_before) < 0) {
    if (lead) stopLocked();  // cannot happen (armed only once due), but never leave it connected
    return false;
  }
  g_edge_armed = false;
  g_edge_taken = true;
  g_edge_tick = edge_tick;
  if (lead) {
    g_width_ticks = g_edge_width_ticks;
    g_ref_tick = edge_tick;
    g_target = read_tick + lead + 1;  // OCR1A = read + lead: the pin rises as TCNT1 leaves it
    g_acting = true;
    g_state = WAIT_START;
    TIMSK1 |= _BV(OCIE1A);
    serviceLocked();  // the rise is likely over already (delay 0: ~4 us after the edge)
  } else {
    startLocked(edge_tick + g_edge_delay_us * kTicksPerUs, g_edge_width_ticks, edge_tick, 0);
  }
  g_edge_shot = true;
  return true;
}

__attribute__((noinline)) void poll() {
  // Once armed (or with nothing to arm) without disabling interrupts: a beam edge that comes
  // while they are off is read, and shot, that much later.
  if (bm_stub_lead || !g_edge_lead || !g_edge_armed) return;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (g_edge_armed && g_state == IDLE && (int32_t)(ticksNow() - g_edge_not_before) >= 0)
      bm_stub_lead = g_edge_lead;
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
  if (g_acting && (int32_t)(ticksNow() - g_target) >= 0) return;  // it rose; the ISR is pending
  stopLocked();
  g_edge_taken = false;
  g_edge_armed = true;  // poll() re-enables the stub path if needed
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

// Every match of OCR1A runs this (the compare unit has already moved the pin if it was acting);
// so does a stale match flag, and the beam ISR after the stub set up a rise.
ISR(TIMER1_COMPA_vect) { bm::shutter::serviceLocked(); }
