#ifdef BM_USE_LIQUIDCRYSTAL_I2C

#include "lcd_liquidcrystal.h"

#include <Wire.h>

namespace bm {

bool LcdLiquidCrystal::probe() {
  Wire.beginTransmission(address_);
  return Wire.endTransmission() == 0;
}

bool LcdLiquidCrystal::initStep(uint8_t step, uint32_t* wait_us, bool* done) {
  (void)step;
  lcd_.init();
  lcd_.backlight();
  lcd_.clear();
  *wait_us = 2000;
  *done = true;
  return probe();
}

bool LcdLiquidCrystal::setAddress(uint8_t ddram) {
  lcd_.command((uint8_t)(0x80 | (ddram & 0x7F)));
  return true;
}

// The library swallows bus errors; Wire's timeout (set in main.cpp) keeps a dead bus from hanging.
bool LcdLiquidCrystal::writeChar(char c) {
  lcd_.write((uint8_t)c);
  return true;
}

}  // namespace bm

#endif  // BM_USE_LIQUIDCRYSTAL_I2C
