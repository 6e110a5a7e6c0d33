// Arduino glue of the blurmeter rig: pins, interrupts, timers, serial, LCD and the watchdog.
// All behaviour lives in bm::Rig (firmware/lib/bm_core); this file only moves events in and
// outputs out, and keeps the main loop free of delay() so nothing here can hold up a shot.
//
// Timing paths:
//   beam break  INT1 ISR timestamps micros() into a ring buffer -> loop -> Rig::onBeamBreak(t)
//   shutter     trigger waiting for the edge: Rig -> Hal::armEdgeShutter(delay) -> the INT1 ISR
//               itself sets Timer1's compare unit to raise D9 (OC1A) at edge + delay;
//               otherwise Rig -> Hal::scheduleShutter(at) -> the same compare unit;
//               the compare ISR -> loop -> Rig::onShutterFired(the match tick's time)
//   button      INT0 ISR queues (time, level) -> loop -> Rig::onButton (Rig debounces)
#include <Arduino.h>
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>
#include <util/atomic.h>

#include "clock.h"
#include "config.h"
#include "display.h"
#include "hal.h"
#include "i2c_master.h"
#include "pin_io.h"
#include "pins.h"
#include "rig.h"
#include "screen.h"
#include "shutter_timer.h"
#include "uart.h"

// ---- reset cause --------------------------------------------------------------------------------
// MCUSR must be read and cleared before anything else: after a watchdog reset the watchdog stays
// enabled (with its shortest timeout) until WDRF is cleared, and would reset the board again
// during start-up. Optiboot 6+ clears MCUSR itself but passes the old value in r2; with no
// bootloader, or an older one, r2 holds nothing meaningful and is used only if it looks like
// reset flags (upper four bits clear).
static uint8_t g_reset_flags __attribute__((section(".noinit")));

extern "C" void bm_early_init(void) __attribute__((naked, used, section(".init3")));
extern "C" void bm_early_init(void) {
  uint8_t flags = MCUSR;
  if (flags == 0) {
    uint8_t r2;
    __asm__ __volatile__("mov %0, r2" : "=r"(r2));
    if ((r2 & 0xF0) == 0) flags = r2;
  }
  g_reset_flags = flags;
  MCUSR = 0;
  wdt_disable();
}

namespace {

const char* resetCause(uint8_t f) {
  if (f & _BV(WDRF)) return "WATCHDOG";
  if (f & _BV(BORF)) return "BROWNOUT";
  if (f & _BV(EXTRF)) return "EXTERNAL";
  if (f & _BV(PORF)) return "POWERON";
  return "UNKNOWN";
}

// ---- interrupt queues ----------------------------------------------------------------------------
// Power-of-two rings, written only by the ISR (head) and read only by the loop (tail); the loop
// copies the 32-bit entries with interrupts disabled.
// 16 transitions (both edges) = 0.4 revolution (1.25 s at 1 m/s): the loop never lags that far.
// Only a burst of glitches can fill it; later edges of the burst are then dropped, which the rig
// would reject as glitches anyway. g_beam_level: 1 = beam interrupted (the edge shots come from).
const uint8_t kBeamQueue = 16;
volatile uint32_t g_beam[kBeamQueue];
volatile uint8_t g_beam_level[kBeamQueue];
volatile uint8_t g_beam_head, g_beam_tail;

const uint8_t kButtonQueue = 8;
volatile uint32_t g_btn_time[kButtonQueue];
volatile uint8_t g_btn_level[kButtonQueue];
volatile uint8_t g_btn_head, g_btn_tail;

}  // namespace

