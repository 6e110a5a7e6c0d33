// Test double of marcoschwartz/LiquidCrystal_I2C; see the header for what it reproduces and why.
#include "LiquidCrystal_I2C.h"

#include <Arduino.h>
#include <Wire.h>

LiquidCrystal_I2C::LiquidCrystal_I2C(uint8_t lcd_Addr, uint8_t lcd_cols, uint8_t lcd_rows)
    : _Addr(lcd_Addr), _displayfunction(0), _displaycontrol(0), _displaymode(0), _numlines(0),
      _cols(lcd_cols), _rows(lcd_rows), _backlightval(LCD_NOBACKLIGHT) {}

void LiquidCrystal_I2C::init() { init_priv(); }

void LiquidCrystal_I2C::init_priv() {
  Wire.begin();
  _displayfunction = LCD_4BITMODE | LCD_1LINE | LCD_5x8DOTS;
  begin(_cols, _rows);
}

void LiquidCrystal_I2C::begin(uint8_t cols, uint8_t lines, uint8_t dotsize) {
  (void)cols;
  if (lines > 1) _displayfunction |= LCD_2LINE;
  _numlines = lines;
  if (dotsize != 0 && lines == 1) _displayfunction |= LCD_5x10DOTS;

  // The library's power-up waits: 50 ms, then 1 s after resetting the expander.
  delay(50);
  expanderWrite(_backlightval);
  delay(1000);

  // HD44780 datasheet figure 24: three 8-bit function sets, then switch to 4 bits.
  write4bits(0x03 << 4);
  delayMicroseconds(4500);
  write4bits(0x03 << 4);
  delayMicroseconds(4500);
  write4bits(0x03 << 4);
  delayMicroseconds(150);
  write4bits(0x02 << 4);

  command(LCD_FUNCTIONSET | _displayfunction);
  _displaycontrol = LCD_DISPLAYON | LCD_CURSOROFF | LCD_BLINKOFF;
  display();
  clear();
  _displaymode = LCD_ENTRYLEFT | LCD_ENTRYSHIFTDECREMENT;
  command(LCD_ENTRYMODESET | _displaymode);
  home();
}

void LiquidCrystal_I2C::clear() {
  command(LCD_CLEARDISPLAY);
  delayMicroseconds(2000);
}

void LiquidCrystal_I2C::home() {
  command(LCD_RETURNHOME);
  delayMicroseconds(2000);
}

void LiquidCrystal_I2C::setCursor(uint8_t col, uint8_t row) {
  static const uint8_t kRowOffsets[] = {0x00, 0x40, 0x14, 0x54};
  if (row > _numlines) row = (uint8_t)(_numlines - 1);
  command((uint8_t)(LCD_SETDDRAMADDR | (col + kRowOffsets[row & 3])));
}

void LiquidCrystal_I2C::noDisplay() {
  _displaycontrol &= (uint8_t)~LCD_DISPLAYON;
  command(LCD_DISPLAYCONTROL | _displaycontrol);
}
void LiquidCrystal_I2C::display() {
  _displaycontrol |= LCD_DISPLAYON;
  command(LCD_DISPLAYCONTROL | _displaycontrol);
}
void LiquidCrystal_I2C::noCursor() {
  _displaycontrol &= (uint8_t)~LCD_CURSORON;
  command(LCD_DISPLAYCONTROL | _displaycontrol);
}
void LiquidCrystal_I2C::cursor() {
  _displaycontrol |= LCD_CURSORON;
  command(LCD_DISPLAYCONTROL | _displaycontrol);
}
void LiquidCrystal_I2C::noBlink() {
  _displaycontrol &= (uint8_t)~LCD_BLINKON;
  command(LCD_DISPLAYCONTROL | _displaycontrol);
}
void LiquidCrystal_I2C::blink() {
  _displaycontrol |= LCD_BLINKON;
  command(LCD_DISPLAYCONTROL | _displaycontrol);
}
void LiquidCrystal_I2C::scrollDisplayLeft() {
  command(LCD_CURSORSHIFT | LCD_DISPLAYMOVE | LCD_MOVELEFT);
}
void LiquidCrystal_I2C::scrollDisplayRight() {
  command(LCD_CURSORSHIFT | LCD_DISPLAYMOVE | LCD_MOVERIGHT);
}
void LiquidCrystal_I2C::printLeft() { command(LCD_CURSORSHIFT | LCD_CURSORMOVE | LCD_MOVELEFT); }
void LiquidCrystal_I2C::printRight() { command(LCD_CURSORSHIFT | LCD_CURSORMOVE | LCD_MOVERIGHT); }
void LiquidCrystal_I2C::leftToRight() {
  _displaymode |= LCD_ENTRYLEFT;
  command(LCD_ENTRYMODESET | _displaymode);
}
void LiquidCrystal_I2C::rightToLeft() {
  _displaymode &= (uint8_t)~LCD_ENTRYLEFT;
  command(LCD_ENTRYMODESET | _displaymode);
}
void LiquidCrystal_I2C::shiftIncrement() {
  _displaymode |= LCD_ENTRYSHIFTINCREMENT;
  command(LCD_ENTRYMODESET | _displaymode);
}
void LiquidCrystal_I2C::shiftDecrement() {
  _displaymode &= (uint8_t)~LCD_ENTRYSHIFTINCREMENT;
  command(LCD_ENTRYMODESET | _displaymode);
}
void LiquidCrystal_I2C::autoscroll() {
  _displaymode |= LCD_ENTRYSHIFTINCREMENT;
  command(LCD_ENTRYMODESET | _displaymode);
}
void LiquidCrystal_I2C::noAutoscroll() {
  _displaymode &= (uint8_t)~LCD_ENTRYSHIFTINCREMENT;
  command(LCD_ENTRYMODESET | _displaymode);
}

void LiquidCrystal_I2C::createChar(uint8_t location, uint8_t charmap[]) {
  location &= 0x7;
  command((uint8_t)(LCD_SETCGRAMADDR | (location << 3)));
  for (int i = 0; i < 8; i++) write(charmap[i]);
}

void LiquidCrystal_I2C::noBacklight() {
  _backlightval = LCD_NOBACKLIGHT;
  expanderWrite(0);
}
void LiquidCrystal_I2C::backlight() {
  _backlightval = LCD_BACKLIGHT;
  expanderWrite(0);
}
void LiquidCrystal_I2C::setBacklight(uint8_t new_val) {
  if (new_val) {
    backlight();
  } else {
    noBacklight();
  }
}

void LiquidCrystal_I2C::command(uint8_t value) { send(value, 0); }

size_t LiquidCrystal_I2C::write(uint8_t value) {
  send(value, Rs);
  return 1;
}

void LiquidCrystal_I2C::send(uint8_t value, uint8_t mode) {
  write4bits((uint8_t)((value & 0xF0) | mode));
  write4bits((uint8_t)(((value << 4) & 0xF0) | mode));
}

void LiquidCrystal_I2C::write4bits(uint8_t value) {
  expanderWrite(value);
  pulseEnable(value);
}

void LiquidCrystal_I2C::expanderWrite(uint8_t data) {
  Wire.beginTransmission(_Addr);
  Wire.write((int)(data) | _backlightval);
  Wire.endTransmission();  // the result is ignored, as in the library
}

void LiquidCrystal_I2C::pulseEnable(uint8_t data) {
  expanderWrite(data | En);
  delayMicroseconds(1);  // enable pulse must be > 450 ns
  expanderWrite(data & ~En);
  delayMicroseconds(50);  // commands need > 37 us to settle
}
