// Display on top of the LiquidCrystal_I2C library (PlatformIO builds with
// -DBM_USE_LIQUIDCRYSTAL_I2C; lib_deps = marcoschwartz/LiquidCrystal_I2C; `make firmware-pio`
// builds the same against a test double of the library in tests/firmware/).
//
// Two of the library's habits are worked around here:
// * Its init()/begin() blocks for ~1.06 s (delay(50), then delay(1000) after resetting the
//   expander), twice the 500 ms hardware watchdog: called from the loop it reset the board for
//   ever. This adapter never calls them. It runs the HD44780 "initialisation by instruction" in
//   steps through command() (0x33 then 0x32 is the datasheet's three 8-bit function sets and the
//   switch to 4 bits, two nibbles per call), with the waits done by Display, not by delay().
// * It ignores Wire's results, so a panel that stops answering would never be noticed: after
//   every operation the adapter probes the address (an empty write, ~0.1 ms) and reports that.
// setCursor() uses 20x4 row offsets; the adapter sets DDRAM addresses itself with
// command(0x80 | addr), using Display's 16x4 table. Each character or address costs the library
// ~0.7 ms (two I2C writes and a 50 us wait per nibble), one per loop pass, none during a shot.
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
