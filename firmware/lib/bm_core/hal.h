// Abstract outputs of the rig. Implemented by the Arduino glue (firmware/src/main.cpp) on the
// board and by fakes in the host tests. bm_core never touches hardware except through this.
#ifndef BM_HAL_H
#define BM_HAL_H

#include <stdint.h>

#include "motor_record.h"

namespace bm {

// The ByteStore part is the board's EEPROM, where TUNE keeps the motor model (motor_record.h).
class Hal : public ByteStore {
 public:
  // 8-bit PWM duty (0 = off, up to PWM_MAX) and direction (false = CW, true = CCW). The glue must
  // apply the direction before the duty; Rig only reverses at duty 0.
  virtual void setMotor(uint8_t duty, bool ccw) = 0;
  virtual void setFocus(bool on) = 0;
  virtual void setLaser(bool on) = 0;
  // Fire the shutter line for width_us starting exactly at at_us (micros() time base). The glue
  // uses a hardware timer compare so the edge lands within <= 0.1 ms of at_us (as soon as possible
  // if at_us is already past), and then calls Rig::onShutterFired(actual_start_us). At most one
  // shot is pending at a time; a new call replaces a pending one.
  virtual void scheduleShutter(uint32_t at_us, uint32_t width_us) = 0;
  // Cancel a pending shot (also one armed for or taken by the beam edge, see below) and drop the
  // shutter line if it is high.
  virtual void cancelShutter() = 0;
  // Beam-edge shot. The main loop needs ~0.2 ms to process a beam edge, up to ~2 ms when a control
  // step or a reply is under way, so a shot scheduled from there would be late for short delays.
  // Armed, the glue's beam-break interrupt starts the shot itself: the first edge timestamped at
  // or after not_before_us schedules the shutter at edge + delay_us for width_us, as
  // scheduleShutter(edge + delay_us, width_us) would, and disarms. If that beam break ends sooner
  // than min_pulse_us after its edge (a glitch) while the shutter has not opened yet, the glue
  // cancels the shot and arms itself again for the next edge. Arming again replaces the
  // parameters unless the shot has already been taken.
  virtual void armEdgeShutter(uint32_t not_before_us, uint32_t delay_us, uint32_t width_us,
                              uint32_t min_pulse_us) = 0;
  // Disarms. Returns true (once per taken shot) if the interrupt had already taken the shot, with
  // the edge it was timed from and its planned start; that shot stays scheduled and is confirmed
  // through Rig::onShutterFired like any other.
  virtual bool disarmEdgeShutter(uint32_t* edge_us, uint32_t* at_us) = 0;
  // One complete protocol line without terminator; the glue appends "\r\n" and writes it.
  virtual void sendLine(const char* line) = 0;

 protected:
  ~Hal() {}
};

}  // namespace bm

#endif  // BM_HAL_H
