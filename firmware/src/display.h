// Text display behind a tiny interface, updated without ever blocking the main loop.
//
// Callers write whole rows into a framebuffer (print()); service() then moves at most ONE bus
// operation per call to the panel (lcd_pcf8574.h, the one driver, called directly: no virtual
// calls): an initialisation step, a DDRAM address set or one character.
// One operation is ~0.5 ms of I2C at 100 kHz, so the loop stays responsive, and the caller can
// simply not call service() while a shot is pending so no bus traffic overlaps a shutter edge.
//
// The DDRAM row offsets for a 16x4 HD44780 panel are 0x00, 0x40, 0x10, 0x50. (The usual
// LiquidCrystal_I2C library uses the 20x4 offsets 0x00, 0x40, 0x14, 0x54 for every 4-row panel,
// which scrambles rows 3 and 4 of a 16x4 panel; every driver here addresses DDRAM itself.)
#ifndef BM_DISPLAY_H
#define BM_DISPLAY_H

#include <stdint.h>

#include "lcd_pcf8574.h"
#include "pins.h"

namespace bm {

class Display {
 public:
  static const uint8_t kCols = LCD_COLS;
  static const uint8_t kRows = LCD_ROWS;
  // Consecutive failed bus transfers after which the panel is treated as gone.
  static const uint8_t kMaxFailures = 3;

  explicit Display(uint8_t i2c_address);

  // Looks for the panel (an I2C probe); false = absent. An absent or dropped panel is probed
  // again every 2 s by service() and, when it answers, initialised and redrawn.
  bool begin(uint32_t now_us);
  bool present() const { return present_; }
  bool ready() const { return present_ && init_step_ < 0; }

  // Copies text into row `row`, padded with spaces / truncated to kCols. Out-of-range rows ignored.
  void print(uint8_t row, const char* text);

  // Performs at most one bus operation. Returns true if it touched the bus.
  bool service(uint32_t now_us);

  // True when the panel shows exactly the framebuffer.
  bool idle() const;

  static uint8_t ddramAddress(uint8_t row, uint8_t col);

 private:
  LcdPcf8574 panel_;
  void restart();
  void noteResult(bool ok);
  bool findDirty(uint8_t* row, uint8_t* col) const;

  char want_[kRows][kCols];
  char shown_[kRows][kCols];
  uint32_t last_op_us_;
  uint32_t wait_us_;
  int8_t init_step_;      // >= 0 while initialising, -1 when ready
  uint8_t hw_addr_;       // DDRAM address the panel's cursor is at (0xFF = unknown)
  uint8_t scan_;          // round-robin start cell so one busy row cannot starve the others
  uint8_t failures_;
  bool present_;
};

}  // namespace bm

#endif  // BM_DISPLAY_H
