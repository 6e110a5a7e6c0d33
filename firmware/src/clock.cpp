#include "clock.h"

#include <avr/interrupt.h>
#include <avr/io.h>

static_assert(F_CPU == 16000000L, "micros() counts 4 us per Timer0 tick: clk/64 at 16 MHz");

namespace {
volatile uint32_t g_overflows;  // Timer0 overflows: 1024 us each
}  // namespace

ISR(TIMER0_OVF_vect) { g_overflows = g_overflows + 1; }

namespace bm {
namespace clock {

void begin() {
  TCCR0A = _BV(WGM01) | _BV(WGM00);  // fast PWM, compare outputs disconnected
  TCCR0B = _BV(CS01) | _BV(CS00);    // clk/64
  TIMSK0 = _BV(TOIE0);
}

}  // namespace clock
}  // namespace bm

// Arduino's micros(): an overflow pending but not yet counted (interrupts off, or this read raced
// it) is added when the count has already wrapped past it (t < 255).
extern "C" unsigned long micros(void) {
  const uint8_t sreg = SREG;
  cli();
  uint32_t m = g_overflows;
  const uint8_t t = TCNT0;
  if ((TIFR0 & _BV(TOV0)) && t < 255) ++m;
  SREG = sreg;
  return ((m << 8) + t) * 4;
}
