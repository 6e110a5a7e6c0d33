#include "screen.h"

#include <string.h>

#include "config.h"
#include "defaults.h"
#include "pgm.h"
#include "trigger.h"

namespace bm {
namespace screen {

namespace {

// Small fixed-point and integer formatters: avr-libc's printf has no %f, and its vfprintf would
// cost ~1.5 KB of flash for a handful of numbers.
uint8_t formatUint(char* out, uint32_t v, uint8_t width) {
  char tmp[11];
  uint8_t n = 0;
  do {
    tmp[n++] = (char)('0' + v % 10);
    v /= 10;
  } while (v);
  uint8_t len = 0;
  while (len + n < width) out[len++] = ' ';
  while (n) out[len++] = tmp[--n];
  out[len] = '\0';
  return len;
}

// Appends a flash string.
uint8_t appendP(char* out, uint8_t at, const char* flash) {
  char c;
  while ((c = pgmChar(flash++)) != '\0') out[at++] = c;
  out[at] = '\0';
  return at;
}

}  // namespace

uint8_t formatMilli(char* out, int32_t milli, uint8_t decimals, uint8_t width) {
  uint32_t v = milli < 0 ? (uint32_t)(-milli) : (uint32_t)milli;
  if (decimals < 1) decimals = 1;
  if (decimals > 3) decimals = 3;
  uint32_t div = 1;
  for (uint8_t i = decimals; i < 3; ++i) div *= 10;
  v = (v + div / 2) / div;  // round to the shown resolution
  uint32_t scale = 1;
  for (uint8_t i = 0; i < decimals; ++i) scale *= 10;
  char frac[4];
  uint32_t f = v % scale;
  for (int8_t i = (int8_t)decimals - 1; i >= 0; --i) {
    frac[i] = (char)('0' + f % 10);
    f /= 10;
  }
  frac[decimals] = '\0';
  uint8_t int_width = width > decimals + 1 ? (uint8_t)(width - decimals - 1) : 0;
  uint8_t len = formatUint(out, v / scale, int_width);
  out[len++] = '.';
  for (uint8_t i = 0; i < decimals; ++i) out[len++] = frac[i];
  out[len] = '\0';
  return len;
}

void renderStartup(Display& d, const RigStatus& s) {
  char row[24];
  uint8_t n = appendP(row, 0, BM_PSTR("blurmeter "));
  n = appendP(row, n, BM_PSTR(BM_FW_VERSION));
  d.print(0, row);

  n = appendP(row, 0, BM_PSTR("r "));
  n = (uint8_t)(n + formatMilli(row + n, MARKER_RADIUS_MM, 2, 0));
  n = appendP(row, n, BM_PSTR("m cam "));
  n = (uint8_t)(n + formatMilli(row + n, BM_CAMERA_DISTANCE_MM, 1, 0));
  appendP(row, n, BM_PSTR("m"));
  d.print(1, row);

  n = appendP(row, 0, BM_PSTR("tol "));
  n = (uint8_t)(n + formatMilli(row + n, DEFAULT_TOLERANCE_MMPS, 3, 0));
  appendP(row, n, BM_PSTR(" m/s"));
  d.print(2, row);

  n = appendP(row, 0, BM_PSTR("delay "));
  n = (uint8_t)(n + formatMilli(row + n, (int32_t)s.delay_us, 3, 8));
  appendP(row, n, BM_PSTR("ms"));
  d.print(3, row);
}

void renderRunning(Display& d, const RigStatus& s) {
  char row[24];
  uint8_t n = appendP(row, 0, BM_PSTR("set "));
  n = (uint8_t)(n + formatMilli(row + n, s.target_mmps, 3, 5));
  n = appendP(row, n, BM_PSTR("m/s "));
  appendP(row, n, s.target_ccw ? BM_PSTR("CCW") : BM_PSTR("CW"));
  d.print(0, row);

  n = appendP(row, 0, BM_PSTR("got "));
  n = (uint8_t)(n + formatMilli(row + n, s.measured_mmps, 3, 5));
  n = appendP(row, n, BM_PSTR("m/s "));
  appendP(row, n, s.stable ? BM_PSTR("ok") : BM_PSTR("--"));
  d.print(1, row);

  n = appendP(row, 0, BM_PSTR("pwm "));
  n = (uint8_t)(n + formatUint(row + n, s.duty, 3));
  n = appendP(row, n, BM_PSTR(" shot"));
  formatUint(row + n, s.shot_count % 10000, 4);
  d.print(2, row);

  if (s.fault_latched || (s.last_fault != FAULT_NONE && s.trigger == TRIG_IDLE && s.duty == 0)) {
    n = appendP(row, 0, BM_PSTR("FAULT "));
    appendP(row, n, faultName(s.last_fault));
  } else {
    n = appendP(row, 0, triggerStateName(s.trigger));
    if (s.shots_remaining > 0 && s.trigger != TRIG_IDLE) {
      n = appendP(row, n, BM_PSTR(" "));
      formatUint(row + n, s.shots_remaining, 0);
    }
  }
  d.print(3, row);
}

}  // namespace screen
}  // namespace bm
