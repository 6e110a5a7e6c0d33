#include "i2c_master.h"

#include <Arduino.h>
#include <avr/io.h>
#include <util/twi.h>

namespace bm {
namespace i2c {

namespace {

// One byte at 100 kHz takes 90 us; 1 ms per step allows for clock stretching and is still short
// enough that a dead bus costs the loop at most a few ms once (the LCD driver then gives up).
const uint16_t kStepTimeoutUs = 1000;

bool waitInt() {
  uint16_t start = (uint16_t)micros();
  while (!(TWCR & _BV(TWINT))) {
    if ((uint16_t)((uint16_t)micros() - start) > kStepTimeoutUs) return false;
  }
  return true;
}

void reset() {
  TWCR = 0;  // abandon the transfer and release the bus ...
  TWCR = _BV(TWEN);  // ... then take it up again
}

// False when the STOP never completed (a device holds the bus): the transfer counts as failed, so
// the LCD driver gives a wedged panel up instead of paying this wait on every loop pass.
bool stop() {
  TWCR = _BV(TWINT) | _BV(TWEN) | _BV(TWSTO);
  uint16_t start = (uint16_t)micros();
  while (TWCR & _BV(TWSTO)) {
    if ((uint16_t)((uint16_t)micros() - start) > kStepTimeoutUs) {
      reset();
      return false;
    }
  }
  return true;
}

}  // namespace

void begin(uint32_t hz) {
  PORTC |= _BV(PORTC4) | _BV(PORTC5);  // internal pull-ups (the backpack has stronger ones)
  TWSR = 0;                             // prescaler 1
  TWBR = (uint8_t)((F_CPU / hz - 16) / 2);
  TWCR = _BV(TWEN);
}

bool write(uint8_t address, const uint8_t* data, uint8_t n) {
  TWCR = _BV(TWINT) | _BV(TWEN) | _BV(TWEA) | _BV(TWSTA);
  if (!waitInt()) {
    reset();
    return false;
  }
  uint8_t st = TW_STATUS;
  if (st != TW_START && st != TW_REP_START) {
    reset();
    return false;
  }
  TWDR = (uint8_t)(address << 1);  // SLA+W
  TWCR = _BV(TWINT) | _BV(TWEN) | _BV(TWEA);
  if (!waitInt()) {
    reset();
    return false;
  }
  // simavr 1.6 reports an acknowledged SLA+W as 0x28 (data ACK) instead of 0x18; Wire's ISR
  // treats both alike, and on real silicon 0x28 cannot follow SLA+W, so accepting it is safe.
  uint8_t sla = TW_STATUS;
  bool ok = sla == TW_MT_SLA_ACK || sla == TW_MT_DATA_ACK;
  for (uint8_t i = 0; ok && i < n; ++i) {
    TWDR = data[i];
    TWCR = _BV(TWINT) | _BV(TWEN) | _BV(TWEA);
    if (!waitInt()) {
      reset();
      return false;
    }
    ok = TW_STATUS == TW_MT_DATA_ACK;
  }
  return stop() && ok;
}

}  // namespace i2c
}  // namespace bm
