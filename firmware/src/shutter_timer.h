// Shutter pulse on D9 = OC1A, driven by Timer1's output-compare unit, in the micros() time base.
//
// Timer1 runs free at F_CPU/8 (0.5 us per tick) in normal mode; its overflow interrupt extends it
// to 32 bits (wraps after 35.8 minutes; only unsigned differences are used). The compare unit
// itself raises the pin ("set on compare match") and drops it ("clear") on the target tick, so
// the edges are exact to the tick whatever interrupt or loop work is under way, and the start the
// rig is told is that tick; the compare interrupt only moves on to the next action. A match
// recurs every lap of 65536 ticks (32.8 ms): OC1A gets the acting mode only once the target's
// match is the next one (from the compare interrupt of the lap before), and stays in a mode that
// leaves the pin alone until then (disconnected while waiting, "set" while high). Between shots
// OC1A is disconnected and the pin shows PORTB1, which stays 0: cancel() empties OC1A's register
// with a forced "clear" match (~1 us) before giving the pin back to it, and a reset (the watchdog)
// disconnects it in hardware.
//
// A shot timed from a beam edge is set up by the beam-break interrupt itself, from the Timer1
// count it read on entry (corrected for the fixed interrupt latency), not from micros() (4 us
// steps, read later); delays up to 50 us by its entry stub (main.cpp), which writes OCR1A and
// connects OC1A a dozen cycles after the edge. A start that is already due (delay 0) is put on
// the earliest compare match that can still be set up: 5 ticks after the stub's read, ~3 us after
// the edge.
//
// Arduino's init() puts Timer1 into 8-bit phase-correct PWM; begin() takes it over, so
// analogWrite() must not be used on D9/D10 (nothing in this firmware does).
#ifndef BM_SHUTTER_TIMER_H
#define BM_SHUTTER_TIMER_H

#include <stdint.h>

namespace bm {
namespace shutter {

void begin();
// Replaces any pending shot. A start time already past fires as soon as the compare unit can.
void schedule(uint32_t at_us, uint32_t width_us);
// Cancels a pending shot (and the beam-edge shot, armed or taken) and drops the line if it is high.
void cancel();
// Beam-edge shot (Hal::armEdgeShutter): the next beam edge at or after not_before_us schedules the
// shutter at edge + delay_us itself; if that beam break ends within min_pulse_us (a glitch) before
// the shutter has opened, the shot is cancelled and the edge shot armed again. Ignored while a
// taken shot has not been collected.
void armEdge(uint32_t not_before_us, uint32_t delay_us, uint32_t width_us, uint32_t min_pulse_us);
// Disarms; true once per taken shot, with its edge and planned start.
bool disarmEdge(uint32_t* edge_us, uint32_t* at_us);
// 32-bit Timer1 count from a TCNT1 value read in an interrupt (interrupts off): an overflow that is
// pending but not yet serviced counts when the value has already wrapped.
uint32_t extendTicks(uint16_t tcnt, bool overflow_pending);
// Called by the beam-break ISR (interrupts off) with the edge's Timer1 tick: the beam interrupted
// (returns true if the edge shot was taken; then call takenAt() with the edge's micros() time) or
// restored.
bool onBeamEdge(uint32_t read_tick);
void takenAt(uint32_t edge_us);
void onBeamRelease(uint32_t edge_tick);
// Every loop pass: lets the beam-break ISR's entry stub set up a short-delay shot itself once the
// armed edge is due (a dozen cycles after the edge instead of the C handler's ~100).
void poll();
// True from schedule() until the pulse has ended (or cancel()).
bool busy();
// If the rising edge happened since the last call: stores its micros() time and returns true.
bool takeFired(uint32_t* start_us);

}  // namespace shutter
}  // namespace bm

#endif  // BM_SHUTTER_TIMER_H
