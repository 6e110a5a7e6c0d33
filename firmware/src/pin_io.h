// Digital pins by their Arduino Uno/Nano number, for pin numbers known at compile time: each call
// is one sbi/cbi instruction. digitalWrite() looks the port up in flash tables at run time and
// also switches a timer's PWM off the pin; this firmware manages its two timer pins itself (D5 in
// BoardHal::motorPwm, D9 in shutter_timer), so it needs neither (~250 bytes of flash).
#ifndef BM_PIN_IO_H
#define BM_PIN_IO_H

#include <avr/io.h>
#include <stdint.h>

namespace bm {
namespace pin {

// D0-D7 = PORTD, D8-D13 = PORTB, D14-D19 (A0-A5) = PORTC.
#define BM_PIN_REG(pin, d, b, c) (*((pin) < 8 ? &(d) : (pin) < 14 ? &(b) : &(c)))
#define BM_PIN_BIT(pin) ((uint8_t)(1u << ((pin) < 8 ? (pin) : (pin) < 14 ? (pin) - 8 : (pin) - 14)))

__attribute__((always_inline)) inline void write(uint8_t p, bool high) {
  if (high)
    BM_PIN_REG(p, PORTD, PORTB, PORTC) |= BM_PIN_BIT(p);
  else
    BM_PIN_REG(p, PORTD, PORTB, PORTC) &= (uint8_t)~BM_PIN_BIT(p);
}

__attribute__((always_inline)) inline void output(uint8_t p) {
  BM_PIN_REG(p, DDRD, DDRB, DDRC) |= BM_PIN_BIT(p);
}

}  // namespace pin
}  // namespace bm

#endif  // BM_PIN_IO_H
