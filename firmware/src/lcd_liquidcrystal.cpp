#ifdef BM_USE_LIQUIDCRYSTAL_I2C

#include "lcd_liquidcrystal.h"

#include <Wire.h>
#include <avr/pgmspace.h>

namespace bm {

namespace {
struct InitStep {
  uint8_t command;  // 0 = none (backlight on, control lines low)
  uint16_t wait_us;
};
const InitStep kInit[] PROGMEM = {
    {0, 50000},     // the controller needs > 40 ms after VCC rises before it listens
    {0x33, 4500},   // 8-bit function set, twice ...
    {0x32, 200},    // ... a third time, then 4-bit transfers
    {0x28, 100},    // function set: 4-bit, "2 lines" (a 4-row panel is 2 folded lines), 5x8
    {0x08, 100},    // display off
    {0x01, 2000},   // clear display (1.52 ms), without clear()'s blocking 2 ms
    {0x06, 100},    // entry mode: increment, no shift
    {0x0C, 100},    // display on, cursor and blink off
};
const uint8_t kInitSteps = sizeof(kInit) / sizeof(kInit[0]);
}  // namespace

bool LcdLiquidCrystal::probe() {
  Wire.beginTransmission(address_);
  return Wire.endTransmission() == 0;
}

bool LcdLiquidCrystal::initStep(uint8_t step, uint32_t* wait_us, bool* done) {
  if (step >= kInitSteps) step = kInitSteps - 1;
  const uint8_t cmd = pgm_read_byte(&kInit[step].command);
  *wait_us = pgm_read_word(&kInit[step].wait_us);
  *done = step == kInitSteps - 1;
  if (cmd == 0) {
    lcd_.backlight();
  } else {
    lcd_.command(cmd);
  }
  return probe();
}

bool LcdLiquidCrystal::setAddress(uint8_t ddram) {
  lcd_.command((uint8_t)(0x80 | (ddram & 0x7F)));
  return probe();
}

bool LcdLiquidCrystal::writeChar(char c) {
  lcd_.write((uint8_t)c);
  return probe();
}

}  // namespace bm

#endif  // BM_USE_LIQUIDCRYSTAL_I2C
