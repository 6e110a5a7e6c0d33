/*
 * bmsim: the real blurmeter AVR firmware (build/firmware/blurmeter.elf) in simavr, wired to a model
 * of the rig.
 *
 *   plant   DC motor with inertia driven by the PWM pin (D5) through an H-bridge (IN1 D4, IN2 D12):
 *           v' = (vmax * u - v) / tau, u = signed PWM duty above a static-friction dead band,
 *           integrated every 100 us from the duty Timer0 gives the pin (OC0B); the marker position
 *           advances with v, and every slot of the 20-slot disk produces a beam-break pulse on D3
 *           at the exact cycle the position crosses it (optional jitter and glitch pulses).
 *   lcd     PCF8574 I2C backpack at 0x3F driving a modelled HD44780 (4-bit protocol, DDRAM), so
 *           tests can read what the 16x4 panel shows; can be absent (no ACK).
 *   uart    firmware serial <-> this program (lockstep mode) or a pty (virtual-rig mode).
 *
 * Lockstep mode (default) reads commands on stdin and prints events on stdout; time is simulated
 * and only advances on "run", so tests are deterministic and as fast as the CPU allows:
 *   run MS                 simulate MS milliseconds, then print ". T"
 *   send TEXT              queue TEXT + "\n" for the firmware's serial input
 *   sendraw HEX            queue raw bytes (hex pairs), no terminator
 *   set KEY=VAL ...        plant/rig parameters (vmax tau dead jitter_us glitch_hz glitch_us
 *                          load pulse_frac lcd seed jam i2clog i2cstuck)
 *                          i2cstuck=1: the I2C bus is held (a START never completes);
 *                          i2cstuck=2: transfers go through but a STOP never completes
 *   button 0|1             1 = pressed (D2 pulled low)
 *   bounce US N            N changes of the button contact, one every US microseconds from now
 *                          (a bouncing contact: an odd N ends on the other level)
 *   glitch US              one spurious pulse on D3 (glitch_us wide) US microseconds from now
 *   state                  print "S T v=... x=... duty=... dir=... edges=... glitches=...": true
 *                          marker speed (m/s, + = clockwise), path position (m), PWM duty on D5
 *                          (0..1, averaged over ~20 ms), bridge direction (-1/0/+1), counters
 *   lcd                    print "LCD T |row0|row1|row2|row3|" (16x4 DDRAM offsets)
 *   reset                  reset the AVR (and stop the plant), like pressing the reset button
 *   eeprom HEX             write raw bytes (hex pairs) into the EEPROM from address 0 (e.g. a
 *                          TUNE record, motor_record.h), as a board that was tuned before; kept
 *                          across resets, as simavr keeps the EEPROM (also --eeprom HEX)
 *   hang                   send the CPU into an endless loop (a firmware bug; the watchdog test)
 *   stackfree ADDR         print "K T free=N": SRAM bytes above ADDR (the end of the static data,
 *                          symbol _end) the stack has never touched since boot
 *   timer1                 print "T1 T wrap_in=C": CPU cycles until Timer1 next overflows
 *                          (from simavr's own timer state, so the AVR's registers are not read)
 *   quit
 * Events (T = simulated time in microseconds since start, 3 decimals):
 *   U T LINE               a line the firmware sent (without "\r\n"; bytes < 0x20 or > 0x7e,
 *                          and the backslash, as \xNN)
 *   P T NAME 0|1           output pin change: LASER FOCUS SHUTTER IN1 IN2 LED
 *   C T 0|1 CAUSE tcnt=N ocr=M
 *                          follows every SHUTTER change: what moved D9 (match = Timer1's compare
 *                          unit on a compare match, port = PORTB1/DDRB1 while OC1A is
 *                          disconnected, com = a TCCR1A write, reset), TCNT1 and OCR1A then
 *                          (D9 is modelled from the datasheet: see "D9 = OC1A" below)
 *   B T                    beam-break edge the plant generated on D3 (rising)
 *   G T                    glitch pulse the plant injected on D3
 *   I T                    I2C start addressed to the LCD (only with set i2clog=1)
 *   R T                    the AVR reset itself (watchdog)
 *   X T crashed            the AVR core stopped
 *
 * Virtual-rig mode (--pty --realtime): the UART is bridged to a pseudo-terminal whose path is
 * printed as "PTY /dev/pts/N" (and linked from --link PATH if given); time is throttled to the wall
 * clock. Like an Uno, whose DTR line reboots it when a host opens the port, the AVR only starts
 * when the first client opens the pty (or sends a byte), so that client reads the banner;
 * --no-wait starts it at once. After that, every time a client opens the pty again the AVR is
 * reset, as a real board is on every open (settings are lost; the client reads a fresh banner);
 * --no-reset-on-open keeps it running across opens instead. It runs until
 * SIGINT/SIGTERM.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <sys/inotify.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_eeprom.h"
#include "avr_ioport.h"
#include "avr_timer.h"
#include "avr_twi.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_cycle_timers.h"
#include "sim_elf.h"
#include "sim_io.h"
#include "sim_time.h"

/* Geometry comes from the firmware's own config.h so the model and the firmware agree. */
#include "config.h"
#include "pins.h"

#define F_CPU_HZ 16000000ULL
#define STEP_US 100
#define LCD_ADDR LCD_I2C_ADDR

static avr_t *avr;
static int pty_mode, realtime, wait_client = 1;
/* Reset on every open of the pty (an Uno's DTR auto-reset): an inotify watch on the slave's
 * device node reports every open, even a close and reopen in quick succession. */
static int reset_on_open = 1;
static int open_watch = -1;        /* inotify descriptor, IN_OPEN on the slave */
static volatile int open_detected; /* a client opened it: reset the AVR from the main loop */
static int pty_master = -1, pty_slave = -1;
static volatile sig_atomic_t stop_requested;

/* ---------------------------------------------------------------- time ---------------------- */
static double t_us(void) { return (double)avr->cycle * 1e6 / (double)F_CPU_HZ; }