// Beam edge (both directions). A naked stub reads Timer1 a dozen cycles after the edge (a C
// ISR's prologue alone is ~75 cycles) and, for an armed short-delay shot on a rising edge, sets
// up the rise itself: OCR1A = count + bm_stub_lead and OC1A connected in set mode, so Timer1's
// compare unit raises D9 on that tick. The C part then times the shot from that count (corrected
// by kBeamLatencyTicks), takes the micros() timestamp for the rig (4 us steps) and queues the edge.
extern "C" {
volatile uint16_t bm_beam_tcnt __attribute__((used, externally_visible));
// A signal handler (full register save, reti) reached by a jump from the naked INT1 stub, not
// from the vector table; its assembler name starts with __vector, as GCC expects of one.
void bm_beam_isr(void) __asm__("__vector_bm_beam") __attribute__((signal, used, externally_visible));
}

#if BM_BEAM_EDGE_RISING
#define BM_SKIP_IF_RESTORED "sbic"  // skip the next jump when D3 is low: the beam came back
#else
#define BM_SKIP_IF_RESTORED "sbis"
#endif

ISR(INT1_vect, ISR_NAKED) {
  __asm__ __volatile__(
      "push r24\n\t"
      "in r24, __SREG__\n\t"
      "push r24\n\t"
      "push r25\n\t"
      "lds r24, %[tcntl]\n\t"  // reading the low byte latches the high one
      "lds r25, %[tcnth]\n\t"
      "push r23\n\t"
      "lds r23, bm_stub_lead\n\t"
      "tst r23\n\t"
      "breq 2f\n\t"
      BM_SKIP_IF_RESTORED " %[pind], %[ldr]\n\t"
      "rjmp 1f\n\t"
      "rjmp 2f\n\t"
      // Short delay: OCR1A = count + lead (high byte first), then OC1A "set on compare match".
      "1: add r24, r23\n\t"
      "brcc 3f\n\t"
      "inc r25\n\t"
      "3: sts %[ocrh], r25\n\t"
      "sts %[ocrl], r24\n\t"
      "ldi r23, %[set]\n\t"
      "sts %[tccr], r23\n\t"
      "lds r23, bm_stub_lead\n\t"  // back to the count for the C part
      "sub r24, r23\n\t"
      "brcc 2f\n\t"
      "dec r25\n\t"
      "2: sts bm_beam_tcnt, r24\n\t"
      "sts bm_beam_tcnt+1, r25\n\t"
      "pop r23\n\t"
      "pop r25\n\t"
      "pop r24\n\t"
      "out __SREG__, r24\n\t"
      "pop r24\n\t"
      "jmp __vector_bm_beam\n\t"
      :
      : [tcntl] "n"(_SFR_MEM_ADDR(TCNT1L)), [tcnth] "n"(_SFR_MEM_ADDR(TCNT1H)),
        [ocrl] "n"(_SFR_MEM_ADDR(OCR1AL)), [ocrh] "n"(_SFR_MEM_ADDR(OCR1AH)),
        [tccr] "n"(_SFR_MEM_ADDR(TCCR1A)), [set] "M"(_BV(COM1A1) | _BV(COM1A0)),
        [pind] "I"(_SFR_IO_ADDR(PIND)), [ldr] "I"(PIN_LDR));
}

void bm_beam_isr(void) {
  const uint16_t tcnt = bm_beam_tcnt;
  const bool ovf = (TIFR1 & _BV(TOV1)) != 0;
  const uint8_t pin = (uint8_t)((PIND >> PIN_LDR) & 1);
#if BM_BEAM_EDGE_RISING
  const uint8_t interrupted = pin;
#else
  const uint8_t interrupted = (uint8_t)(pin ^ 1);
#endif
  const uint32_t tick = bm::shutter::extendTicks(tcnt, ovf);
  bool taken = false;
  if (interrupted) {
    taken = bm::shutter::onBeamEdge(tick);
  } else {
    bm::shutter::onBeamRelease(tick);
  }
  const uint32_t t = micros();
  if (taken) bm::shutter::takenAt(t);
  uint8_t next = (uint8_t)((g_beam_head + 1) & (kBeamQueue - 1));
  if (next == g_beam_tail) return;
  g_beam[g_beam_head] = t;
  g_beam_level[g_beam_head] = interrupted;
  g_beam_head = next;
}

