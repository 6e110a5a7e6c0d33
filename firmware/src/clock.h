// The time base: Timer0 at clk/64 (4 us per count), its overflow counted in an interrupt, read by
// the Arduino core's micros() name and formula, so every caller (main.cpp, shutter_timer,
// i2c_master) keeps its meaning. This file and main.cpp's main() replace the core's wiring.c
// (init(), millis(), delay()) and main.cpp: the firmware needs none of millis()'s bookkeeping,
// which made Timer0's interrupt ~2x longer (an edge meeting it is timestamped that much later),
// nor the timer and ADC set-up init() did for analogWrite()/analogRead() (~200 bytes of flash).
#ifndef BM_CLOCK_H
#define BM_CLOCK_H

#include <stdint.h>

namespace bm {
namespace clock {

// Timer0: fast PWM (D5's motor PWM runs on its compare unit B), clk/64, overflow interrupt on.
// Interrupts must be enabled afterwards for micros() to advance past 1 ms.
void begin();

}  // namespace clock
}  // namespace bm

// Microseconds since clock::begin(), in 4 us steps, wrapping after ~71.6 min (as Arduino's).
extern "C" unsigned long micros(void);

#endif  // BM_CLOCK_H
