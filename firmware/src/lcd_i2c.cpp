#include "lcd_i2c.h"

#include "i2c_master.h"

namespace bm {

namespace {
const uint8_t kRs = 0x01;
const uint8_t kEn = 0x04;
const uint8_t kBacklight = 0x08;
}  // namespace

bool LcdI2c::probe() {
  uint8_t v = kBacklight;  // all control lines low, backlight on
  return i2c::write(address_, &v, 1);
}

// The data lines are latched on the falling edge of EN; one I2C byte (~90 us at 100 kHz) is a
// far longer EN pulse than the 450 ns the controller needs.
bool LcdI2c::sendNibble(uint8_t nibble_high, uint8_t rs) {
  uint8_t v = (uint8_t)((nibble_high & 0xF0) | kBacklight | rs);
  uint8_t b[2] = {(uint8_t)(v | kEn), v};
  return i2c::write(address_, b, 2);
}

bool LcdI2c::sendByte(uint8_t value, uint8_t rs) {
  uint8_t hi = (uint8_t)((value & 0xF0) | kBacklight | rs);
  uint8_t lo = (uint8_t)(((value << 4) & 0xF0) | kBacklight | rs);
  uint8_t b[4] = {(uint8_t)(hi | kEn), hi, (uint8_t)(lo | kEn), lo};
  return i2c::write(address_, b, 4);
}

// HD44780 "initialisation by instruction" for 4-bit mode (datasheet figure 24), one step per call.
bool LcdI2c::initStep(uint8_t step, uint32_t* wait_us, bool* done) {
  *done = false;
  switch (step) {
    case 0:  // the controller needs > 40 ms after VCC rises before it listens
      *wait_us = 50000;
      return probe();
    case 1:
      *wait_us = 4500;
      return sendNibble(0x30, 0);
    case 2:
      *wait_us = 4500;
      return sendNibble(0x30, 0);
    case 3:
      *wait_us = 200;
      return sendNibble(0x30, 0);
    case 4:  // switch to 4-bit transfers
      *wait_us = 200;
      return sendNibble(0x20, 0);
    case 5:  // function set: 4-bit, "2 lines" (4-row panels are two folded lines), 5x8 font
      *wait_us = 100;
      return sendByte(0x28, 0);
    case 6:  // display off
      *wait_us = 100;
      return sendByte(0x08, 0);
    case 7:  // clear display (1.52 ms)
      *wait_us = 2000;
      return sendByte(0x01, 0);
    case 8:  // entry mode: increment, no shift
      *wait_us = 100;
      return sendByte(0x06, 0);
    default:  // display on, cursor and blink off
      *wait_us = 100;
      *done = true;
      return sendByte(0x0C, 0);
  }
}

bool LcdI2c::setAddress(uint8_t ddram) { return sendByte((uint8_t)(0x80 | (ddram & 0x7F)), 0); }

bool LcdI2c::writeChar(char c) { return sendByte((uint8_t)c, kRs); }

}  // namespace bm
