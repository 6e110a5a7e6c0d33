// Minimal polled I2C (TWI) master for the LCD: write-only transfers with a timeout.
//
// Every build (the Makefile's and PlatformIO's) uses this instead of the Arduino Wire library: the
// LCD only ever writes a few bytes, and Wire's buffers and interrupt-driven state machine cost
// ~1.5 KB of flash and ~170 bytes of RAM, and its twi_stop() waits out its timeout inside the TWI
// interrupt, with interrupts off. Every wait here is bounded (1 ms) and polled with interrupts on,
// so a missing or wedged device can never hang the main loop: the transfer fails, the bus is
// reset and the caller carries on.
#ifndef BM_I2C_MASTER_H
#define BM_I2C_MASTER_H

#include <stdint.h>

namespace bm {
namespace i2c {

// Enables the TWI at `hz` (100 kHz for a PCF8574) with the internal pull-ups on SDA/SCL.
void begin(uint32_t hz);
// START, address+W, `n` data bytes, STOP. False on NACK (no device), bus error or timeout.
bool write(uint8_t address, const uint8_t* data, uint8_t n);

}  // namespace i2c
}  // namespace bm

#endif  // BM_I2C_MASTER_H
