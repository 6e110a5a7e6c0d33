// The LCD on the project's polled I2C master (i2c_master.h): the Makefile's `make firmware`.
// PlatformIO builds use lcd_wire.h (the Arduino core's Wire) instead.
#ifndef BM_LCD_I2C_H
#define BM_LCD_I2C_H

#ifndef BM_USE_WIRE

#include "lcd_pcf8574.h"

namespace bm {

class LcdI2c : public LcdPcf8574 {
 public:
  explicit LcdI2c(uint8_t address) : LcdPcf8574(address) {}

 protected:
  bool transfer(uint8_t address, const uint8_t* data, uint8_t n);
};

}  // namespace bm

#endif  // BM_USE_WIRE
#endif  // BM_LCD_I2C_H
