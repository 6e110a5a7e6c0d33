// Test double of the marcoschwartz/LiquidCrystal_I2C library (1.1.x), which PlatformIO's `uno` and
// `nano` envs use and which no registry reachable from the offline build machine carries.
//
// It is written from the library's documented behaviour, not copied: the same public API, the
// same bytes on the bus (PCF8574: P0 RS, P1 RW, P2 EN, P3 backlight, P4..P7 D4..D7; every nibble
// is one Wire transmission with EN high, then one with EN low) and, above all, the same blocking
// waits, so `make firmware-pio` shows what the real library does to the firmware's timing:
//   begin()/init(): delay(50), backlight write, delay(1000), three 0x3 nibbles with 4500, 4500 and
//                   150 us waits, the 0x2 nibble, then function set, display on, clear, entry
//                   mode and home  (~1.06 s in all);
//   clear(), home(): the command, then delayMicroseconds(2000);
//   every nibble:    delayMicroseconds(1) with EN high and delayMicroseconds(50) after it.
// Like the real library it ignores Wire's result codes: a panel that stops answering is not
// reported by any call (the firmware probes for that itself), and setCursor() uses the 20x4 row
// offsets 0x00, 0x40, 0x14, 0x54 for every 4-row panel (the firmware never calls it).
#ifndef LiquidCrystal_I2C_h
#define LiquidCrystal_I2C_h

#include <Print.h>
#include <inttypes.h>

// Commands
#define LCD_CLEARDISPLAY 0x01
#define LCD_RETURNHOME 0x02
#define LCD_ENTRYMODESET 0x04
#define LCD_DISPLAYCONTROL 0x08
#define LCD_CURSORSHIFT 0x10
#define LCD_FUNCTIONSET 0x20
#define LCD_SETCGRAMADDR 0x40
#define LCD_SETDDRAMADDR 0x80

// Entry mode
#define LCD_ENTRYRIGHT 0x00
#define LCD_ENTRYLEFT 0x02
#define LCD_ENTRYSHIFTINCREMENT 0x01
#define LCD_ENTRYSHIFTDECREMENT 0x00

// Display control
#define LCD_DISPLAYON 0x04
#define LCD_DISPLAYOFF 0x00
#define LCD_CURSORON 0x02
#define LCD_CURSOROFF 0x00
#define LCD_BLINKON 0x01
#define LCD_BLINKOFF 0x00

// Display / cursor shift
#define LCD_DISPLAYMOVE 0x08
#define LCD_CURSORMOVE 0x00
#define LCD_MOVERIGHT 0x04
#define LCD_MOVELEFT 0x00

// Function set
#define LCD_8BITMODE 0x10
#define LCD_4BITMODE 0x00
#define LCD_2LINE 0x08
#define LCD_1LINE 0x00
#define LCD_5x10DOTS 0x04
#define LCD_5x8DOTS 0x00

// Backlight
#define LCD_BACKLIGHT 0x08
#define LCD_NOBACKLIGHT 0x00

#define En 0x04  // enable bit
#define Rw 0x02  // read/write bit
#define Rs 0x01  // register select bit

class LiquidCrystal_I2C : public Print {
 public:
  LiquidCrystal_I2C(uint8_t lcd_Addr, uint8_t lcd_cols, uint8_t lcd_rows);
  void begin(uint8_t cols, uint8_t rows, uint8_t charsize = LCD_5x8DOTS);
  void clear();
  void home();
  void noDisplay();
  void display();
  void noBlink();
  void blink();
  void noCursor();
  void cursor();
  void scrollDisplayLeft();
  void scrollDisplayRight();
  void printLeft();
  void printRight();
  void leftToRight();
  void rightToLeft();
  void shiftIncrement();
  void shiftDecrement();
  void noBacklight();
  void backlight();
  void autoscroll();
  void noAutoscroll();
  void createChar(uint8_t location, uint8_t charmap[]);
  void setCursor(uint8_t col, uint8_t row);
  virtual size_t write(uint8_t value);
  void command(uint8_t value);
  void init();

  // The library's "compatibility API" aliases.
  void blink_on() { blink(); }
  void blink_off() { noBlink(); }
  void cursor_on() { cursor(); }
  void cursor_off() { noCursor(); }
  void setBacklight(uint8_t new_val);
  void load_custom_character(uint8_t char_num, uint8_t* rows) { createChar(char_num, rows); }
  void printstr(const char c[]) { print(c); }

  using Print::write;

 private:
  void init_priv();
  void send(uint8_t value, uint8_t mode);
  void write4bits(uint8_t value);
  void expanderWrite(uint8_t data);
  void pulseEnable(uint8_t data);

  uint8_t _Addr;
  uint8_t _displayfunction;
  uint8_t _displaycontrol;
  uint8_t _displaymode;
  uint8_t _numlines;
  uint8_t _cols;
  uint8_t _rows;
  uint8_t _backlightval;
};

#endif  // LiquidCrystal_I2C_h
