#ifdef BM_USE_WIRE

#include "lcd_wire.h"

#include <Wire.h>

namespace bm {

bool LcdWire::transfer(uint8_t address, const uint8_t* data, uint8_t n) {
  Wire.beginTransmission(address);
  Wire.write(data, n);
  const bool acked = Wire.endTransmission() == 0;  // 2/3 = NACK, 4 = bus error, 5 = timeout
  // A STOP that timed out inside the TWI interrupt (twi_stop) still lets endTransmission() return
  // 0; only the timeout flag tells. Counting it as a failure gives a wedged panel up.
  const bool timed_out = Wire.getWireTimeoutFlag();
  if (timed_out) Wire.clearWireTimeoutFlag();
  return acked && !timed_out;
}

}  // namespace bm

#endif  // BM_USE_WIRE
