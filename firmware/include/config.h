// Compile-time geometry and limits of the rig (grbl-style: edit here, rebuild).
// Run-time settings that the host may change over the serial link live in defaults.h.
// Hardware-free: included by bm_core and by the Arduino glue alike.
#ifndef BM_CONFIG_H
#define BM_CONFIG_H

// 0.3.1: the fractional dead band (EEPROM record v2); 0.3.0 boards send whole counts.
#define BM_FW_VERSION "0.3.1"
// Bumped whenever a command, reply, telemetry or event format changes. 2: the SHOT event ends with
// the speed of the last slot interval before the shot; fault GLITCH_SHOT. 3: TUNE, its events
// TUNED/TUNE_FAIL, the #TUNE boot line and the keys motor_gain/motor_deadband/motor_tau_ms
// (docs/protocol.md).
#define BM_PROTO_VERSION 3
// BM_PROTO_VERSION, SLOTS_PER_REV and MARKER_RADIUS_MM stay plain integer literals: the boot
// banner is built from them as text at compile time (Rig::sendBanner).

// ---- Geometry --------------------------------------------------------------------------------
// Slots (holes) in the tachometer disk that interrupt the laser/LDR beam.
#define SLOTS_PER_REV 20
// Radius at which the printed marker travels (m). The paper's Appendix I.2 says "shaft diameter
// 0.5 m"; the blurmeter rig uses a 0.5 m rod *radius* (0.5 m from the axis to the marker). The
// integer MARKER_RADIUS_MM is what the code uses; MARKER_RADIUS_M is kept for documentation.
#define MARKER_RADIUS_MM 500
#define MARKER_RADIUS_M 0.5
// Revolutions of the slotted disk per revolution of the marker rod (1 = disk on the rod shaft).
#define GEAR_RATIO 1

// ---- Limits ----------------------------------------------------------------------------------
// Largest PWM duty the glue accepts (8-bit analogWrite-style).
#define PWM_MAX 255
// Hard ceiling for any speed setpoint (mm/s). The run-time max_speed setting can only lower it.
#define MAX_SPEED_MMPS 5000
#define MAX_SPEED_MPS 5.0
// Fixed control-loop period (ms): the PI controller runs once per period.
#define CONTROL_PERIOD_MS 20
// Longest accepted request line, in characters, excluding the line terminator.
#define LINE_MAX 64
// Longest reply/telemetry/event line the firmware produces (excluding "\r\n").
#define REPLY_MAX 96
// Largest tachometer averaging window (slots). 20 = one revolution cancels slot-spacing errors.
#define TACH_MAX_WINDOW 20
// Edges closer than this (us) are always glitches: 1 ms is a slot period at 157 m/s.
#define TACH_MIN_INTERVAL_US 1000UL
// The beam-break interrupt starts an armed shot only from an edge at least this share of the last
// slot period after the previous edge. The tachometer's glitch rule is looser (glitch_pct, 40 %),
// and the main loop used to reject a glitch in between because its reading breaks the stability
// gate; the interrupt cannot wait for that reading. A real edge that comes earlier (a badly
// spaced slot) is still used, scheduled from the main loop instead (late for short delays).
#define EDGE_SHOT_MIN_PERIOD_PCT 75
// A beam break (the beam interrupted by the disk between two slots) lasts a fixed share of a slot
// period; a glitch (electrical noise, a flicker of the LDR) is short. A rising edge only counts
// once its pulse has lasted at least this long (us) and 1/8 of the share measured on the last real
// pulse: 400 us is 2x the longest glitch the firmware is specified to reject (200 us) and less
// than a tenth of a real pulse at MAX_SPEED_MMPS with a 30 % beam-break share.
#define BEAM_MIN_PULSE_US 400UL
// A rising edge whose falling edge has not come this long (us) after BEAM_MIN_PULSE_US is taken as
// a real one (a long pulse must not wait for its end: at 0.05 m/s a beam break lasts ~1 s).
#define BEAM_CONFIRM_MARGIN_US 1000UL
// Stall: while running on target, a beam transition (either edge) is overdue when it has not come
// this long (ms) after the longest gap the commanded speed implies (one slot period times the
// larger of the beam-break share and its complement): a jam is seen within 2.45 s at 0.05 m/s
// with a 30 % share and within ~0.36 s at 1 m/s, while a load step that slows the rod by a third
// is not a stall.
#define STALL_GAP_MARGIN_MS 250
// Safe stop (host-silence watchdog): the setpoint ramps down at least this fast (mm/s per s), so the
// motor is off within 0.25 s of the fault from MAX_SPEED_MMPS.
#define SAFE_STOP_RAMP_MMPS_PER_S 20000
// Button debounce time (ms) and the hold time that makes a press "long" (ms).
#define BUTTON_DEBOUNCE_MS 30
// A line torn by a full receive buffer whose end was dropped as well is given up (ERR,13) after
// this long without a byte, so it cannot swallow the host's next request. A host sends the bytes
// of a line back to back (86.8 us each at 115200 baud); the overflow that tears a line needs a
// host that streams, so no person typing in a terminal is ever cut off by it.
#define INPUT_LOST_IDLE_MS 100
#define BUTTON_LONG_MS 1500
// If the glue has not confirmed a scheduled shutter this long (ms) after its planned end,
// the trigger aborts with a fault instead of waiting for ever.
#define SHUTTER_CONFIRM_MARGIN_MS 100

#endif  // BM_CONFIG_H
