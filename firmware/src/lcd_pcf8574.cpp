#include "lcd_pcf8574.h"

#include <avr/pgmspace.h>
#include <string.h>

#include "i2c_master.h"

namespace bm {

namespace {
const uint8_t kRs = 0x01;
const uint8_t kEn = 0x04;
const uint8_t kBacklight = 0x08;
}  // namespace

bool LcdPcf8574::transfer(const uint8_t* data, uint8_t n) { return i2c::write(address_, data, n); }

bool LcdPcf8574::probe() {
  uint8_t v = kBacklight;  // all control lines low, backlight on
  return transfer(&v, 1);
}

bool LcdPcf8574::sendNibble(uint8_t nibble_high, uint8_t rs) {
  uint8_t v = (uint8_t)((nibble_high & 0xF0) | kBacklight | rs);
  uint8_t b[2] = {(uint8_t)(v | kEn), v};
  return transfer(b, 2);
}

bool LcdPcf8574::sendByte(uint8_t value, uint8_t rs) {
  uint8_t hi = (uint8_t)((value & 0xF0) | kBacklight | rs);
  uint8_t lo = (uint8_t)(((value << 4) & 0xF0) | kBacklight | rs);
  uint8_t b[4] = {(uint8_t)(hi | kEn), hi, (uint8_t)(lo | kEn), lo};
  return transfer(b, 4);
}

// HD44780 "initialisation by instruction" for 4-bit mode (datasheet figure 24), one step per
// call. Table in flash: what to send and how long the controller needs afterwards.
namespace {
enum InitKind : uint8_t { PROBE, NIBBLE, COMMAND };
struct InitStep {
  uint8_t kind;
  uint8_t value;
  uint16_t wait_us;
};
const InitStep kInit[] PROGMEM = {
    {PROBE, 0, 50000},     // the controller needs > 40 ms after VCC rises before it listens
    {NIBBLE, 0x30, 4500},  // 8-bit mode, three times ...
    {NIBBLE, 0x30, 4500},
    {NIBBLE, 0x30, 200},
    {NIBBLE, 0x20, 200},   // ... then switch to 4-bit transfers
    {COMMAND, 0x28, 100},  // function set: 4-bit, "2 lines" (a 4-row panel is 2 folded lines), 5x8
    {COMMAND, 0x08, 100},  // display off
    {COMMAND, 0x01, 2000}, // clear display (1.52 ms)
    {COMMAND, 0x06, 100},  // entry mode: increment, no shift
    {COMMAND, 0x0C, 100},  // display on, cursor and blink off
};
const uint8_t kInitSteps = sizeof(kInit) / sizeof(kInit[0]);
}  // namespace

bool LcdPcf8574::initStep(uint8_t step, uint32_t* wait_us, bool* done) {
  if (step >= kInitSteps) step = kInitSteps - 1;
  InitStep st;
  memcpy_P(&st, &kInit[step], sizeof(st));
  *wait_us = st.wait_us;
  *done = step == kInitSteps - 1;
  if (st.kind == PROBE) return probe();
  if (st.kind == NIBBLE) return sendNibble(st.value, 0);
  return sendByte(st.value, 0);
}

bool LcdPcf8574::setAddress(uint8_t ddram) { return sendByte((uint8_t)(0x80 | (ddram & 0x7F)), 0); }

bool LcdPcf8574::writeChar(char c) { return sendByte((uint8_t)c, kRs); }

}  // namespace bm