/* ---------------------------------------------------------------- random -------------------- */
static uint64_t rng_state = 0x9E3779B97F4A7C15ULL;
static double urand(void) {
  /* xorshift64*: reproducible with "set seed=N" */
  rng_state ^= rng_state >> 12;
  rng_state ^= rng_state << 25;
  rng_state ^= rng_state >> 27;
  return (double)((rng_state * 2685821657736338717ULL) >> 11) / 9007199254740992.0;
}
static double nrand(void) {
  double u1 = urand(), u2 = urand();
  if (u1 < 1e-12) u1 = 1e-12;
  return sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2);
}

/* ---------------------------------------------------------------- parameters ---------------- */
static struct {
  double vmax;       /* m/s of marker speed at 100 % duty, no load */
  double tau;        /* s, mechanical time constant */
  double dead;       /* duty fraction lost to static friction */
  double load;       /* m/s subtracted from the no-load speed (a constant drag) */
  double jitter_us;  /* gaussian sigma of the beam-break edge times */
  double glitch_hz;  /* mean rate of spurious pulses on D3 */
  double glitch_us;  /* width of a spurious pulse */
  double pulse_frac; /* share of a slot period the beam stays interrupted */
  int lcd;           /* 1 = an LCD answers at 0x3F */
  int jam;           /* 1 = rotor blocked (stall) */
  int i2clog;        /* 1 = print I events */
} par = {5.0, 0.3, 0.03, 0.0, 0.0, 0.0, 20.0, 0.3, 1, 0, 0};

