#ifndef BM_USE_WIRE

#include "lcd_i2c.h"

#include "i2c_master.h"

namespace bm {

bool LcdI2c::transfer(uint8_t address, const uint8_t* data, uint8_t n) {
  return i2c::write(address, data, n);
}

}  // namespace bm

#endif  // BM_USE_WIRE
