// Shutter pulse timed by Timer1 output-compare A, in the micros() time base.
//
// Timer1 runs free at F_CPU/8 (0.5 us per tick) in normal mode; its overflow interrupt extends it
// to 32 bits (wraps after 35.8 minutes; only unsigned differences are used). scheduleShutter()
// maps the requested micros() time onto that counter once (reading micros() and TCNT1 together
// with interrupts off, so the mapping error is micros()' own 4 us resolution), then the compare-A
// interrupt raises D9 at the target tick and drops it width_us later. Compare matches recur every
// 65536 ticks (32.8 ms), so any delay up to ~17 minutes works: the ISR simply ignores matches
// until the 32-bit target is due. The edge lands within the compare-ISR latency (a few us, worse
// case tens of us behind another ISR) of the target, far inside the 0.1 ms budget, whatever the
// main loop is doing. For a shot timed from a beam edge the beam-break ISR does the scheduling
// itself (armEdge/onBeamEdge), so the main loop's latency does not count either: only the
// delay-0 shot waits for nothing but that ISR.
//
// Arduino's init() puts Timer1 into 8-bit phase-correct PWM; begin() takes it over, so
// analogWrite() must not be used on D9/D10 (nothing in this firmware does).
#ifndef BM_SHUTTER_TIMER_H
#define BM_SHUTTER_TIMER_H

#include <stdint.h>

namespace bm {
namespace shutter {

void begin();
// Replaces any pending shot. A start time already past fires at once; one less than 40 us away is
// timed by spinning.
void schedule(uint32_t at_us, uint32_t width_us);
// Cancels a pending shot (and the beam-edge shot, armed or taken) and drops the line if it is high.
void cancel();
// Beam-edge shot (Hal::armEdgeShutter): the next beam edge at or after not_before_us schedules the
// shutter at edge + delay_us itself. Ignored while a taken shot has not been collected.
void armEdge(uint32_t not_before_us, uint32_t delay_us, uint32_t width_us);
// Disarms; true once per taken shot, with its edge and planned start.
bool disarmEdge(uint32_t* edge_us, uint32_t* at_us);
// Called by the beam-break ISR (interrupts off) with the edge's micros() timestamp.
void onBeamEdge(uint32_t edge_us);
// True from schedule() until the pulse has ended (or cancel()).
bool busy();
// If the rising edge happened since the last call: stores its micros() time and returns true.
bool takeFired(uint32_t* start_us);

}  // namespace shutter
}  // namespace bm

#endif  // BM_SHUTTER_TIMER_H
