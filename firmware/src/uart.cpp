#include "uart.h"

#include <avr/interrupt.h>
#include <avr/io.h>

namespace bm {
namespace uart {

namespace {

static_assert((kRxBuffer & (kRxBuffer - 1)) == 0 && (kTxBuffer & (kTxBuffer - 1)) == 0,
              "ring sizes must be powers of two");

// Each ring: head written by the producer only, tail by the consumer only; one-byte indices are
// read and written atomically.
volatile uint8_t g_rx[kRxBuffer];
volatile uint8_t g_rx_head, g_rx_tail;
volatile uint8_t g_tx[kTxBuffer];
volatile uint8_t g_tx_head, g_tx_tail;

// Moves the next queued byte into the data register (UDRE set); the last one turns the
// data-register-empty interrupt off.
inline void sendNext() {
  const uint8_t t = g_tx_tail;
  UDR0 = g_tx[t];
  const uint8_t next = (uint8_t)((t + 1) & (kTxBuffer - 1));
  g_tx_tail = next;
  if (next == g_tx_head) UCSR0B &= (uint8_t)~_BV(UDRIE0);
}

}  // namespace

void beginUbrr(uint16_t ubrr) {
  UCSR0A = _BV(U2X0);
  UBRR0 = ubrr;
  UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);  // 8N1
  UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

uint8_t available() { return (uint8_t)((g_rx_head - g_rx_tail) & (kRxBuffer - 1)); }

uint8_t read() {
  const uint8_t t = g_rx_tail;
  const uint8_t c = g_rx[t];
  g_rx_tail = (uint8_t)((t + 1) & (kRxBuffer - 1));
  return c;
}

void write(uint8_t c) {
  const uint8_t h = g_tx_head;
  const uint8_t next = (uint8_t)((h + 1) & (kTxBuffer - 1));
  while (next == g_tx_tail) {
    // Full. With interrupts off (never in this firmware, but then the UDRE interrupt could not
    // drain it) send a byte by polling instead of waiting for ever.
    if (!(SREG & _BV(SREG_I)) && (UCSR0A & _BV(UDRE0))) sendNext();
  }
  g_tx[h] = c;
  g_tx_head = next;
  // UCSR0B is outside the sbi range: a read-modify-write the UDRE interrupt must not split (it
  // could send this byte and clear UDRIE0 in between, and the write-back would then re-enable
  // it on an empty ring).
  const uint8_t sreg = SREG;
  cli();
  UCSR0B |= _BV(UDRIE0);
  SREG = sreg;
}

void write(const char* s) {
  while (*s) write((uint8_t)*s++);
}

}  // namespace uart
}  // namespace bm

// A byte with a parity error is dropped (8N1 never has one; HardwareSerial does the same); a byte
// arriving at a full ring is dropped too.
ISR(USART_RX_vect) {
  const bool parity_error = (UCSR0A & _BV(UPE0)) != 0;
  const uint8_t c = UDR0;
  if (parity_error) return;
  const uint8_t h = bm::uart::g_rx_head;
  const uint8_t next = (uint8_t)((h + 1) & (bm::uart::kRxBuffer - 1));
  if (next == bm::uart::g_rx_tail) return;
  bm::uart::g_rx[h] = c;
  bm::uart::g_rx_head = next;
}

ISR(USART_UDRE_vect) { bm::uart::sendNext(); }
