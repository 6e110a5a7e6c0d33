// Our own non-blocking HD44780 driver for the common PCF8574 I2C backpack (4-bit mode), on the
// polled I2C master in i2c_master.h (used by the Makefile build; PlatformIO builds use
// lcd_liquidcrystal.h on Wire instead).
// Expander bits: P0 = RS, P1 = RW, P2 = EN, P3 = backlight, P4..P7 = D4..D7.
#ifndef BM_LCD_I2C_H
#define BM_LCD_I2C_H

#include <stdint.h>

#include "display.h"

namespace bm {

class LcdI2c : public Display {
 public:
  explicit LcdI2c(uint8_t address) : address_(address) {}

 protected:
  bool probe();
  bool initStep(uint8_t step, uint32_t* wait_us, bool* done);
  bool setAddress(uint8_t ddram);
  bool writeChar(char c);

 private:
  bool sendNibble(uint8_t nibble_high, uint8_t rs);
  bool sendByte(uint8_t value, uint8_t rs);

  uint8_t address_;
};

}  // namespace bm

#endif  // BM_LCD_I2C_H
