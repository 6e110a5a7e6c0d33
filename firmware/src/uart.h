// USART0 (the USB serial link) with interrupt-driven receive and transmit rings: what the firmware
// used of the Arduino core's HardwareSerial/Print, without their virtual calls, peek/flush and
// the Serial object's constructor (~600 bytes of flash).
//
// Receive: the RX interrupt appends to a kRxBuffer ring; a byte arriving while it is full is
// dropped (as HardwareSerial does), which main.cpp detects from available() reaching
// kRxBuffer - 1. Transmit: write() queues into a kTxBuffer ring drained by the UDRE interrupt;
// it waits only while the ring is full (with interrupts off it drains the ring by polling, so it
// never dead-locks).
#ifndef BM_UART_H
#define BM_UART_H

#include <stdint.h>

namespace bm {
namespace uart {

// Powers of two (index masks). 128 TX bytes: one full reply plus an event never wait.
const uint8_t kRxBuffer = 64;
const uint8_t kTxBuffer = 128;

// 8N1 at `baud` with the double-speed divider, as Arduino's Serial.begin() picks it at 16 MHz
// (115200 -> UBRR 16, 117647 baud, +2.1 %: what every Arduino board and its USB bridge expect).
void beginUbrr(uint16_t ubrr);
inline void begin(uint32_t baud) { beginUbrr((uint16_t)((F_CPU / 4 / baud - 1) / 2)); }
// Bytes waiting (0 .. kRxBuffer - 1).
uint8_t available();
// The oldest waiting byte; call only when available() > 0.
uint8_t read();
void write(uint8_t c);
void write(const char* s);  // a NUL-terminated string

}  // namespace uart
}  // namespace bm

#endif  // BM_UART_H
