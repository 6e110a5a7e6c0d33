// Display on top of the LiquidCrystal_I2C library (PlatformIO builds with
// -DBM_USE_LIQUIDCRYSTAL_I2C; lib_deps = marcoschwartz/LiquidCrystal_I2C). The library's
// setCursor() uses 20x4 row offsets, so this adapter never calls it: it sets DDRAM addresses
// itself with command(0x80 | addr), using Display's 16x4 table.
// Its init() blocks for ~100 ms (delay()-based); that happens once, at boot, before any shot.
#ifndef BM_LCD_LIQUIDCRYSTAL_H
#define BM_LCD_LIQUIDCRYSTAL_H

#ifdef BM_USE_LIQUIDCRYSTAL_I2C

#include <LiquidCrystal_I2C.h>
#include <stdint.h>

#include "display.h"

namespace bm {

class LcdLiquidCrystal : public Display {
 public:
  explicit LcdLiquidCrystal(uint8_t address)
      : address_(address), lcd_(address, LCD_COLS, LCD_ROWS) {}

 protected:
  bool probe();
  bool initStep(uint8_t step, uint32_t* wait_us, bool* done);
  bool setAddress(uint8_t ddram);
  bool writeChar(char c);

 private:
  uint8_t address_;
  LiquidCrystal_I2C lcd_;
};

}  // namespace bm

#endif  // BM_USE_LIQUIDCRYSTAL_I2C
#endif  // BM_LCD_LIQUIDCRYSTAL_H