/* ---------------------------------------------------------------- output -------------------- */
static void out(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static void out(const char *fmt, ...) {
  if (pty_mode) return;
  va_list ap;
  va_start(ap, fmt);
  vfprintf(stdout, fmt, ap);
  va_end(ap);
}

/* ---------------------------------------------------------------- pins ---------------------- */
static avr_irq_t *irq_ldr, *irq_button;

typedef struct {
  const char *name;
  char port;
  int bit;
  int level;
} watched_pin_t;

/* D9 (SHUTTER) is not watched here: simavr's pin does not show what the compare unit drives (see
 * the OC1A model below). */
enum { W_LASER, W_FOCUS, W_IN1, W_IN2, W_LED };
static watched_pin_t watched[] = {
    [W_LASER] = {"LASER", 'D', 7, 0}, [W_FOCUS] = {"FOCUS", 'B', 0, 0},
    [W_IN1] = {"IN1", 'D', 4, 0},     [W_IN2] = {"IN2", 'B', 4, 0},
    [W_LED] = {"LED", 'B', 5, 0},
};
#define N_WATCHED (sizeof(watched) / sizeof(watched[0]))

static void pin_changed(struct avr_irq_t *irq, uint32_t value, void *param) {
  watched_pin_t *w = (watched_pin_t *)param;
  int level = value ? 1 : 0;
  if (level == w->level) return;
  w->level = level;
  out("P %.3f %s %d\n", t_us(), w->name, level);
}

/* ---------------------------------------------------------------- D9 = OC1A ----------------- */
/* The shutter pin as the ATmega328P datasheet defines it, because simavr 1.6 does not: while
 * COM1A1:0 (TCCR1A bits 7:6) are non-zero the pin shows the compare unit's output register OC1A,
 * which a compare match sets or clears as COM1A asks; otherwise it shows PORTB1 (DDRB1 = 1).
 * simavr 1.6 (avr_timer.c, avr_ioport.c) gets three things wrong for normal mode:
 *   - it drives the compare unit's output onto PB1 as if it were an outside signal, so the next
 *     write to any PORTB bit (the FOCUS, IN2 and LED pins share the port) puts PORTB1 back on the
 *     pin in the middle of a pulse;
 *   - avr_timer_comp_on_tov(), meant for PWM, also runs in normal mode on every overflow and on
 *     every OCR1A write whose match is still ahead in the lap: it drives the OPPOSITE level
 *     (set mode: low, clear mode: high);
 *   - FOC1A (TCCR1C) is not modelled at all (the firmware does not use it).
 * The real compare matches still come from simavr's timer, on its TIMER_IRQ_OUT_COMP irq with the
 * level the mode asks for (set: 1, clear: 0), exactly when TCNT1 steps from OCR1A to OCR1A + 1;
 * the opposite level in the same mode can only be an on-overflow raise, and is ignored. */
#define REG_DDRB 0x24
#define REG_PORTB 0x25
#define REG_TCCR1A 0x80
#define REG_OCR1AL 0x88
#define REG_OCR1AH 0x89

static struct {
  int com;   /* COM1A1:0 */
  int latch; /* OC1A, the compare unit's output register (0 after reset) */
  int port;  /* PORTB1 */
  int ddr;   /* DDRB1 */
  int level; /* what the pin shows (an input reads as low: the optocoupler LED is off) */
  unsigned long long ignored; /* simavr's opposite-level on-overflow raises */
} oc1a;

static avr_timer_t *timer1(void) {
  for (avr_io_t *io = avr->io_port; io; io = io->next)
    if (!strcmp(io->kind, "timer") && ((avr_timer_t *)io)->name == '1') return (avr_timer_t *)io;
  return NULL;
}

/* TCNT1 now, from simavr's own timer state (reading the register would run the AVR's read hook). */
static unsigned timer1_count(void) {
  avr_timer_t *t = timer1();
  if (!t || !t->tov_cycles) return 0;
  return (unsigned)(((avr->cycle - t->tov_base) * (t->tov_top + 1ULL)) / t->tov_cycles) & 0xFFFF;
}

/* Prints "P T SHUTTER L" when the pin changes, followed by "C T L CAUSE tcnt=N ocr=M": what moved
 * it (match: the compare unit on a compare match; port: PORTB1/DDRB1 with OC1A disconnected; com:
 * a TCCR1A write switched the pin between PORTB1 and OC1A; reset) and Timer1 at that moment. */
static void oc1a_update(const char *cause) {
  int level = oc1a.ddr ? (oc1a.com ? oc1a.latch : oc1a.port) : 0;
  if (level == oc1a.level) return;
  oc1a.level = level;
  out("P %.3f SHUTTER %d\n", t_us(), level);
  out("C %.3f %d %s tcnt=%u ocr=%u\n", t_us(), level, cause, timer1_count(),
      (unsigned)(avr->data[REG_OCR1AL] | (avr->data[REG_OCR1AH] << 8)));
}

static void oc1a_compare(struct avr_irq_t *irq, uint32_t value, void *param) {
  int v = (value & 0xFF) != 0;
  if (oc1a.com == 3 && v) oc1a.latch = 1;
  else if (oc1a.com == 2 && !v) oc1a.latch = 0;
  else if (oc1a.com == 1 && (value & AVR_IOPORT_OUTPUT)) oc1a.latch ^= 1; /* toggle (unused) */
  else {
    oc1a.ignored++;
    return;
  }
  oc1a_update("match");
}

/* Every write to TCCR1A, PORTB (also a PINB toggle) and DDRB, with the value written. */
static void oc1a_tccr1a(struct avr_irq_t *irq, uint32_t value, void *param) {
  oc1a.com = (value >> 6) & 3;
  oc1a_update("com");
}
static void oc1a_portb(struct avr_irq_t *irq, uint32_t value, void *param) {
  oc1a.port = (value >> SHUTTER_BIT) & 1;
  oc1a_update("port");
}
static void oc1a_ddrb(struct avr_irq_t *irq, uint32_t value, void *param) {
  oc1a.ddr = (value >> SHUTTER_BIT) & 1;
  oc1a_update("port");
}

/* avr_reset() (the reset command, the watchdog) clears the registers without a write. */
static void oc1a_reset(void) {
  oc1a.com = oc1a.latch = oc1a.port = oc1a.ddr = 0;
  oc1a_update("reset");
}

static void oc1a_on_avr_reset(avr_t *a) { oc1a_reset(); }

static void oc1a_attach(void) {
  avr->reset = oc1a_on_avr_reset;
  avr_irq_register_notify(
      avr_io_getirq(avr, AVR_IOCTL_TIMER_GETIRQ('1'), TIMER_IRQ_OUT_COMP + AVR_TIMER_COMPA),
      oc1a_compare, NULL);
  avr_irq_register_notify(avr_iomem_getirq(avr, REG_TCCR1A, NULL, AVR_IOMEM_IRQ_ALL), oc1a_tccr1a,
                          NULL);
  avr_irq_register_notify(avr_iomem_getirq(avr, REG_PORTB, NULL, AVR_IOMEM_IRQ_ALL), oc1a_portb,
                          NULL);
  avr_irq_register_notify(avr_iomem_getirq(avr, REG_DDRB, NULL, AVR_IOMEM_IRQ_ALL), oc1a_ddrb,
                          NULL);
}

/* ---------------------------------------------------------------- D5 = OC0B ----------------- */
/* The motor PWM as the ATmega328P datasheet defines it, not simavr's pin: in fast PWM (the
 * firmware's Timer0 mode) with COM0B1 set (TCCR0A bit 5) D5 is high for OCR0B + 1 of every 256
 * counts, otherwise it shows PORTD5 (DDRD5 = 1). OCR0B is double-buffered in the PWM modes (a
 * write takes effect at BOTTOM); simavr 1.6 applies it at once, so a write of a value the count
 * has already passed (a duty of 2 -> 1 just after BOTTOM) skipped that period's compare match and
 * left D5 high for the whole period: 1 ms of full drive, which the chip never gives (on the
 * strongest family motor at 0.05 m/s, +42 % overshoot, depending only on when in the PWM period
 * the firmware's write landed). The mean over a plant step is what the 20 ms average below needs;
 * the buffer's delay (at most one 1.024 ms period) is left out. */
#define REG_DDRD 0x2A
#define REG_PORTD 0x2B
#define REG_TCCR0A 0x44
#define REG_OCR0B 0x48

static double oc0b_duty(void) {
  if (avr->data[REG_TCCR0A] & 0x20) return (avr->data[REG_OCR0B] + 1) / 256.0;
  return (avr->data[REG_DDRD] & 0x20) && (avr->data[REG_PORTD] & 0x20) ? 1.0 : 0.0;
}

/* ---------------------------------------------------------------- plant --------------------- */
static const double slot_arc_m =
    2.0 * M_PI * (MARKER_RADIUS_MM / 1000.0) / (double)(SLOTS_PER_REV * GEAR_RATIO);

static struct {
  double v;          /* marker speed, m/s, signed (+ = clockwise) */
  double x;          /* marker path position, m */
  double duty;       /* PWM duty (0..1), averaged over ~20 ms (several PWM periods) */
  int dir;           /* -1, 0, +1 from IN1/IN2 */
  uint64_t edges;    /* beam-break edges generated */
  uint64_t glitches;
} plant;

static int ldr_level;
static void set_external_levels(void);

/* Pending D3 transitions live in a small pool of timer slots: simavr keys cycle timers by
 * (callback, param), so every pending transition needs its own param. */
typedef struct {
  int used;
  int level;
  int kind; /* 0 = real edge, 1 = glitch */
} ldr_event_t;
static ldr_event_t ldr_pool[16];

static avr_cycle_count_t ldr_fire(struct avr_t *a, avr_cycle_count_t when, void *param) {
  ldr_event_t *e = (ldr_event_t *)param;
  e->used = 0;
  if (e->level && !ldr_level) {
    if (e->kind == 0) {
      plant.edges++;
      out("B %.3f\n", t_us());
    } else {
      plant.glitches++;
      out("G %.3f\n", t_us());
    }
  }
  ldr_level = e->level;
  set_external_levels();
  avr_raise_irq(irq_ldr, (uint32_t)e->level);
  return 0;
}

static void ldr_schedule(double delay_us, int level, int kind) {
  for (unsigned i = 0; i < sizeof(ldr_pool) / sizeof(ldr_pool[0]); ++i) {
    if (!ldr_pool[i].used) {
      ldr_pool[i].used = 1;
      ldr_pool[i].level = level;
      ldr_pool[i].kind = kind;
      avr_cycle_count_t c = (avr_cycle_count_t)(delay_us * (F_CPU_HZ / 1e6) + 0.5);
      if (c < 1) c = 1;
      avr_cycle_timer_register(avr, c, ldr_fire, &ldr_pool[i]);
      return;
    }
  }
}

static int motor_dir(void) {
  int in1 = watched[W_IN1].level, in2 = watched[W_IN2].level;
  if (in1 && !in2) return 1;
  if (in2 && !in1) return -1;
  return 0;
}

static void plant_reset(void) {
  memset(&plant, 0, sizeof(plant));
}

/* One model step of STEP_US: the duty measured over the step just ended drives the speed for the
 * next one; the beam-break times within the next step are exact for the (constant) speed. */
static avr_cycle_count_t last_step_cycle;

static avr_cycle_count_t plant_step(struct avr_t *a, avr_cycle_count_t when, void *param) {
  const double dt = STEP_US * 1e-6;
  last_step_cycle = avr->cycle;
  double duty = oc0b_duty();
  plant.duty += (duty - plant.duty) * (dt / 0.02);
  plant.dir = motor_dir();

  /* Static friction acts on the mean torque: the motor current follows the ~1 kHz PWM only as its
   * average (the 20 ms mean above), so the dead band applies to that, not to each 100 us sample
   * (which is 0 or 1 and made the dead band vanish at low duty). */
  double drive = plant.duty > par.dead ? (plant.duty - par.dead) / (1.0 - par.dead) : 0.0;
  double target = plant.dir * drive * par.vmax;
  if (target > 0) target = target > par.load ? target - par.load : 0.0;
  if (target < 0) target = -target > par.load ? target + par.load : 0.0;
  if (par.jam) {
    plant.v = 0;
  } else {
    plant.v += (target - plant.v) * (1.0 - exp(-dt / par.tau));
    if (fabs(plant.v) < 1e-6 && target == 0) plant.v = 0;
  }

  /* Slot crossings during the coming step. */
  double v = plant.v;
  if (v != 0) {
    double k = floor(plant.x / slot_arc_m);
    double b = v > 0 ? (k + 1) * slot_arc_m : k * slot_arc_m;
    if (v < 0 && fabs(plant.x - b) < 1e-12) b -= slot_arc_m;
    double t_cross = (b - plant.x) / v;
    if (t_cross >= 0 && t_cross < dt) {
      double at = t_cross * 1e6;
      if (par.jitter_us > 0) at += par.jitter_us * nrand();
      if (at < 0.1) at = 0.1;
      double width = par.pulse_frac * slot_arc_m / fabs(v) * 1e6;
      if (width < 50) width = 50;
      ldr_schedule(at, 1, 0);
      ldr_schedule(at + width, 0, 0);
    }
    plant.x += v * dt;
  }
  if (par.glitch_hz > 0 && urand() < par.glitch_hz * dt) {
    double at = urand() * STEP_US;
    ldr_schedule(at, 1, 1);
    ldr_schedule(at + par.glitch_us, 0, 1);
  }
  return when + avr_usec_to_cycles(avr, STEP_US);
}

/* ---------------------------------------------------------------- LCD model ----------------- */
static struct {
  int selected;
  uint8_t prev;
  int mode8;     /* HD44780 powers up in 8-bit mode */
  int have_high; /* 4-bit mode: high nibble received, waiting for the low one */
  uint8_t high;
  uint8_t addr;
  int cgram;
  char ddram[128];
} lcd;

static avr_irq_t *twi_in;

static void lcd_reset(void) {
  memset(&lcd, 0, sizeof(lcd));
  lcd.mode8 = 1;
  memset(lcd.ddram, ' ', sizeof(lcd.ddram));
}

static void hd_advance(void) {
  lcd.addr = (uint8_t)((lcd.addr + 1) & 0x7F);
  /* 2-line DDRAM: 0x00-0x27 and 0x40-0x67 */
  if (lcd.addr == 0x28) lcd.addr = 0x40;
  if (lcd.addr == 0x68) lcd.addr = 0x00;
}

static void hd_byte(uint8_t v, int rs) {
  if (rs) {
    if (!lcd.cgram) {
      lcd.ddram[lcd.addr & 0x7F] = (char)v;
      hd_advance();
    }
    return;
  }
  if (v & 0x80) {
    lcd.addr = v & 0x7F;
    lcd.cgram = 0;
  } else if (v & 0x40) {
    lcd.cgram = 1;
  } else if (v & 0x20) {
    lcd.mode8 = (v & 0x10) != 0;
    lcd.have_high = 0;
  } else if (v == 0x01) {
    memset(lcd.ddram, ' ', sizeof(lcd.ddram));
    lcd.addr = 0;
    lcd.cgram = 0;
  } else if ((v & 0xFE) == 0x02) {
    lcd.addr = 0;
  }
}

/* PCF8574 bits: P0 RS, P1 RW, P2 EN, P3 backlight, P4-P7 D4-D7. The controller latches on the
 * falling edge of EN. */
static void pcf_write(uint8_t b) {
  if ((lcd.prev & 0x04) && !(b & 0x04) && !(b & 0x02)) {
    uint8_t nib = (uint8_t)(lcd.prev >> 4);
    int rs = lcd.prev & 0x01;
    if (lcd.mode8) {
      hd_byte((uint8_t)(nib << 4), rs);
    } else if (!lcd.have_high) {
      lcd.high = nib;
      lcd.have_high = 1;
    } else {
      lcd.have_high = 0;
      hd_byte((uint8_t)((lcd.high << 4) | nib), rs);
    }
  }
  lcd.prev = b;
}

static void twi_out(struct avr_irq_t *irq, uint32_t value, void *param) {
  avr_twi_msg_irq_t m;
  m.u.v = value;
  if (m.u.twi.msg & TWI_COND_STOP) lcd.selected = 0;
  if (m.u.twi.msg & TWI_COND_START) {
    lcd.selected = par.lcd && ((m.u.twi.addr >> 1) == LCD_ADDR) && !(m.u.twi.addr & 1);
    if (lcd.selected) {
      if (par.i2clog) out("I %.3f\n", t_us());
      avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_ACK, m.u.twi.addr, 1));
    }
  }
  if (lcd.selected && (m.u.twi.msg & TWI_COND_WRITE)) {
    pcf_write(m.u.twi.data);
    avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_ACK, m.u.twi.addr, 1));
  }
}

