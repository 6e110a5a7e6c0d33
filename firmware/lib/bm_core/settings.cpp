#include "settings.h"

#include <string.h>

#include "defaults.h"
#include "pgm.h"
#include "motor_model.h"
#include "speed_controller.h"
#include "tachometer.h"

namespace bm {

namespace {

// name, decimals, min, nz_min, max, default. Values are in the unit x 10^decimals: "speed" is
// stored in mm/s, "delay_ms" in us, "tol" in mm/s, gains in thousandths.
// The key names, in SettingKey order, packed (BM_NEXT): fixed 13-byte names cost 140 bytes more.
const char kNames[] BM_PROGMEM = {
    "speed" BM_NEXT "delay_ms" BM_NEXT "focus_ms" BM_NEXT "pulse_ms" BM_NEXT "release_ms" BM_NEXT "shots" BM_NEXT
    "stable_to_ms" BM_NEXT "edge_to_ms" BM_NEXT "tol" BM_NEXT "hold_n" BM_NEXT "hold_ms" BM_NEXT "tel_ms" BM_NEXT
    "wdog_ms" BM_NEXT "kp" BM_NEXT "ki" BM_NEXT "ff_gain" BM_NEXT "ff_offset" BM_NEXT "ramp" BM_NEXT
    "max_speed" BM_NEXT "max_duty" BM_NEXT "tach_n" BM_NEXT "tach_to_ms" BM_NEXT "glitch_pct" BM_NEXT "stall_duty" BM_NEXT
    "stall_ms" BM_NEXT "overspeed" BM_NEXT "laser" BM_NEXT "beam_evt" BM_NEXT "vref" BM_NEXT "pulse_rate" BM_NEXT
    "motor_gain" BM_NEXT "motor_deadband" BM_NEXT "motor_tau_ms"};

// Without the name (kNames): decimals, min, nz_min, max, default.
struct Limits {
  uint8_t decimals;
  int16_t min;  // every minimum fits (33 keys: 66 bytes of flash)
  uint8_t nz_min;
  int32_t max;
  int32_t def;
};

const Limits kTable[KEY_COUNT] BM_PROGMEM = {
    {3, 0, 0, MAX_SPEED_MMPS, 0},  // speed
    {3, 0, 0, 60000000L, (int32_t)DEFAULT_DELAY_US},  // delay_ms
    {0, 0, 0, 10000, DEFAULT_FOCUS_LEAD_MS},  // focus_ms
    {3, 1, 1, 10000000L, DEFAULT_PULSE_MS * 1000L},  // pulse_ms
    {0, 0, 0, 10000, DEFAULT_RELEASE_MS},  // release_ms
    {0, 1, 1, 1000, DEFAULT_SHOTS},  // shots
    {0, 0, 0, 3600000L, DEFAULT_STABLE_TIMEOUT_MS},  // stable_to_ms
    {0, 0, 0, 3600000L, DEFAULT_EDGE_TIMEOUT_MS},  // edge_to_ms
    {3, 1, 1, 1000, DEFAULT_TOLERANCE_MMPS},  // tol
    {0, 1, 1, 1000, DEFAULT_HOLD_COUNT},  // hold_n
    {0, 0, 0, 600000L, DEFAULT_HOLD_MS},  // hold_ms
    {0, 0, 20, 60000L, DEFAULT_TELEMETRY_MS},  // tel_ms
    {0, 0, 100, 600000L, DEFAULT_WATCHDOG_MS},  // wdog_ms
    {3, 0, 0, kMaxGainMilli, DEFAULT_KP_MILLI},  // kp
    {3, 0, 0, kMaxGainMilli, DEFAULT_KI_MILLI},  // ki
    {3, 0, 0, kMaxGainMilli, DEFAULT_FF_GAIN_MILLI},  // ff_gain
    {3, 0, 0, (int32_t)PWM_MAX * 1000L, DEFAULT_FF_OFFSET_MILLI},  // ff_offset
    {3, 0, 0, 100000L, DEFAULT_RAMP_MMPS_PER_S},  // ramp
    {3, 0, 0, MAX_SPEED_MMPS, DEFAULT_MAX_SPEED_MMPS},  // max_speed
    {0, 0, 0, PWM_MAX, DEFAULT_MAX_DUTY},  // max_duty
    {0, 1, 1, TACH_MAX_WINDOW, DEFAULT_TACH_WINDOW},  // tach_n
    {0, 100, 100, 60000L, DEFAULT_TACH_TIMEOUT_MS},  // tach_to_ms
    {0, 0, 0, 90, DEFAULT_GLITCH_PERCENT},  // glitch_pct
    {0, 1, 1, PWM_MAX, DEFAULT_STALL_DUTY},  // stall_duty
    {0, 0, 100, 600000L, DEFAULT_STALL_MS},  // stall_ms
    {3, 0, 0, 2L * MAX_SPEED_MMPS, DEFAULT_OVERSPEED_MMPS},  // overspeed
    {0, 0, 0, 1, DEFAULT_LASER_ON},  // laser
    {0, 0, 0, 1, DEFAULT_BEAM_EVENTS},  // beam_evt
    {3, 0, 0, 50000L, DEFAULT_VREF_MV},  // vref
    {3, 0, 0, 1000000L, DEFAULT_PULSE_RATE_MILLI},  // pulse_rate
    {3, kMotorGainMinUmpsPerCount, 0, kMotorGainMaxUmpsPerCount, DEFAULT_MOTOR_GAIN_UMPS},  // motor_gain
    {3, 0, 0, kMotorDeadbandMaxMcounts, DEFAULT_MOTOR_DEADBAND},  // motor_deadband
    {0, 0, kMotorTauMinMs, kMotorTauMaxMs, DEFAULT_MOTOR_TAU_MS},  // motor_tau_ms
};

}  // namespace

void Settings::info(SettingKey k, SettingInfo* out) {
  const char* name = pgmNth(kNames, (uint8_t)k);
  uint8_t i = 0;
  for (char c; i < sizeof(out->name) - 1 && (c = pgmChar(name + i)) != '\0'; ++i) out->name[i] = c;
  out->name[i] = '\0';
  Limits l;
  pgmCopy(&l, &kTable[k], sizeof(l));
  out->decimals = l.decimals;
  out->min = l.min;
  out->nz_min = l.nz_min;
  out->max = l.max;
  out->def = l.def;
}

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
    SettingInfo i;
    info((SettingKey)k, &i);
    if (equalsIgnoreCase(name, i.name)) return (SettingKey)k;
  }
  return KEY_COUNT;
}

}  // namespace bm