// Button (any change): queue the time and the level; Rig debounces the raw edges in time.
// A contact bouncing faster than the loop drains the queue fills it; the newest entry then takes
// each further edge, so the last level and the time of the last change always reach the rig
// (dropping them instead once left a released button "held" and read a bouncy tap as LONG, which
// stops the motor). The edges in between only ever restart the debounce, which the newest time
// does as well.
ISR(INT0_vect) {
  const uint32_t t = micros();
  const uint8_t level = (uint8_t)((PIND >> PIN_BUTTON) & 1);
  uint8_t slot = g_btn_head;
  const uint8_t next = (uint8_t)((slot + 1) & (kButtonQueue - 1));
  if (next == g_btn_tail) {
    slot = (uint8_t)((slot - 1) & (kButtonQueue - 1));  // full: overwrite the newest entry
  } else {
    g_btn_head = next;
  }
  g_btn_time[slot] = t;
  g_btn_level[slot] = level;
}

#if PIN_MOTOR_PWM != 5
#error "BoardHal::motorPwm drives OC0B, which is D5: adapt it together with PIN_MOTOR_PWM"
#endif

namespace {

// ---- the board's Hal --------------------------------------------------------------------------
class BoardHal : public bm::Hal {
 public:
  void setMotor(uint8_t duty, bool ccw) {
#if PWM_MAX < 255
    if (duty > PWM_MAX) duty = PWM_MAX;
#endif
    // Direction first (hal.h contract); both inputs low = coast when off.
    bm::pin::write(PIN_MOTOR_IN1, duty && !ccw);
    bm::pin::write(PIN_MOTOR_IN2, duty && ccw);
    motorPwm(duty);
  }
  // analogWrite(5, duty) without its all-pins dispatch: Timer0 is already in fast PWM (Arduino's
  // init()), OC0B drives D5 for duties 1..254; 0 and 255 are a plain LOW/HIGH pin (a fast-PWM
  // compare output always leaves a 1/256 spike at either end). Fast PWM is high for OCR0B + 1
  // counts of 256, so OCR0B = duty - 1 makes the mean exactly duty/256, what the feed-forward
  // assumes (analogWrite's duty/256 + 1/256 is 1/18 too much at duty 18).
  static void motorPwm(uint8_t duty) {
    if (duty == 0 || duty == 255) {
      TCCR0A &= (uint8_t)~_BV(COM0B1);
      bm::pin::write(PIN_MOTOR_PWM, duty);
    } else {
      OCR0B = (uint8_t)(duty - 1);
      TCCR0A |= _BV(COM0B1);
    }
  }
  void setFocus(bool on) { bm::pin::write(PIN_FOCUS, on); }
  void setLaser(bool on) { bm::pin::write(PIN_LASER, on); }
  void scheduleShutter(uint32_t at_us, uint32_t width_us) { bm::shutter::schedule(at_us, width_us); }
  void cancelShutter() { bm::shutter::cancel(); }
  void armEdgeShutter(uint32_t not_before_us, uint32_t delay_us, uint32_t width_us,
                      uint32_t min_pulse_us) {
    bm::shutter::armEdge(not_before_us, delay_us, width_us, min_pulse_us);
  }
  bool disarmEdgeShutter(uint32_t* edge_us, uint32_t* at_us) {
    return bm::shutter::disarmEdge(edge_us, at_us);
  }
  // uart::write blocks only when the 128-byte TX ring is full; timing does not suffer from it
  // because the shutter and the beam timestamps run in interrupts.
  void sendLine(const char* line) {
    bm::uart::write(line);
    bm::uart::write("\r\n");
  }

  // The tune record (bm::saveMotorRecord): eeprom_update_byte skips unchanged bytes (wear) and
  // busy-waits ~3.4 ms per changed one, once after a TUNE, with the motor off.
  uint8_t storeRead(uint16_t addr) { return eeprom_read_byte((const uint8_t*)addr); }
  void storeWrite(uint16_t addr, uint8_t value) { eeprom_update_byte((uint8_t*)addr, value); }