/* A stuck I2C bus. 1: a device holds SDA low, so the TWI never gets the bus: a START never
 * completes, i.e. TWINT never rises for a polling master and the TWI interrupt never runs for
 * Wire (simavr's TWI would complete it at once; its interrupt enable is pointed at a bit that is
 * always 0 and TWCR reads without TWINT). 2: a device holds the bus after the last byte: the STOP
 * never completes (TWCR reads with TWSTO still set after a write that set it), which is the wait
 * Wire's twi_stop() does inside the TWI interrupt. Only the firmware's own timeouts get it out. */
static int i2c_stuck;
static avr_twi_t *twi_mod;
static avr_regbit_t twi_enable_real;
static int twi_stop_requested;
#define TWI_NEVER_ENABLED 0xC7 /* a reserved ATmega328P register: reads 0, never written */

static uint8_t twcr_read(struct avr_t *a, avr_io_addr_t addr, void *param) {
  uint8_t v = a->data[addr];
  if (i2c_stuck == 1) v &= (uint8_t)~0x80;                      /* TWINT */
  if (i2c_stuck == 2 && twi_stop_requested) v |= (uint8_t)0x10; /* TWSTO */
  return v;
}

static void twcr_written(struct avr_irq_t *irq, uint32_t value, void *param) {
  twi_stop_requested = (value & 0x10) != 0;
}

