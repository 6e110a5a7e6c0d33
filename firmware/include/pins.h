// Pin map of the blurmeter rig controller (ATmega328P: Arduino Uno / Nano).
//
// This is the only file that says which wire goes where (grbl's cpu_map idea). The paper's
// Appendix I fixes LDR D3/INT1, button D2/INT0, laser D7, focus D8, shutter D9 and the 16x4 I2C LCD
// at 0x3F; the motor pins are ours. hardware/pinmap.md documents the same table for people with a
// soldering iron; keep both in step.
//
// Port/bit pairs are given next to the Arduino pin numbers because the time-critical paths (the
// shutter edge in the Timer1 compare ISR, the beam-break ISR) write and read the ports directly:
// digitalWrite() costs ~4 us and would eat into the 0.1 ms shutter budget for no reason.
#ifndef BM_PINS_H
#define BM_PINS_H

// --- inputs ------------------------------------------------------------------------------------
// Beam-break tachometer: laser -> slotted disk -> LDR -> comparator/Schmitt trigger -> D3 (INT1).
// The conditioned signal goes HIGH while the beam is interrupted; the RISING edge is the
// beam-break event the firmware timestamps (set BM_BEAM_EDGE_RISING 0 for a comparator wired the
// other way round).
#define PIN_LDR 3
#define BM_BEAM_EDGE_RISING 1

// Push button to ground with the internal pull-up (pressed = LOW) on D2 (INT0).
#define PIN_BUTTON 2

// --- outputs -----------------------------------------------------------------------------------
#define PIN_LASER 7  // laser diode module (via transistor if it draws > 20 mA)
#define PIN_FOCUS 8  // optocoupler LED for the camera's focus (half-press) line, active HIGH
#define PIN_SHUTTER 9  // optocoupler LED for the camera's shutter line, active HIGH
#define SHUTTER_PORT PORTB
#define SHUTTER_DDR DDRB
#define SHUTTER_BIT 1  // D9 = PB1

// Motor: H-bridge (TB6612FNG or L298N) with one PWM input and two direction inputs.
// PWM on D5 = OC0B, Timer0 fast PWM (~976 Hz, shared with millis()/micros(), which is why its mode
// is never changed). D3/D9/D10/D11 phase-correct PWM is not used: D3/D9 are taken by the paper's
// wiring, and simavr does not model phase-correct PWM, so the end-to-end tests could not see it.
#define PIN_MOTOR_PWM 5  // TB6612 PWMA / L298N ENA
#define PIN_MOTOR_IN1 4  // TB6612 AIN1 / L298N IN1: HIGH for clockwise
#define PIN_MOTOR_IN2 12  // TB6612 AIN2 / L298N IN2: HIGH for counter-clockwise
// TB6612 STBY is tied to VCC on the board (no pin spent on it).

#define PIN_STATUS_LED 13  // on-board LED: lit while a shot is pending or the pulse is high

// --- LCD ---------------------------------------------------------------------------------------
// 16x4 HD44780 behind a PCF8574 I2C backpack on A4 (SDA) / A5 (SCL).
#define LCD_I2C_ADDR 0x3F
#define LCD_COLS 16
#define LCD_ROWS 4

#endif  // BM_PINS_H
