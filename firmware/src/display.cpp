#include "display.h"

#include <string.h>

namespace bm {

namespace {
const uint8_t kRowOffset[4] = {0x00, 0x40, 0x10, 0x50};
// After any character write the HD44780 needs 37 us (plus margin); the I2C transfer itself is
// longer, so this only matters for drivers on a faster bus.
const uint32_t kCharWaitUs = 50;
// A missing or dropped panel is looked for again this often (one address-only I2C write), so a
// panel plugged in later, or one whose connector was only loose, comes back.
const uint32_t kReprobeUs = 2000000UL;
}  // namespace

Display::Display(uint8_t i2c_address)
    : panel_(i2c_address), last_op_us_(0), scan_(0), present_(false) {
  memset(want_, ' ', sizeof(want_));
  // shown_ is only read once the init sequence is done, which blanks it.
  restart();
}

// From the first step of the init sequence, the cursor's position unknown (begin(), and a panel
// that answers again).
void Display::restart() {
  init_step_ = 0;
  failures_ = 0;
  wait_us_ = 0;
  hw_addr_ = 0xFF;
}

uint8_t Display::ddramAddress(uint8_t row, uint8_t col) {
  return (uint8_t)(kRowOffset[row & 3] + col);
}

bool Display::begin(uint32_t now_us) {
  present_ = panel_.probe();
  last_op_us_ = now_us;
  restart();
  return present_;
}

void Display::print(uint8_t row, const char* text) {
  if (row >= kRows) return;
  uint8_t i = 0;
  for (; i < kCols && text[i] != '\0'; ++i) want_[row][i] = text[i];
  for (; i < kCols; ++i) want_[row][i] = ' ';
}

bool Display::idle() const {
  return !present_ || (init_step_ < 0 && memcmp(want_, shown_, sizeof(want_)) == 0);
}

void Display::noteResult(bool ok) {
  if (ok) {
    failures_ = 0;
    return;
  }
  hw_addr_ = 0xFF;  // the panel may have missed part of a command; re-address before writing
  if (++failures_ >= kMaxFailures) present_ = false;
}

bool Display::findDirty(uint8_t* row, uint8_t* col) const {
  const uint8_t cells = kRows * kCols;
  // Round-robin from the cell after the last write, which is where the panel cursor already
  // is, so a run of changed characters needs a single address command.
  for (uint8_t k = 0; k < cells; ++k) {
    uint8_t cell = (uint8_t)((scan_ + k) % cells);
    uint8_t r = cell / kCols, c = cell % kCols;
    if (want_[r][c] != shown_[r][c]) {
      *row = r;
      *col = c;
      return true;
    }
  }
  return false;
}

bool Display::service(uint32_t now_us) {
  if (!present_) {
    if ((uint32_t)(now_us - last_op_us_) < kReprobeUs) return false;
    last_op_us_ = now_us;
    if (panel_.probe()) {
      // Back: initialise it from scratch (it may have lost power) and redraw everything.
      present_ = true;
      restart();
    }
    return true;
  }
  if ((uint32_t)(now_us - last_op_us_) < wait_us_) return false;

  if (init_step_ >= 0) {
    bool done = false;
    uint32_t wait = 0;
    bool ok = panel_.initStep((uint8_t)init_step_, &wait, &done);
    last_op_us_ = now_us;
    wait_us_ = wait;
    noteResult(ok);
    if (!ok) {
      init_step_ = 0;  // start the sequence again; a flaky panel gets kMaxFailures tries
    } else if (done) {
      init_step_ = -1;
      hw_addr_ = 0;  // the sequence ends with clear display: cursor at DDRAM 0, all blank
      memset(shown_, ' ', sizeof(shown_));
    } else {
      ++init_step_;
    }
    return true;
  }

  uint8_t row, col;
  if (!findDirty(&row, &col)) return false;
  uint8_t addr = ddramAddress(row, col);
  bool ok;
  if (addr != hw_addr_) {
    ok = panel_.setAddress(addr);
    if (ok) hw_addr_ = addr;
  } else {
    ok = panel_.writeChar(want_[row][col]);
    if (ok) {
      shown_[row][col] = want_[row][col];
      hw_addr_ = (uint8_t)(addr + 1);  // HD44780 auto-increments (entry mode I/D = 1)
      scan_ = (uint8_t)((row * kCols + col + 1) % (kRows * kCols));
    }
  }
  last_op_us_ = now_us;
  wait_us_ = kCharWaitUs;
  noteResult(ok);
  return true;
}

}  // namespace bm
