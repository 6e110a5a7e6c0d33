#include "settings.h"

#include <string.h>

#include "defaults.h"
#include "pgm.h"
#include "speed_controller.h"
#include "tachometer.h"

namespace bm {

namespace {

// name, decimals, min, nz_min, max, default. Values are in the unit x 10^decimals: "speed" is
// stored in mm/s, "delay_ms" in us, "tol" in mm/s, gains in thousandths.
const SettingInfo kTable[KEY_COUNT] BM_PROGMEM = {
    {"speed", 3, 0, 0, MAX_SPEED_MMPS, 0},
    {"delay_ms", 3, 0, 0, 60000000L, (int32_t)DEFAULT_DELAY_US},
    {"focus_ms", 0, 0, 0, 10000, DEFAULT_FOCUS_LEAD_MS},
    {"pulse_ms", 3, 1, 1, 10000000L, DEFAULT_PULSE_MS * 1000L},
    {"release_ms", 0, 0, 0, 10000, DEFAULT_RELEASE_MS},
    {"shots", 0, 1, 1, 1000, DEFAULT_SHOTS},
    {"stable_to_ms", 0, 0, 0, 3600000L, DEFAULT_STABLE_TIMEOUT_MS},
    {"edge_to_ms", 0, 0, 0, 3600000L, DEFAULT_EDGE_TIMEOUT_MS},
    {"tol", 3, 1, 1, 1000, DEFAULT_TOLERANCE_MMPS},
    {"hold_n", 0, 1, 1, 1000, DEFAULT_HOLD_COUNT},
    {"hold_ms", 0, 0, 0, 600000L, DEFAULT_HOLD_MS},
    {"tel_ms", 0, 0, 20, 60000L, DEFAULT_TELEMETRY_MS},
    {"wdog_ms", 0, 0, 100, 600000L, DEFAULT_WATCHDOG_MS},
    {"kp", 3, 0, 0, kMaxGainMilli, DEFAULT_KP_MILLI},
    {"ki", 3, 0, 0, kMaxGainMilli, DEFAULT_KI_MILLI},
    {"ff_gain", 3, 0, 0, kMaxGainMilli, DEFAULT_FF_GAIN_MILLI},
    {"ff_offset", 3, 0, 0, (int32_t)PWM_MAX * 1000L, DEFAULT_FF_OFFSET_MILLI},
    {"ramp", 3, 0, 0, 100000L, DEFAULT_RAMP_MMPS_PER_S},
    {"max_speed", 3, 0, 0, MAX_SPEED_MMPS, DEFAULT_MAX_SPEED_MMPS},
    {"max_duty", 0, 0, 0, PWM_MAX, DEFAULT_MAX_DUTY},
    {"tach_n", 0, 1, 1, TACH_MAX_WINDOW, DEFAULT_TACH_WINDOW},
    {"tach_to_ms", 0, 100, 100, 60000L, DEFAULT_TACH_TIMEOUT_MS},
    {"glitch_pct", 0, 0, 0, 90, DEFAULT_GLITCH_PERCENT},
    {"stall_duty", 0, 1, 1, PWM_MAX, DEFAULT_STALL_DUTY},
    {"stall_ms", 0, 0, 100, 600000L, DEFAULT_STALL_MS},
    {"overspeed", 3, 0, 0, 2L * MAX_SPEED_MMPS, DEFAULT_OVERSPEED_MMPS},
    {"laser", 0, 0, 0, 1, DEFAULT_LASER_ON},
    {"beam_evt", 0, 0, 0, 1, DEFAULT_BEAM_EVENTS},
    {"vref", 3, 0, 0, 50000L, DEFAULT_VREF_MV},
    {"pulse_rate", 3, 0, 0, 1000000L, DEFAULT_PULSE_RATE_MILLI},
};

}  // namespace

void Settings::info(SettingKey k, SettingInfo* out) { pgmCopy(out, &kTable[k], sizeof(*out)); }

uint8_t Settings::decimals(SettingKey k) { return pgmByte(&kTable[k].decimals); }

void Settings::loadDefaults() {
  for (uint8_t k = 0; k < KEY_COUNT; ++k) values_[k] = pgmInt32(&kTable[k].def);
}

ErrorCode Settings::check(SettingKey k, int32_t value) {
  SettingInfo i;
  info(k, &i);
  if (value < i.min || value > i.max) return ERR_OUT_OF_RANGE;
  if (value != 0 && value < i.nz_min) return ERR_OUT_OF_RANGE;
  return ERR_NONE;
}

ErrorCode Settings::set(SettingKey k, int32_t value) {
  ErrorCode e = check(k, value);
  if (e == ERR_NONE) values_[k] = value;
  return e;
}

ErrorCode Settings::parse(SettingKey k, const char* text, int32_t* value) {
  uint8_t d = decimals(k);
  if (d == 0) {
    // An integer key takes "3" or "3.0", never a fraction, however small: rounding "1.9995" to 2
    // would hide a host bug.
    const char* dot = strchr(text, '.');
    if (dot) {
      for (const char* p = dot + 1; *p; ++p) {
        if (*p >= '1' && *p <= '9') return ERR_BAD_NUMBER;
      }
    }
  }
  ErrorCode e = parseFixed(text, d, value);
  if (e != ERR_NONE) return e;
  return check(k, *value);
}

ErrorCode Settings::parseAndSet(SettingKey k, const char* text) {
  int32_t v = 0;
  ErrorCode e = parse(k, text, &v);
  if (e == ERR_NONE) values_[k] = v;
  return e;
}

SettingKey Settings::lookup(const char* name) {
  for (uint8_t k = 0; k < KEY_COUNT; ++k) {
    char n[sizeof(kTable[0].name)];
    pgmCopy(n, kTable[k].name, sizeof(n));
    if (equalsIgnoreCase(name, n)) return (SettingKey)k;
  }
  return KEY_COUNT;
}

}  // namespace bm
