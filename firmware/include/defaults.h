// Default run-time settings, applied at boot. Every one can be read and changed over the serial
// link with GET/SET (key names in docs/protocol.md). Units are part of each name.
// Paper values (Nonsakhoo & Saiyod, Appendix I) are marked "paper".
#ifndef BM_DEFAULTS_H
#define BM_DEFAULTS_H

#include "config.h"

// Stability gate: |measured - target| <= tolerance (paper: 0.01 m/s) for HOLD_COUNT consecutive
// tachometer readings (one per accepted beam break) and, if HOLD_MS > 0, for at least HOLD_MS.
#define DEFAULT_TOLERANCE_MMPS 10
#define DEFAULT_HOLD_COUNT 20
#define DEFAULT_HOLD_MS 0

// Trigger timing.
#define DEFAULT_DELAY_US 0UL            // beam-break edge -> shutter edge
#define DEFAULT_FOCUS_LEAD_MS 500       // focus line on this long before the trigger may fire
#define DEFAULT_PULSE_MS 100            // shutter pulse width
#define DEFAULT_RELEASE_MS 200          // focus held this long after the shutter pulse ends
#define DEFAULT_STABLE_TIMEOUT_MS 30000 // armed but not stable this long -> fault, abort
#define DEFAULT_EDGE_TIMEOUT_MS 5000    // stable but no beam break this long -> fault, abort
#define DEFAULT_SHOTS 1                 // shots per ARM

// Telemetry period (ms); 0 = off (the host turns it on with SET,tel_ms,<ms>).
#define DEFAULT_TELEMETRY_MS 0
// Host-silence watchdog (ms): motor running and no line from the host for this long -> ramp down
// and fault. 0 disables it.
#define DEFAULT_WATCHDOG_MS 2000

// Speed controller: the motor model (motor_model.h; TUNE) gives the feed-forward. kp, ki, ff_gain
// and ff_offset are firmware 0.2's PI loop and fixed feed-forward, stored for old hosts and unused.
#define DEFAULT_KP_MILLI 0
#define DEFAULT_KI_MILLI 0
#define DEFAULT_FF_GAIN_MILLI 0
#define DEFAULT_FF_OFFSET_MILLI 0
#define DEFAULT_RAMP_MMPS_PER_S 500     // setpoint ramp 0.5 m/s per s
#define DEFAULT_MAX_SPEED_MMPS MAX_SPEED_MMPS
#define DEFAULT_MAX_DUTY PWM_MAX

// Motor model without a TUNE record (firmware/lib/bm_core/motor_model.h, kDefaultMotorModel: the
// tests check that the two agree): gain um/s per duty count, dead band thousandths of a count,
// time constant ms (0 = not known: the controller assumes the family's range, docs/firmware.md).
#define DEFAULT_MOTOR_GAIN_UMPS 30000
#define DEFAULT_MOTOR_DEADBAND 0
#define DEFAULT_MOTOR_TAU_MS 0

// Tachometer.
#define DEFAULT_TACH_WINDOW TACH_MAX_WINDOW   // slots averaged (one revolution)
#define DEFAULT_TACH_TIMEOUT_MS 3000          // no edge this long -> speed 0 (0.05 m/s floor)
#define DEFAULT_GLITCH_PERCENT 40             // edge sooner than 40 % of the last period = glitch

// Safety.
#define DEFAULT_STALL_DUTY 60            // duty at or above this ...
#define DEFAULT_STALL_MS 2000            // ... for this long with no beam break -> motor off, fault
#define DEFAULT_OVERSPEED_MMPS (MAX_SPEED_MMPS + 500)  // measured above this -> motor off, fault

// Laser on at boot (the tachometer needs it).
#define DEFAULT_LASER_ON 1
// Emit an EVT,...,BEAM line for every accepted beam break (noisy; off by default).
#define DEFAULT_BEAM_EVENTS 0

// Paper legacy CSV fields that the closed loop does not use; stored and reported.
#define DEFAULT_VREF_MV 5000             // volts * 1000
#define DEFAULT_PULSE_RATE_MILLI 0       // pulses per second * 1000

#endif  // BM_DEFAULTS_H
