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
  return (uint8_t)(at + n);
}

// A screen's layout is a flash string (one interpreter instead of a call per piece: flash): its
// characters, '\n' between rows, and for each byte >= 0x80 the next value: kText the next flash
// string of `texts`, else the next number of `nums`.
// NUM_d_w: d decimals, right-aligned in w columns (0: as wide as it is), as 0x80 | (d << 4) | w.
#define NUM_0_0 "\x80"
#define NUM_0_3 "\x83"
#define NUM_0_4 "\x84"
#define NUM_1_0 "\x90"
#define NUM_2_0 "\xA0"
#define NUM_3_0 "\xB0"
#define NUM_3_5 "\xB5"
#define NUM_3_8 "\xB8"
const uint8_t kText = 0xFF;
#define TEXT "\xFF"

void render(Display& d, uint8_t row, const char* layout, const int32_t* nums, const char* const* texts) {
  char line[24];
  uint8_t n = 0;
  for (;;) {
    const uint8_t c = (uint8_t)pgmChar(layout++);
    if (c == '\n' || c == '\0') {
      line[n] = '\0';
      d.print(row++, line);
      if (c == '\0') return;
      n = 0;
    } else if (c == kText) {
      const char* t = *texts++;
      char tc;
      while ((tc = pgmChar(t++)) != '\0') line[n++] = tc;
    } else if (c >= 0x80) {
      n = appendFixed(line, n, *nums++, (uint8_t)((c >> 4) & 7), (uint8_t)(c & 15));
    } else {
      line[n++] = (char)c;
    }
  }
}

}  // namespace

void renderStartup(Display& d, const RigStatus& s) {
  const int32_t nums[] = {(MARKER_RADIUS_MM + 5) / 10, (BM_CAMERA_DISTANCE_MM + 50) / 100,
                          s.tol_mmps,  // the setting, not the compile-time default
                          (int32_t)s.delay_us};
  render(d, 0,
         BM_PSTR("blurmeter " BM_FW_VERSION "\n"
                 "r " NUM_2_0 "m cam " NUM_1_0 "m\n"
                 "tol " NUM_3_0 " m/s\n"
                 "delay " NUM_3_8 "ms"),
         nums, 0);
}

void renderRunning(Display& d, const RigStatus& s) {
  const int32_t nums[] = {s.target_mmps, s.measured_mmps, s.duty, (int32_t)(s.shot_count % 10000),
                          s.shots_remaining};
  const char* texts[] = {s.target_ccw ? BM_PSTR("CCW") : BM_PSTR("CW"), s.stable ? BM_PSTR("ok") : BM_PSTR("--"),
                         0};
  render(d, 0,
         BM_PSTR("set " NUM_3_5 "m/s " TEXT "\n"
                 "got " NUM_3_5 "m/s " TEXT "\n"
                 "pwm " NUM_0_3 " shot" NUM_0_4),
         nums, texts);
  const char* row3;
  if (s.fault_latched || (s.last_fault != FAULT_NONE && s.trigger == TRIG_IDLE && s.duty == 0)) {
    // "! " + the name: "FAULT " + STABLE_TIMEOUT did not fit the 16 columns.
    texts[2] = faultName(s.last_fault);
    row3 = BM_PSTR("! " TEXT);
  } else {
    texts[2] = triggerStateName(s.trigger);
    row3 = s.shots_remaining > 0 && s.trigger != TRIG_IDLE ? BM_PSTR(TEXT " " NUM_0_0) : BM_PSTR(TEXT);
  }
  render(d, 3, row3, nums + 4, texts + 2);
}

}  // namespace screen
}  // namespace bm