static void set_i2c_stuck(int mode) {
  i2c_stuck = mode;
  if (!twi_mod) return;
  if (mode == 1) {
    twi_mod->twi.enable.reg = TWI_NEVER_ENABLED;
    twi_mod->twi.enable.bit = 0;
    twi_mod->twi.enable.mask = 1;
  } else {
    twi_mod->twi.enable = twi_enable_real;
  }
  if (mode != 2 && twi_stop_requested) avr->data[twi_mod->r_twcr] &= (uint8_t)~0x10;
}

static void twi_stuck_attach(void) {
  for (avr_io_t *io = avr->io_port; io; io = io->next)
    if (io->kind && !strcmp(io->kind, "twi")) twi_mod = (avr_twi_t *)io;
  if (!twi_mod) {
    fprintf(stderr, "bmsim: no TWI module\n");
    exit(2);
  }
  twi_enable_real = twi_mod->twi.enable;
  avr_register_io_read(avr, twi_mod->r_twcr, twcr_read, NULL);
  avr_irq_register_notify(avr_iomem_getirq(avr, twi_mod->r_twcr, NULL, AVR_IOMEM_IRQ_ALL),
                          twcr_written, NULL);
  set_i2c_stuck(i2c_stuck); /* a --set on the command line came before the TWI was found */
}

static void lcd_print(void) {
  static const uint8_t off[4] = {0x00, 0x40, 0x10, 0x50};
  out("LCD %.3f |", t_us());
  for (int r = 0; r < LCD_ROWS; ++r) {
    for (int c = 0; c < LCD_COLS; ++c) {
      char ch = lcd.ddram[off[r] + c];
      out("%c", (ch >= 0x20 && ch < 0x7f && ch != '|') ? ch : '?');
    }
    out("|");
  }
  out("\n");
}

/* ---------------------------------------------------------------- UART ---------------------- */
static avr_irq_t *uart_in;
static uint8_t *inq;
static size_t inq_head, inq_tail, inq_cap = 1 << 16;
static int uart_xoff;
static char line[1024];
static size_t line_len;

static void inq_push(uint8_t b) {
  size_t next = (inq_head + 1) % inq_cap;
  if (next == inq_tail) return; /* full: drop, like a real overrun */
  inq[inq_head] = b;
  inq_head = next;
}

/* One byte per call: uart_timer() calls this every 100 us, a little slower than simavr delivers
 * bytes at 115200 baud (~93 us), so simavr's 64-byte input FIFO never fills and nothing is lost
 * however much is queued here. */
static void uart_pump(void) {
  if (uart_xoff || inq_tail == inq_head) return;
  uint8_t b = inq[inq_tail];
  inq_tail = (inq_tail + 1) % inq_cap;
  avr_raise_irq(uart_in, b);
}

static void uart_xon_cb(struct avr_irq_t *irq, uint32_t value, void *param) { uart_xoff = 0; }
static void uart_xoff_cb(struct avr_irq_t *irq, uint32_t value, void *param) { uart_xoff = 1; }

static void flush_line(void) {
  line[line_len] = 0;
  out("U %.3f ", t_us());
  for (size_t i = 0; i < line_len; ++i) {
    unsigned char c = (unsigned char)line[i];
    if (c < 0x20 || c > 0x7e || c == '\\')
      out("\\x%02x", c);
    else
      out("%c", c);
  }
  out("\n");
  line_len = 0;
}

static void uart_out_cb(struct avr_irq_t *irq, uint32_t value, void *param) {
  uint8_t b = (uint8_t)value;
  if (pty_mode) {
    if (pty_master >= 0) {
      ssize_t n = write(pty_master, &b, 1);
      (void)n; /* nobody reading and the buffer full: drop, as a board with no host would */
    }
    return;
  }
  if (b == '\n') {
    if (line_len && line[line_len - 1] == '\r') line_len--;
    flush_line();
  } else if (line_len < sizeof(line) - 1) {
    line[line_len++] = (char)b;
  } else {
    flush_line();
    line[line_len++] = (char)b;
  }
}

/* Every millisecond of simulated time: did a client open the pty since? */
static void watch_opens(void) {
  static unsigned calls;
  if (open_watch < 0 || ++calls % 10 != 0) return;
  char buf[4096] __attribute__((aligned(__alignof__(struct inotify_event))));
  ssize_t n = read(open_watch, buf, sizeof(buf));
  for (char *p = buf; n > 0 && p < buf + n;) {
    struct inotify_event *e = (struct inotify_event *)p;
    if (e->mask & IN_OPEN) open_detected = 1;
    p += sizeof(*e) + e->len;
  }
}

static avr_cycle_count_t uart_timer(struct avr_t *a, avr_cycle_count_t when, void *param) {
  if (pty_mode && pty_master >= 0) watch_opens();
  if (pty_mode && pty_master >= 0 && inq_head == inq_tail) {
    uint8_t buf[256];
    ssize_t n = read(pty_master, buf, sizeof(buf));
    for (ssize_t i = 0; i < n; ++i) inq_push(buf[i]);
  }
  uart_pump();
  return when + avr_usec_to_cycles(avr, 100);
}

