// Run-time settings: one table of named keys (GET/SET on the wire) with fixed-point scale,
// limits and defaults (defaults.h). Values are int32 in the key's unit x 10^decimals.
#ifndef BM_SETTINGS_H
#define BM_SETTINGS_H

#include <stdint.h>

#include "protocol.h"

namespace bm {

// Order is the order of the table in settings.cpp and of docs/protocol.md.
enum SettingKey {
  KEY_SPEED = 0,      // speed       m/s      target speed
  KEY_DELAY,          // delay_ms    ms       beam break -> shutter (3 decimals = 1 us)
  KEY_FOCUS,          // focus_ms    ms       focus lead time
  KEY_PULSE,          // pulse_ms    ms       shutter pulse width (3 decimals = 1 us)
  KEY_RELEASE,        // release_ms  ms       focus held after the pulse
  KEY_SHOTS,          // shots       count    shots per ARM without a count
  KEY_STABLE_TO,      // stable_to_ms ms      0 = wait for ever
  KEY_EDGE_TO,        // edge_to_ms  ms       0 = wait for ever
  KEY_TOL,            // tol         m/s      stability tolerance
  KEY_HOLD_N,         // hold_n      count    consecutive in-tolerance readings
  KEY_HOLD_MS,        // hold_ms     ms       minimum in-tolerance time
  KEY_TEL,            // tel_ms      ms       telemetry period, 0 = off
  KEY_WDOG,           // wdog_ms     ms       host-silence watchdog, 0 = off
  KEY_KP,             // kp          duty/(m/s)
  KEY_KI,             // ki          duty/(m/s*s)
  KEY_FF_GAIN,        // ff_gain     duty/(m/s)
  KEY_FF_OFFSET,      // ff_offset   duty
  KEY_RAMP,           // ramp        m/s per s, 0 = step
  KEY_MAX_SPEED,      // max_speed   m/s
  KEY_MAX_DUTY,       // max_duty    duty
  KEY_TACH_N,         // tach_n      slots averaged
  KEY_TACH_TO,        // tach_to_ms  ms       no edge -> speed 0
  KEY_GLITCH,         // glitch_pct  %        of the last period
  KEY_STALL_DUTY,     // stall_duty  duty
  KEY_STALL_MS,       // stall_ms    ms       0 = off
  KEY_OVERSPEED,      // overspeed   m/s
  KEY_LASER,          // laser       0/1
  KEY_BEAM_EVT,       // beam_evt    0/1      EVT line per beam break
  KEY_VREF,           // vref        V        legacy CSV field, stored only
  KEY_PULSE_RATE,     // pulse_rate  pulses/s legacy CSV field (speed alternative)
  KEY_MOTOR_GAIN,     // motor_gain  mm/s per duty count (stored in um/s per count)  TUNE's model
  KEY_MOTOR_DEADBAND, // motor_deadband duty counts (stored in thousandths)
  KEY_MOTOR_TAU,      // motor_tau_ms ms
  KEY_COUNT
};

struct SettingInfo {
  char name[15];
  uint8_t decimals;
  int32_t min;     // smallest value ...
  uint8_t nz_min;  // ... except that 0 is allowed while other values must be >= nz_min
  int32_t max;
  int32_t def;
};

class Settings {
 public:
  Settings() { loadDefaults(); }
  void loadDefaults();
  int32_t get(SettingKey k) const { return values_[k]; }
  // Range-checked store: ERR_NONE or ERR_OUT_OF_RANGE (value unchanged).
  ErrorCode set(SettingKey k, int32_t value);
  // Parses text in the key's unit (ERR_BAD_NUMBER, e.g. a fraction for an integer key) and sets.
  ErrorCode parseAndSet(SettingKey k, const char* text);
  // Parses and range-checks without storing.
  static ErrorCode parse(SettingKey k, const char* text, int32_t* value);
  static ErrorCode check(SettingKey k, int32_t value);
  // Case-insensitive name lookup; KEY_COUNT if unknown.
  static SettingKey lookup(const char* name);
  static void info(SettingKey k, SettingInfo* out);
  static uint8_t decimals(SettingKey k);

 private:
  int32_t values_[KEY_COUNT];
};

}  // namespace bm

#endif  // BM_SETTINGS_H
