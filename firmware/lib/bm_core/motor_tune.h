// TUNE: identifies the motor + rod as a first-order plant, steady speed = gain * (duty - deadband)
// approached with time constant tau, from one bounded open-loop test (docs/firmware.md, "Tuning"):
//   RAMP  duty rises from 0 at 10 counts/s until the
//         speed over one slot reaches the low level (0.2 m/s, or max_speed / 3 if lower);
//   LOW   that duty d1 is held until the speed has settled (two consecutive windows of >= 1 s
//         agree within 0.4 %): v1;
//   HIGH  a step to d2 = d1 + max(d1 / 2, 20) (<= max_duty) is held until settled: v2.
// gain = (v2 - v1) / (d2 - d1), deadband = d1 - v1 / gain, and tau from the area between the step
// response and its final value, which the slot count measures exactly:
//   distance(t_e..t_b) = v1 (t0 - t_e) + v2 (t_b - t0) - (v2 - v1) tau
// (t_e: the beam break that ended LOW, t0: the step, t_b: the one that ended HIGH).
// A speed above min(max_speed, 1.5 m/s) ends the test (TOO_FAST).
// Bounded: the whole test ends within kTuneMaxMs; failures are named (Failure).
// Hardware-free: fed explicit micros() timestamps and beam edges, returns duty commands; times are
// kept in ms since the start (uint16: RAM is 2 KB on the AVR).
#ifndef BM_MOTOR_TUNE_H
#define BM_MOTOR_TUNE_H

#include <stdint.h>

#include "motor_record.h"

namespace bm {

static const uint16_t kTuneMaxMs = 30000;

class MotorTune {
 public:
  enum Phase { PHASE_IDLE, PHASE_RAMP, PHASE_LOW, PHASE_HIGH };
  enum Outcome { TUNE_RUNNING, TUNE_DONE, TUNE_FAILED };
  enum Failure {
    FAIL_NONE = 0,
    FAIL_ABORTED,    // STOP, HALT, the host-silence watchdog or a fault ended it
    FAIL_NO_MOTION,  // no beam break at the highest duty allowed: jammed, or too weak for max_duty
    FAIL_STALL,      // the rod stopped turning during the test
    FAIL_TOO_FAST,   // faster than min(max_speed, 1.5 m/s): the motor is too strong for the test
    FAIL_TIMEOUT,    // not settled within kTuneMaxMs
    FAIL_BAD_FIT,    // the speeds do not fit the model (or the duty range is too narrow)
    FAIL_COUNT
  };
  static const char* failureName(Failure f);  // "ABORTED", ...; flash string on AVR

  MotorTune() : phase_(PHASE_IDLE), failure_(FAIL_NONE) {}
  // Starts from rest. max_duty caps every duty; max_speed_mmps lowers the test's speeds.
  void start(uint32_t now_us, uint8_t max_duty, int32_t max_speed_mmps);
  // A confirmed beam break (rising edge: one slot of marker travel).
  void onEdge(uint32_t edge_us);
  // Once per control period. Writes the duty to apply; TUNE_DONE fills *result (then idle, duty 0),
  // TUNE_FAILED sets failure() (then idle, duty 0).
  Outcome update(uint32_t now_us, uint8_t* duty, MotorModel* result);
  void abort();
  bool running() const { return phase_ != PHASE_IDLE; }
  uint8_t duty() const { return running() ? duty_ : 0; }  // what update() last returned
  Phase phase() const { return (Phase)phase_; }
  Failure failure() const { return (Failure)failure_; }

 private:
  uint16_t msSince(uint32_t t_us) const;
  void enter(uint8_t phase, uint16_t t);
  uint8_t secondLevel() const;
  bool fit(MotorModel* m) const;
  Outcome fail(Failure f);

  uint32_t start_us_;
  uint32_t win_us_;         // the beam break that started the current averaging window
  uint16_t last_edge_ms_;   // latest beam break
  uint16_t phase_ms_;       // RAMP: the first beam break; LOW/HIGH: phase start
  uint16_t edge_e_ms_;      // the beam break that ended LOW
  uint16_t step_ms_;        // the step to d2
  uint16_t prev_v16_;       // the previous window's speed, 1/16 mm/s (0: none yet)
  uint16_t v1_v16_;         // LOW's speed, 1/16 mm/s
  uint16_t vmax_mmps_;      // the test stays below this
  int16_t diff_v16_;        // the last window's speed minus the one before (0: no pair yet)
  int16_t diff1_v16_;       // ... as it was when LOW ended
  uint16_t span_ms_;        // the last window's length
  uint16_t span1_ms_;       // ... as it was when LOW ended
  uint8_t edges_;           // beam breaks since the one that ended LOW
  uint8_t win_n_;           // slots in the current window
  uint8_t max_duty_;
  uint8_t base_duty_;       // RAMP: duty at the first beam break
  uint8_t d1_, d2_, duty_;
  uint8_t phase_;
  uint8_t failure_;
  bool moved_;
  bool win_open_;           // win_us_ is set (HIGH's window starts at its first beam break)
  bool settled_;            // the current phase's speed has settled (at the last edge)
};

}  // namespace bm

#endif  // BM_MOTOR_TUNE_H
