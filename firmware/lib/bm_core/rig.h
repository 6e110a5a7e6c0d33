// The rig application: owns the tachometer, speed controller, stability gate and trigger,
// parses and answers serial commands, emits telemetry and events, and runs the safety logic
// (host-silence watchdog, stall and overspeed detection, button). Hardware-free: all outputs go
// through Hal, all inputs come in with explicit micros() timestamps. Times are only compared by
// unsigned differences, so the 71.6-minute micros() wrap is harmless.
#ifndef BM_RIG_H
#define BM_RIG_H

#include <stdint.h>

#include "config.h"
#include "hal.h"
#include "motor_tune.h"
#include "protocol.h"
#include "settings.h"
#include "speed_controller.h"
#include "stability_gate.h"
#include "tachometer.h"
#include "trigger.h"

namespace bm {

enum Fault {
  FAULT_NONE = 0,
  FAULT_WATCHDOG,        // host silent while the motor ran: ramped down
  FAULT_STALL,           // duty high, no beam breaks: motor off, latched
  FAULT_OVERSPEED,       // measured above the overspeed limit: motor off, latched
  FAULT_STABLE_TIMEOUT,  // trigger aborted: never stable
  FAULT_EDGE_TIMEOUT,    // trigger aborted: no beam break
  FAULT_NO_SHUTTER,      // trigger aborted: shutter never confirmed by the glue
  FAULT_GLITCH_SHOT,     // a shot (delay shorter than a glitch) was timed from a glitch: discard it
  FAULT_COUNT
};
const char* faultName(Fault f);  // "WATCHDOG", ...; flash string on AVR

// Snapshot for the LCD and for tests. Speeds are magnitudes in mm/s; direction is separate.
struct RigStatus {
  int32_t target_mmps;      // requested speed
  int32_t setpoint_mmps;    // ramped setpoint the loop tracks
  int32_t measured_mmps;    // tachometer
  uint32_t delay_us;        // trigger delay setting
  int32_t tol_mmps;         // stability tolerance setting
  uint32_t shot_count;      // shutter pulses confirmed since boot
  uint32_t uptime_ms;       // since begin(), wraps after 49.7 days
  uint16_t shots_remaining; // in the current ARM
  uint8_t duty;             // PWM duty being applied
  TriggerState trigger;
  Fault last_fault;         // most recent fault (FAULT_NONE until one happens)
  bool ccw;                 // direction being driven
  bool target_ccw;          // requested direction
  bool stable;              // stability gate
  bool fault_latched;       // STALL/OVERSPEED: motor commands refused until CLEAR
  bool focus;               // focus line
  bool laser;               // laser line
};

class Rig : private TriggerListener {
 public:
  explicit Rig(Hal& hal);
  void begin(uint32_t now_us);                   // applies defaults, sends the banner
  void onByte(char c, uint32_t now_us);          // serial input byte
  // The glue's receive buffer overflowed: bytes after the ones already passed to onByte() were
  // dropped. The torn line is answered with ERR,13 (docs/protocol.md §4) and not run. `drained`:
  // nothing has arrived after the gap yet; at a line end that means the lost bytes were the end
  // of the host's burst, so ERR,13 goes out now and the next line is not taken for a torn one.
  void onInputLost(bool drained);
  // Beam edges from the INT1 ISR (queued): the beam interrupted (rising edge on D3, the edge
  // shots are timed from) and restored (falling edge). A rising edge counts once its pulse has
  // proved not to be a glitch (Tachometer::minPulseUs): at its falling edge, or by poll() once it
  // has lasted BEAM_CONFIRM_MARGIN_US longer than that.
  void onBeamBreak(uint32_t edge_us);
  void onBeamRelease(uint32_t edge_us);
  void onButton(bool pressed, uint32_t now_us);  // raw or debounced level; Rig debounces
  void onShutterFired(uint32_t start_us);        // actual shutter edge reported by the glue
  void poll(uint32_t now_us);                    // every loop iteration
  const RigStatus& status() const { return status_; }
  // The motor the speed controller models (TUNE's record; kDefaultMotorModel at boot).
  // As TUNE leaves it (the keys too, so a later SET keeps it); the record is not written.
  void setMotorModel(const MotorModel& m) {
    applyMotorModel(m);
    ctrl_.setMotorModel(m);
  }
  const MotorModel& motorModel() const { return ctrl_.motorModel(); }

 private:
  // TriggerListener
  void onTriggerState(TriggerState s);
  void onTriggerFault(TriggerFault f);
  void onShot(const ShotRecord& shot);

  // Work that emits events runs after the reply to the command that asked for it.
  enum Action { ACT_NONE, ACT_ARM, ACT_FIRE, ACT_ABORT, ACT_STOP, ACT_HALT, ACT_TUNE };
  enum StopMode { STOP_RAMP, STOP_SAFE, STOP_NOW };

  void advanceClock(uint32_t now_us);
  void runAction();
  void noteStable();
  void handleLine(char* line);
  ErrorCode dispatch(Request& req, LineWriter& out);
  ErrorCode doSetKey(SettingKey k, const char* text, LineWriter& out);
  ErrorCode mayStart(bool idle_trigger) const;
  ErrorCode checkSpeed(int32_t mmps) const;
  ErrorCode applySpeed(int32_t mmps);
  ErrorCode doLegacy(Request& req, LineWriter& out);
  void applySettings();
  void controlStep();
  void tuneStep(uint32_t now_us);
  void applyMotorModel(const MotorModel& m);
  uint8_t motorDuty() const { return tune_.running() ? tune_.duty() : ctrl_.duty(); }
  void checkSafety(uint32_t now_us);
  void sendError(ErrorCode code, bool with_checksum);
  void sendTelemetry();
  void sendBanner();
  void sendRecordInfo();
  void beginEvent(LineWriter& w, const char* flash_name);
  void sendEvent(const char* flash_name, const char* flash_arg);
  void raiseFault(Fault f);
  void stopMotor(StopMode mode);
  void confirmRise(uint32_t edge_us);
  bool stalled(uint32_t now_us);
  void buttonStep(uint32_t now_us);
  void refreshStatus();
  void outputs();

  Hal& hal_;
  Tachometer tach_;
  SpeedController ctrl_;
  StabilityGate gate_;
  Trigger trig_;
  MotorTune tune_;
  Settings settings_;
  LineAssembler rx_;
  RigStatus status_;
  uint32_t last_now_us_;
  uint32_t ms_accum_us_;      // sub-millisecond remainder of the uptime clock
  uint32_t last_ctrl_us_;
  uint32_t last_tel_ms_;
  uint32_t last_rx_ms_;       // uptime of the last received line
  uint32_t last_byte_ms_;     // uptime of the last received byte
  uint32_t stall_since_us_;   // the later of the drive start and the last real beam transition
  uint32_t duty_high_since_us_;  // since when the duty has been at or above the stall duty
  uint32_t pending_rise_us_;  // rising edge waiting to prove it is not a glitch
  uint32_t glitch_rise_us_;   // rising edge of the last pulse rejected as a glitch
  uint32_t button_change_us_;
  uint32_t button_down_us_;
  uint16_t action_shots_;
  Action action_;
  bool stall_timing_;
  bool duty_high_;
  bool have_pending_;
  bool watchdog_tripped_;
  bool button_raw_;
  bool button_state_;
  bool button_long_done_;
  bool fault_latched_;
  uint8_t record_info_;       // 1 + the boot's RecordStatus until #TUNE has been sent, then 0
  bool started_;
};

}  // namespace bm

#endif  // BM_RIG_H
