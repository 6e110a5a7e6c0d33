// Camera trigger state machine:
//   IDLE -> ARMED (arm; waits for the speed ramp to reach the target) -> FOCUS (focus line on,
//   wait the focus lead time) -> WAIT_STABLE -> WAIT_EDGE (next beam break) -> DELAY (shutter
//   scheduled at edge + delay) -> SHUTTER (pulse) -> RELEASE (focus off after the release time)
//   -> IDLE, or ARMED again while shots remain.
// In WAIT_EDGE the glue is armed (Hal::armEdgeShutter) so that its beam-break interrupt schedules
// the shutter without waiting for the main loop; the trigger adopts that shot when it learns of
// it (the edge, the shutter confirmation, or leaving WAIT_EDGE) and only schedules one itself if
// the interrupt did not, so there is never a second one. The shot is thus committed to the first
// beam edge after the gate was stable, whatever that edge's own speed reading says.
// A manual shot (fire) goes IDLE -> FOCUS -> DELAY (shutter scheduled immediately after the lead)
// -> SHUTTER -> RELEASE -> IDLE, without the speed or the beam.
#ifndef BM_TRIGGER_H
#define BM_TRIGGER_H

#include <stdint.h>

#include "hal.h"

namespace bm {

enum TriggerState {
  TRIG_IDLE = 0,
  TRIG_ARMED,
  TRIG_FOCUS,
  TRIG_WAIT_STABLE,
  TRIG_WAIT_EDGE,
  TRIG_DELAY,
  TRIG_SHUTTER,
  TRIG_RELEASE,
  TRIG_STATE_COUNT
};

enum TriggerFault {
  TRIG_FAULT_NONE = 0,
  TRIG_FAULT_STABLE_TIMEOUT,  // armed, target not reached or not stable in time
  TRIG_FAULT_EDGE_TIMEOUT,    // stable, but no beam break in time
  TRIG_FAULT_NO_SHUTTER       // the glue never confirmed a scheduled shutter
};

struct TriggerTiming {
  uint32_t delay_us;           // beam-break edge -> shutter edge
  uint32_t focus_lead_us;      // focus on -> earliest shutter
  uint32_t pulse_us;           // shutter pulse width
  uint32_t release_us;         // shutter end -> focus off
  uint32_t stable_timeout_us;  // ARMED..WAIT_STABLE budget per shot (0 = none)
  uint32_t edge_timeout_us;    // WAIT_EDGE budget (0 = none)
};

// A shot the glue has confirmed (onShutterFired).
struct ShotRecord {
  uint32_t seq;        // 1, 2, ... since boot
  uint32_t edge_us;    // beam-break edge it was timed from (manual: the scheduling time)
  uint32_t start_us;   // actual shutter start reported by the glue
  uint32_t delay_us;   // the delay setting used
  bool manual;
};

class TriggerListener {
 public:
  virtual void onTriggerState(TriggerState s) = 0;
  virtual void onTriggerFault(TriggerFault f) = 0;
  virtual void onShot(const ShotRecord& shot) = 0;

 protected:
  ~TriggerListener() {}
};

class Trigger {
 public:
  explicit Trigger(Hal& hal);
  void setListener(TriggerListener* l) { listener_ = l; }
  // Also re-arms the beam-edge shot with the new delay and pulse while in WAIT_EDGE.
  void setTiming(const TriggerTiming& t);
  const TriggerTiming& timing() const { return timing_; }

  // Arm for `shots` shots (>= 1). False if not idle.
  bool arm(uint16_t shots, uint32_t now_us);
  // Manual shot, skipping the speed and beam conditions. False while a shutter is already
  // scheduled or open (DELAY, SHUTTER, RELEASE). From ARMED..WAIT_EDGE it replaces the automatic
  // shot (remaining automatic shots are dropped).
  bool fire(uint32_t now_us);
  // From any state: cancel a pending shot, drop focus and shutter, go IDLE.
  void abort();

  void onEdge(uint32_t edge_us);
  void onShutterFired(uint32_t start_us);
  // ready: the speed setpoint has reached a non-zero target; stable: the stability gate;
  // edge_not_before_us: the earliest time a beam edge is plausible (Tachometer::plausibleEdgeUs;
  // the beam-edge shot ignores edges before it and before entering WAIT_EDGE).
  // edge_min_pulse_us: the shortest beam break that is not a glitch (Tachometer::minPulseUs).
  void update(uint32_t now_us, bool ready, bool stable, uint32_t edge_not_before_us,
              uint32_t edge_min_pulse_us);
  void update(uint32_t now_us, bool ready, bool stable, uint32_t edge_not_before_us) {
    update(now_us, ready, stable, edge_not_before_us, 0);
  }
  void update(uint32_t now_us, bool ready, bool stable) { update(now_us, ready, stable, now_us); }

  TriggerState state() const { return state_; }
  bool idle() const { return state_ == TRIG_IDLE; }
  bool manual() const { return manual_; }
  uint16_t shotsRemaining() const { return remaining_; }
  uint32_t shotCount() const { return seq_; }
  const ShotRecord& lastShot() const { return last_; }

 private:
  void enter(TriggerState s, uint32_t now_us);
  void fail(TriggerFault f);
  void schedule(uint32_t at_us, uint32_t edge_us);
  void adopt(uint32_t edge_us, uint32_t at_us);
  void armEdge();
  bool takeEdgeShot();

  Hal& hal_;
  TriggerListener* listener_;
  TriggerTiming timing_;
  ShotRecord last_;
  uint32_t entered_us_;    // when the current state was entered
  uint32_t armed_us_;      // when the current shot was armed (stable timeout base)
  uint32_t edge_us_;       // edge the pending shot is timed from
  uint32_t scheduled_us_;  // planned shutter start
  uint32_t shot_delay_us_; // delay the pending shot was scheduled with (0 for a manual one)
  uint32_t edge_not_before_us_;  // what the beam-edge shot was armed with
  uint32_t edge_min_pulse_us_;
  uint32_t seq_;
  uint16_t remaining_;
  TriggerState state_;
  bool manual_;
};

// Upper-case state name ("IDLE", "WAIT_EDGE", ...) as used on the wire.
const char* triggerStateName(TriggerState s);  // flash string on AVR (see pgm.h)
const char* triggerFaultName(TriggerFault f);  // flash string on AVR

}  // namespace bm

#endif  // BM_TRIGGER_H
