#include "screen.h"

#include <string.h>

#include "config.h"
#include "defaults.h"
#include "pgm.h"
#include "protocol.h"
#include "trigger.h"

namespace bm {
namespace screen {

namespace {

// Numbers go through the protocol's own fixed-point formatter (avr-libc's printf has no %f, and
// a second formatter would only cost flash): the LCD shows the same digits as the serial link.
// Appends `value` / 10^decimals right-aligned in `width` characters; returns the new length.
uint8_t appendFixed(char* out, uint8_t at, int32_t value, uint8_t decimals, uint8_t width) {
  LineWriter w;
  w.fieldFixed(value, decimals);  // ",<digits>"
  const char* digits = w.c_str() + 1;
  uint8_t n = (uint8_t)(w.length() - 1);
  for (uint8_t pad = n; pad < width; ++pad) out[at++] = ' ';
  memcpy(out + at, digits, n);
  at = (uint8_t)(at + n);
  out[at] = '\0';
  return at;
}

// Appends a flash string.
uint8_t appendP(char* out, uint8_t at, const char* flash) {
  char c;
  while ((c = pgmChar(flash++)) != '\0') out[at++] = c;
  out[at] = '\0';
  return at;
}

}  // namespace

void renderStartup(Display& d, const RigStatus& s) {
  char row[24];
  uint8_t n = appendP(row, 0, BM_PSTR("blurmeter "));
  n = appendP(row, n, BM_PSTR(BM_FW_VERSION));
  d.print(0, row);

  n = appendP(row, 0, BM_PSTR("r "));
  n = appendFixed(row, n, (MARKER_RADIUS_MM + 5) / 10, 2, 0);
  n = appendP(row, n, BM_PSTR("m cam "));
  n = appendFixed(row, n, (BM_CAMERA_DISTANCE_MM + 50) / 100, 1, 0);
  appendP(row, n, BM_PSTR("m"));
  d.print(1, row);

  n = appendP(row, 0, BM_PSTR("tol "));
  n = appendFixed(row, n, s.tol_mmps, 3, 0);  // the setting, not the compile-time default
  appendP(row, n, BM_PSTR(" m/s"));
  d.print(2, row);

  n = appendP(row, 0, BM_PSTR("delay "));
  n = appendFixed(row, n, (int32_t)s.delay_us, 3, 8);
  appendP(row, n, BM_PSTR("ms"));
  d.print(3, row);
}

void renderRunning(Display& d, const RigStatus& s) {
  char row[24];
  uint8_t n = appendP(row, 0, BM_PSTR("set "));
  n = appendFixed(row, n, s.target_mmps, 3, 5);
  n = appendP(row, n, BM_PSTR("m/s "));
  appendP(row, n, s.target_ccw ? BM_PSTR("CCW") : BM_PSTR("CW"));
  d.print(0, row);

  n = appendP(row, 0, BM_PSTR("got "));
  n = appendFixed(row, n, s.measured_mmps, 3, 5);
  n = appendP(row, n, BM_PSTR("m/s "));
  appendP(row, n, s.stable ? BM_PSTR("ok") : BM_PSTR("--"));
  d.print(1, row);

  n = appendP(row, 0, BM_PSTR("pwm "));
  n = appendFixed(row, n, s.duty, 0, 3);
  n = appendP(row, n, BM_PSTR(" shot"));
  appendFixed(row, n, (int32_t)(s.shot_count % 10000), 0, 4);
  d.print(2, row);

  if (s.fault_latched || (s.last_fault != FAULT_NONE && s.trigger == TRIG_IDLE && s.duty == 0)) {
    // "! " + the name: "FAULT " + STABLE_TIMEOUT did not fit the 16 columns.
    n = appendP(row, 0, BM_PSTR("! "));
    appendP(row, n, faultName(s.last_fault));
  } else {
    n = appendP(row, 0, triggerStateName(s.trigger));
    if (s.shots_remaining > 0 && s.trigger != TRIG_IDLE) {
      n = appendP(row, n, BM_PSTR(" "));
      appendFixed(row, n, s.shots_remaining, 0, 0);
    }
  }
  d.print(3, row);
}

}  // namespace screen
}  // namespace bm