  bool led_on = false;  // the status LED mirrors shutter::busy(): shot scheduled or pulse on
};

BoardHal g_hal;
bm::Rig g_rig(g_hal);
bm::Display g_lcd(LCD_I2C_ADDR);

const uint32_t kStartupScreenUs = 10000000UL;  // paper: parameters shown for 10 s ...
const uint32_t kScreenRefreshUs = 250000UL;    // re-render the framebuffer 4x a second
const uint8_t kSerialBurst = 32;               // bytes handled per loop pass

uint32_t g_boot_us;
uint32_t g_last_render_us;
bool g_startup_screen = true;  // ... or until the button is pressed
bool g_lcd_was_present;

void sendInfo(const char* key, const char* value) {
  bm::uart::write('#');
  bm::uart::write(key);
  bm::uart::write(',');
  bm::uart::write(value);
  bm::uart::write("\r\n");
}

void drainBeam() {
  for (;;) {
    uint32_t t;
    uint8_t interrupted;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
      if (g_beam_tail == g_beam_head) return;
      t = g_beam[g_beam_tail];
      interrupted = g_beam_level[g_beam_tail];
      g_beam_tail = (uint8_t)((g_beam_tail + 1) & (kBeamQueue - 1));
    }
    if (interrupted) {
      g_rig.onBeamBreak(t);
    } else {
      g_rig.onBeamRelease(t);
    }
  }
}

void drainButton() {
  for (;;) {
    uint32_t t;
    uint8_t level;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
      if (g_btn_tail == g_btn_head) return;
      t = g_btn_time[g_btn_tail];
      level = g_btn_level[g_btn_tail];
      g_btn_tail = (uint8_t)((g_btn_tail + 1) & (kButtonQueue - 1));
    }
    bool pressed = level == 0;  // pull-up: pressed = LOW
    if (pressed) g_startup_screen = false;
    g_rig.onButton(pressed, t);
  }
}

// LCD traffic is paused from the moment the rig waits for the beam edge until the shutter pulse
// is over: one I2C transfer is ~0.5 ms of loop time, which would delay processing the edge.
bool shotPending() {
  if (bm::shutter::busy()) return true;
  bm::TriggerState s = g_rig.status().trigger;
  return s == bm::TRIG_WAIT_EDGE || s == bm::TRIG_DELAY || s == bm::TRIG_SHUTTER;
}

void serviceDisplay(uint32_t now) {
  const bool present = g_lcd.present();
  if (present != g_lcd_was_present) {
    g_lcd_was_present = present;
    sendInfo("LCD", present ? "OK" : "LOST");
  }
  if (!present) {
    if (!shotPending()) g_lcd.service(now);  // the 2-second probe for a panel coming back
    return;
  }
  if (g_startup_screen && (uint32_t)(now - g_boot_us) >= kStartupScreenUs) g_startup_screen = false;
  if ((uint32_t)(now - g_last_render_us) >= kScreenRefreshUs) {
    g_last_render_us = now;
    if (g_startup_screen)
      bm::screen::renderStartup(g_lcd, g_rig.status());
    else
      bm::screen::renderRunning(g_lcd, g_rig.status());
  }
  if (!shotPending()) g_lcd.service(now);
}

// The UART's receive ISR drops bytes silently once its ring is full (uart::kRxBuffer - 1 bytes
// waiting). Only this loop empties the buffer, so a full buffer means bytes may have been
// dropped right after the last byte it holds: stream position g_rx_count + available(). Reading
// on from a full buffer lets later bytes in behind that gap, so the gap's position is noted
// before every read. Once the stream reaches it, the rig is told, and the line in progress is
// answered ERR,13 instead of running a torn request. Between the first and the last gap noted
// (the buffer can fill again while replies wait for the transmit buffer) every line is answered
// so: one that was whole costs a needless ERR,13, a torn one never runs. A gap at a line end with
// nothing received after it is the tail of a burst that stopped: ERR,13 goes out at once, and the
// host's next request, whenever it comes, starts a line of its own.
uint16_t g_rx_count;           // bytes read from the UART since boot (wraps)
uint16_t g_gap_first, g_gap_last;
bool g_gap;

