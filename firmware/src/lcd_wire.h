// The LCD on the Arduino core's Wire library: the PlatformIO builds (-DBM_USE_WIRE in
// platformio.ini; `make firmware-pio` builds the same offline).
//
// Wire waits for the bus in busy loops bounded by setWireTimeout() (main.cpp: kWireTimeoutUs):
// each wait of a transaction, and twi_stop()'s wait for the STOP, which runs in the TWI interrupt,
// i.e. with interrupts off. One transaction per loop pass (lcd_pcf8574.h) keeps a stuck bus to one
// timeout per pass, and three failed transfers in a row give the panel up (#LCD,LOST; probed
// again every 2 s).
#ifndef BM_LCD_WIRE_H
#define BM_LCD_WIRE_H

#ifdef BM_USE_WIRE

#include "lcd_pcf8574.h"

namespace bm {

class LcdWire : public LcdPcf8574 {
 public:
  explicit LcdWire(uint8_t address) : LcdPcf8574(address) {}

 protected:
  bool transfer(uint8_t address, const uint8_t* data, uint8_t n);
};

}  // namespace bm

#endif  // BM_USE_WIRE
#endif  // BM_LCD_WIRE_H