/* ---------------------------------------------------------------- real time ----------------- */
static struct timespec wall0;
static avr_cycle_count_t cycle0;

static double wall_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)(t.tv_sec - wall0.tv_sec) + (double)(t.tv_nsec - wall0.tv_nsec) * 1e-9;
}

static avr_cycle_count_t throttle(struct avr_t *a, avr_cycle_count_t when, void *param) {
  double sim = (double)(avr->cycle - cycle0) / (double)F_CPU_HZ;
  double ahead = sim - wall_s();
  if (ahead > 0.0005) {
    struct timespec ts = {0, (long)(ahead * 1e9)};
    nanosleep(&ts, NULL);
  }
  return when + avr_usec_to_cycles(avr, 1000);
}

/* ---------------------------------------------------------------- setup --------------------- */
static int button_level = 1; /* pull-up: released = HIGH */

/* Declares what drives D2/D3 from outside. Without this simavr re-asserts the internal pull-up
 * (PORT bit = 1) as the pin level on every write to PORTD, which would "release" a held button
 * whenever the firmware touches another port-D pin. */
static void set_external_levels(void) {
  avr_ioport_external_t ext;
  ext.name = 'D';
  ext.mask = (1 << PIN_BUTTON) | (1 << PIN_LDR);
  ext.value = (uint8_t)((button_level << PIN_BUTTON) | (ldr_level << PIN_LDR));
  avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('D'), &ext);
}

static void set_button(int pressed) {
  button_level = pressed ? 0 : 1;
  set_external_levels();
  avr_raise_irq(irq_button, (uint32_t)button_level);
}

/* "bounce US N": the contact changes N times, every US microseconds. */
static int bounce_left;
static double bounce_us;
static avr_cycle_count_t bounce_step(struct avr_t *a, avr_cycle_count_t when, void *param) {
  set_button(button_level != 0); /* level 1 = released: pressing flips it, and back */
  if (--bounce_left <= 0) return 0;
  return when + avr_usec_to_cycles(avr, bounce_us);
}

static void start_bounce(double every_us, int n) {
  if (n <= 0 || every_us <= 0) return;
  bounce_left = n;
  bounce_us = every_us;
  avr_cycle_timer_register(avr, avr_usec_to_cycles(avr, every_us), bounce_step, NULL);
}

static void drive_inputs(int button_pressed) {
  set_button(button_pressed);
  avr_raise_irq(irq_ldr, (uint32_t)ldr_level);
}

static void start_timers(void) {
  last_step_cycle = avr->cycle;
  avr_cycle_timer_register_usec(avr, STEP_US, plant_step, NULL);
  avr_cycle_timer_register_usec(avr, 100, uart_timer, NULL);
  if (realtime) {
    clock_gettime(CLOCK_MONOTONIC, &wall0);
    cycle0 = avr->cycle;
    avr_cycle_timer_register_usec(avr, 1000, throttle, NULL);
  }
}

/* Fills the SRAM with a pattern before the firmware starts; the stack's high-water mark is then
 * where the pattern ends above the static data ("stackfree"). */
#define PAINT 0xA5
#define SRAM_START 0x100

static void paint_sram(void) {
  for (uint32_t a = SRAM_START; a <= avr->ramend; ++a) avr->data[a] = PAINT;
}

/* Cycles until Timer1 next overflows: lets a test put a beam edge at a chosen Timer1 phase. */
static long long timer1_wrap_in(void) {
  avr_timer_t *t = timer1();
  if (!t || !t->tov_cycles) return -1;
  return (long long)(t->tov_cycles - (avr->cycle - t->tov_base) % t->tov_cycles);
}

static uint32_t stack_free(uint32_t static_end) {
  uint32_t n = 0;
  for (uint32_t a = static_end; a <= avr->ramend && avr->data[a] == PAINT; ++a) ++n;
  return n;
}

static void do_reset(void) {
  avr_reset(avr);
  paint_sram();
  memset(ldr_pool, 0, sizeof(ldr_pool));
  ldr_level = 0;
  lcd_reset();
  plant_reset();
  for (unsigned i = 0; i < N_WATCHED; ++i) watched[i].level = 0;
  line_len = 0;
  inq_head = inq_tail = 0;
  drive_inputs(0);
  start_timers(); /* avr_reset() cancels every cycle timer */
}

/* A reset from inside the chip (the watchdog) also cancels every cycle timer; it shows as the
 * plant step no longer running. Re-arm the model as after a reset from outside. */
static void check_internal_reset(void) {
  if (avr->cycle - last_step_cycle > 4 * avr_usec_to_cycles(avr, STEP_US)) {
    out("R %.3f\n", t_us());
    memset(ldr_pool, 0, sizeof(ldr_pool));
    lcd_reset();
    line_len = 0;
    drive_inputs(button_level == 0);
    start_timers();
  }
}

/* Test hook: sends the CPU into an endless loop (interrupts still enabled), as a firmware bug
 * would; only the watchdog gets it out. The loop instruction goes into the last flash word,
 * which the firmware does not use. */
static void hang(void) {
  uint32_t at = avr->flashend - 1;
  avr->flash[at] = 0xFF; /* rjmp .-2 (0xCFFF, little-endian): jump to itself */
  avr->flash[at + 1] = 0xCF;
  avr->pc = at;
}

static int set_param(const char *kv) {
  char key[32];
  double val;
  if (sscanf(kv, "%31[^=]=%lf", key, &val) != 2) return -1;
  if (!strcmp(key, "vmax")) par.vmax = val;
  else if (!strcmp(key, "tau")) par.tau = val > 1e-3 ? val : 1e-3;
  else if (!strcmp(key, "dead")) par.dead = val;
  else if (!strcmp(key, "load")) par.load = val;
  else if (!strcmp(key, "jitter_us")) par.jitter_us = val;
  else if (!strcmp(key, "glitch_hz")) par.glitch_hz = val;
  else if (!strcmp(key, "glitch_us")) par.glitch_us = val;
  else if (!strcmp(key, "pulse_frac")) par.pulse_frac = val;
  else if (!strcmp(key, "lcd")) par.lcd = val != 0;
  else if (!strcmp(key, "jam")) par.jam = val != 0;
  else if (!strcmp(key, "i2clog")) par.i2clog = val != 0;
  else if (!strcmp(key, "i2cstuck")) set_i2c_stuck((int)val);
  else if (!strcmp(key, "seed")) rng_state = (uint64_t)val * 2654435761ULL + 1;
  else return -1;
  return 0;
}

