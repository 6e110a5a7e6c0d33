// HD44780 in 4-bit mode behind the common PCF8574 I2C backpack, on the project's polled I2C master
// (i2c_master.h; every build, the Makefile's and PlatformIO's, uses it: the Arduino core's Wire
// cost ~1.5 KB of flash and waited out its timeouts with interrupts off).
// Expander bits: P0 = RS, P1 = RW, P2 = EN, P3 = backlight, P4..P7 = D4..D7.
//
// Every operation Display asks for (an initialisation step, a DDRAM address, a character) is ONE
// bus transaction of at most 4 data bytes, so a pass of the main loop costs at most one transfer:
// ~0.5 ms at 100 kHz, or one bounded timeout on a dead or stuck bus. (LiquidCrystal_I2C sends the
// same character as six transactions, three per nibble, each waiting out its own timeout on a stuck
// bus: 6-7 x 25 ms per loop pass with Wire's usual 25 ms.) The data lines are latched on EN's
// falling edge; one I2C byte (~90 us) is a far longer EN pulse than the 450 ns the controller needs.
#ifndef BM_LCD_PCF8574_H
#define BM_LCD_PCF8574_H

#include <stdint.h>


namespace bm {

// The panel's primitives for Display (display.h), which decides what to send when. Each returns
// false if the bus transfer failed.
class LcdPcf8574 {
 public:
  explicit LcdPcf8574(uint8_t address) : address_(address) {}

  // One address-only write: is a panel there?
  bool probe();
  // Runs initialisation step `step` (0, 1, ...). Sets *wait_us to the time the panel needs before
  // the next operation and returns the step's bus result; *done = true after the last step.
  bool initStep(uint8_t step, uint32_t* wait_us, bool* done);
  bool setAddress(uint8_t ddram);
  bool writeChar(char c);

 private:
  // START, address+W, `n` data bytes, STOP, each wait bounded (i2c::write). False on NACK, bus
  // error or timeout (Display counts failures and gives the panel up after kMaxFailures).
  bool transfer(const uint8_t* data, uint8_t n);
  bool sendNibble(uint8_t nibble_high, uint8_t rs);
  bool sendByte(uint8_t value, uint8_t rs);

  uint8_t address_;
};

}  // namespace bm

#endif  // BM_LCD_PCF8574_H