void serviceSerial() {
  for (uint8_t i = 0; i < kSerialBurst; ++i) {
    const uint8_t waiting = bm::uart::available();
    if (waiting == 0) return;
    if (waiting >= bm::uart::kRxBuffer - 1) {
      const uint16_t at = (uint16_t)(g_rx_count + (uint16_t)waiting);
      if (!g_gap) g_gap_first = at;
      g_gap_last = at;
      g_gap = true;
    }
    g_rig.onByte((char)bm::uart::read(), micros());
    ++g_rx_count;
    if (g_gap && (int16_t)(g_rx_count - g_gap_first) >= 0) {
      g_rig.onInputLost(bm::uart::available() == 0);
      if ((int16_t)(g_rx_count - g_gap_last) >= 0) g_gap = false;
    }
  }
}

void setupPins() {
  // What pinMode() would do, without linking it (flash): after reset every pin is an input
  // without pull-up, which is right for the LDR (driven by the comparator); the button gets its
  // pull-up, the rest become outputs.
  bm::pin::output(PIN_LASER);
  bm::pin::output(PIN_FOCUS);
  bm::pin::output(PIN_SHUTTER);
  bm::pin::output(PIN_MOTOR_PWM);
  bm::pin::output(PIN_MOTOR_IN1);
  bm::pin::output(PIN_MOTOR_IN2);
  bm::pin::output(PIN_STATUS_LED);
  bm::pin::write(PIN_BUTTON, true);
  bm::pin::write(PIN_FOCUS, false);
  bm::pin::write(PIN_SHUTTER, false);
  bm::pin::write(PIN_MOTOR_IN1, false);
  bm::pin::write(PIN_MOTOR_IN2, false);
  BoardHal::motorPwm(0);
}

void setupInterrupts() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    // INT1 and INT0: any change (both beam edges: the width of a beam break tells it from a glitch).
    EICRA = (uint8_t)(_BV(ISC10) | _BV(ISC00));
    EIFR = _BV(INTF1) | _BV(INTF0);
    EIMSK = _BV(INT1) | _BV(INT0);
  }
}

}  // namespace

void setup() {
  setupPins();
  bm::uart::begin(115200);

  // 100 kHz, what the PCF8574 backpack wants. Every wait of a transfer is bounded (1 ms), so a
  // missing or wedged LCD never holds the loop up.
  bm::i2c::begin(100000);

  bm::shutter::begin();
  setupInterrupts();

  g_boot_us = micros();
  g_rig.begin(g_boot_us);  // banner; the protocol is live from here on
  sendInfo("RESET", resetCause(g_reset_flags));

  g_lcd_was_present = g_lcd.begin(micros());
  sendInfo("LCD", g_lcd_was_present ? "OK" : "ABSENT");
  g_last_render_us = micros() - kScreenRefreshUs;

  wdt_enable(WDTO_500MS);
}

void loop() {
  wdt_reset();

  drainBeam();
  drainButton();
  bm::shutter::poll();
  uint32_t fired_us;
  if (bm::shutter::takeFired(&fired_us)) g_rig.onShutterFired(fired_us);
  bool busy = bm::shutter::busy();
  if (busy != g_hal.led_on) {
    bm::pin::write(PIN_STATUS_LED, busy);
    g_hal.led_on = busy;
  }

  serviceSerial();

  // Drained again just before poll()'s timestamp: a rising edge confirmed by time (no falling edge
  // seen) must really have had none before that timestamp.
  drainBeam();
  g_rig.poll(micros());
  serviceDisplay(micros());
}

// Instead of the Arduino core's main(): the clock instead of init() (clock.h says why), no
// serialEvent() poll. setup() runs with interrupts on, as there: micros() and the UART need them.
int main() {
  bm::clock::begin();
  sei();
  setup();
  for (;;) loop();
}