static int hexval(int c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

/* Writes hex pairs into the EEPROM from address 0; -1 on a bad pair. */
static int write_eeprom(const char *hex) {
  uint8_t bytes[64];
  uint32_t n = 0;
  for (; hex[0] && hex[1] && n < sizeof(bytes); hex += 2) {
    int hi = hexval(hex[0]), lo = hexval(hex[1]);
    if (hi < 0 || lo < 0) return -1;
    bytes[n++] = (uint8_t)(hi * 16 + lo);
  }
  if (hex[0]) return -1;
  /* This simavr's AVR_IOCTL_EEPROM_SET is answered by no module: the bytes go into the EEPROM
   * module's memory directly. */
  for (avr_io_t *io = avr->io_port; io; io = io->next) {
    if (io->kind && !strcmp(io->kind, "eeprom")) {
      avr_eeprom_t *ee = (avr_eeprom_t *)io;
      if (n > ee->size) return -1;
      memcpy(ee->eeprom, bytes, n);
      return 0;
    }
  }
  return -1;
}

static int run_for_us(double us) {
  avr_cycle_count_t target = avr->cycle + (avr_cycle_count_t)(us * (F_CPU_HZ / 1e6));
  while (avr->cycle < target) {
    int st = avr_run(avr);
    if (st == cpu_Done || st == cpu_Crashed) {
      out("X %.3f crashed\n", t_us());
      return -1;
    }
    check_internal_reset();
  }
  return 0;
}

static void lockstep(void) {
  char cmd[8192];
  while (fgets(cmd, sizeof(cmd), stdin)) {
    size_t n = strlen(cmd);
    while (n && (cmd[n - 1] == '\n' || cmd[n - 1] == '\r')) cmd[--n] = 0;
    if (!strncmp(cmd, "run ", 4)) {
      if (run_for_us(atof(cmd + 4) * 1000.0) < 0) {
        fflush(stdout);
        return;
      }
      out(". %.3f\n", t_us());
    } else if (!strncmp(cmd, "send ", 5)) {
      for (const char *p = cmd + 5; *p; ++p) inq_push((uint8_t)*p);
      inq_push('\n');
    } else if (!strncmp(cmd, "sendraw ", 8)) {
      const char *p = cmd + 8;
      while (p[0] && p[1]) {
        int hi = hexval(p[0]), lo = hexval(p[1]);
        if (hi < 0 || lo < 0) break;
        inq_push((uint8_t)(hi * 16 + lo));
        p += 2;
      }
    } else if (!strncmp(cmd, "set ", 4)) {
      char *save = NULL;
      for (char *tok = strtok_r(cmd + 4, " ", &save); tok; tok = strtok_r(NULL, " ", &save))
        if (set_param(tok) < 0) out("E bad parameter %s\n", tok);
    } else if (!strncmp(cmd, "button ", 7)) {
      set_button(atoi(cmd + 7) != 0);
    } else if (!strncmp(cmd, "bounce ", 7)) {
      double every = 0;
      int n = 0;
      if (sscanf(cmd + 7, "%lf %d", &every, &n) != 2) out("E bad bounce %s\n", cmd + 7);
      else start_bounce(every, n);
    } else if (!strncmp(cmd, "glitch ", 7)) {
      double at = atof(cmd + 7);
      ldr_schedule(at, 1, 1);
      ldr_schedule(at + par.glitch_us, 0, 1);
    } else if (!strcmp(cmd, "state")) {
      out("S %.3f v=%.6f x=%.6f duty=%.4f dir=%d edges=%llu glitches=%llu\n", t_us(), plant.v,
          plant.x, plant.duty, plant.dir, (unsigned long long)plant.edges,
          (unsigned long long)plant.glitches);
    } else if (!strcmp(cmd, "lcd")) {
      lcd_print();
    } else if (!strncmp(cmd, "stackfree ", 10)) {
      uint32_t end = (uint32_t)strtoul(cmd + 10, NULL, 0) & 0xFFFF;
      out("K %.3f free=%u\n", t_us(), (unsigned)stack_free(end));
    } else if (!strcmp(cmd, "timer1")) {
      out("T1 %.3f wrap_in=%lld\n", t_us(), timer1_wrap_in());
    } else if (!strcmp(cmd, "hang")) {
      hang();
    } else if (!strncmp(cmd, "eeprom ", 7)) {
      if (write_eeprom(cmd + 7) < 0) out("E bad eeprom %s\n", cmd + 7);
    } else if (!strcmp(cmd, "reset")) {
      do_reset();
      out(". %.3f\n", t_us());
    } else if (!strcmp(cmd, "quit")) {
      break;
    } else if (n) {
      out("E unknown command %s\n", cmd);
    }
    fflush(stdout);
  }
  fflush(stdout);
}

static void on_signal(int sig) { stop_requested = 1; }

static int open_pty(const char *link_path) {
  pty_master = posix_openpt(O_RDWR | O_NOCTTY);
  if (pty_master < 0 || grantpt(pty_master) < 0 || unlockpt(pty_master) < 0) {
    perror("bmsim: posix_openpt");
    return -1;
  }
  const char *slave = ptsname(pty_master);
  /* Keep a slave descriptor open ourselves, in raw mode: a client closing the port then does not
   * hang up the master, and no line discipline (echo!) sends the firmware's output back to it. */
  pty_slave = open(slave, O_RDWR | O_NOCTTY);
  if (pty_slave < 0) {
    perror("bmsim: open pty slave");
    return -1;
  }
  struct termios tio;
  tcgetattr(pty_slave, &tio);
  cfmakeraw(&tio);
  /* A sentinel speed: a client opening the port at 115200 changes it, which wait_for_client()
   * notices (a pty transfers at full speed whatever the setting). */
  cfsetispeed(&tio, B1200);
  cfsetospeed(&tio, B1200);
  tcsetattr(pty_slave, TCSANOW, &tio);
  fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
  if (link_path) {
    unlink(link_path);
    if (symlink(slave, link_path) < 0) perror("bmsim: symlink");
  }
  printf("PTY %s\n", slave);
  fflush(stdout);
  return 0;
}

/* Holds the AVR in reset until a client opens the port (its termios change) or sends a byte,
 * the way an Uno reboots when a host opens its port: the client then reads the banner, which
 * pyserial's open() would otherwise have flushed away. */
static void wait_for_client(double max_s) {
  struct timespec t0, now, nap = {0, 5000000};
  clock_gettime(CLOCK_MONOTONIC, &t0);
  for (;;) {
    struct termios tio;
    if (tcgetattr(pty_slave, &tio) == 0 && cfgetospeed(&tio) != B1200) break;
    uint8_t b;
    ssize_t n = read(pty_master, &b, 1);
    if (n == 1) {
      inq_push(b);
      break;
    }
    if (stop_requested) break;
    clock_gettime(CLOCK_MONOTONIC, &now);
    if (max_s > 0 && (now.tv_sec - t0.tv_sec) + (now.tv_nsec - t0.tv_nsec) * 1e-9 > max_s) break;
    nanosleep(&nap, NULL);
  }
  /* Give the client a moment to finish configuring and flushing before the banner goes out. */
  struct timespec settle = {0, 20000000};
  nanosleep(&settle, NULL);
}

static void usage(void) {
  fprintf(stderr,
          "usage: bmsim [--elf FILE] [--pty [--link PATH] [--no-wait] [--no-reset-on-open]] [--realtime]\n"
          "             [--set KEY=VAL]... [--eeprom HEX]\n"
          "  default: lockstep mode, commands on stdin (see the comment at the top of bmsim.c)\n");
}

int main(int argc, char **argv) {
  const char *elf = "build/firmware/blurmeter.elf";
  const char *link_path = NULL;
  const char *eeprom_hex = NULL;
  for (int i = 1; i < argc; ++i) {
    if (!strcmp(argv[i], "--elf") && i + 1 < argc) elf = argv[++i];
    else if (!strcmp(argv[i], "--pty")) pty_mode = 1;
    else if (!strcmp(argv[i], "--realtime")) realtime = 1;
    else if (!strcmp(argv[i], "--no-wait")) wait_client = 0;
    else if (!strcmp(argv[i], "--no-reset-on-open")) reset_on_open = 0;
    else if (!strcmp(argv[i], "--link") && i + 1 < argc) link_path = argv[++i];
    else if (!strcmp(argv[i], "--eeprom") && i + 1 < argc) eeprom_hex = argv[++i];
    else if (!strcmp(argv[i], "--set") && i + 1 < argc) {
      if (set_param(argv[++i]) < 0) {
        fprintf(stderr, "bmsim: bad parameter %s\n", argv[i]);
        return 2;
      }
    } else {
      usage();
      return 2;
    }
  }
  setvbuf(stdout, NULL, _IOFBF, 1 << 16);

  elf_firmware_t fw;
  memset(&fw, 0, sizeof(fw));
  if (elf_read_firmware(elf, &fw) != 0) {
    fprintf(stderr, "bmsim: cannot read %s (run 'make firmware')\n", elf);
    return 2;
  }
  avr = avr_make_mcu_by_name("atmega328p");
  if (!avr) {
    fprintf(stderr, "bmsim: simavr has no atmega328p\n");
    return 2;
  }
  avr_init(avr);
  avr->frequency = (uint32_t)F_CPU_HZ;
  avr->log = 0;
  avr_load_firmware(avr, &fw);
  if (eeprom_hex && write_eeprom(eeprom_hex) < 0) {
    fprintf(stderr, "bmsim: bad --eeprom %s (hex pairs, at most 64 bytes)\n", eeprom_hex);
    return 2;
  }
  paint_sram();
  inq = malloc(inq_cap);

  /* UART: no polling sleep (simavr would sleep on every status read) and no echo to stdout. */
  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                          uart_out_cb, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                          uart_xon_cb, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                          uart_xoff_cb, NULL);

  irq_ldr = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), PIN_LDR);
  irq_button = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), PIN_BUTTON);
  for (unsigned i = 0; i < N_WATCHED; ++i)
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(watched[i].port),
                                          watched[i].bit),
                            pin_changed, &watched[i]);

  oc1a_attach();

  twi_in = avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
  twi_stuck_attach();
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), twi_out,
                          NULL);

  lcd_reset();
  plant_reset();
  drive_inputs(0);
  start_timers();

  if (pty_mode) {
    if (open_pty(link_path) < 0) return 2;
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);
    if (wait_client) wait_for_client(0);
    if (reset_on_open) {
      /* Opens from now on (the first client's happened before the watch exists). */
      open_watch = inotify_init1(IN_NONBLOCK);
      if (open_watch >= 0 && inotify_add_watch(open_watch, ptsname(pty_master), IN_OPEN) < 0) {
        perror("bmsim: inotify_add_watch");
        close(open_watch);
        open_watch = -1;
      }
    }
    if (realtime) { /* the wall clock starts with the AVR */
      clock_gettime(CLOCK_MONOTONIC, &wall0);
      cycle0 = avr->cycle;
    }
    while (!stop_requested) {
      int st = avr_run(avr);
      if (st == cpu_Done || st == cpu_Crashed) {
        fprintf(stderr, "bmsim: AVR core stopped (state %d)\n", st);
        break;
      }
      check_internal_reset();
      if (open_detected) {
        /* As DTR does: reset once the client has configured and flushed the port (pyserial
         * flushes its input at open), so it reads the banner. */
        open_detected = 0;
        struct timespec settle = {0, 20000000};
        nanosleep(&settle, NULL);
        do_reset();
      }
    }
    if (link_path) unlink(link_path);
    /* Exit without uart_pty-style teardown: simavr 1.6's uart_pty_stop() hangs. */
    _exit(0);
  }
  lockstep();
  _exit(0);
}
