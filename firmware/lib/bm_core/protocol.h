// Serial protocol building blocks (docs/protocol.md is the contract): bounded line assembler,
// checksum, request tokenizer, command table, fixed-point number parsing and formatting, and a
// bounded line writer for replies, telemetry and events.
#ifndef BM_PROTOCOL_H
#define BM_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#include "config.h"

namespace bm {

// Error codes on the wire: ERR,<code>,<text>. Never renumber; add new codes at the end.
enum ErrorCode {
  ERR_NONE = 0,
  ERR_UNKNOWN_COMMAND = 1,
  ERR_ARG_COUNT = 2,
  ERR_BAD_NUMBER = 3,
  ERR_OUT_OF_RANGE = 4,
  ERR_LINE_TOO_LONG = 5,
  ERR_BAD_CHECKSUM = 6,
  ERR_BUSY = 7,
  ERR_BAD_STATE = 8,
  ERR_UNKNOWN_KEY = 9,
  ERR_FAULT = 10,
  ERR_BAD_ARGUMENT = 11,
  ERR_BAD_CHARACTER = 12,
  ERR_INPUT_LOST = 13,
  ERR_CODE_COUNT
};
const char* errorText(ErrorCode code);  // flash string on AVR

enum Command {
  CMD_NONE = 0,
  CMD_PING,
  CMD_VER,
  CMD_SPEED,
  CMD_DIR,
  CMD_DELAY,
  CMD_FOCUS,
  CMD_PULSE,
  CMD_ARM,
  CMD_FIRE,
  CMD_ABORT,
  CMD_STOP,
  CMD_HALT,
  CMD_CLEAR,
  CMD_STATUS,
  CMD_GET,
  CMD_SET,
  CMD_TUNE,    // protocol 3: identify the motor (motor_tune.h)
  CMD_LEGACY,  // the paper's 4-field CSV line delay_ms,vref,pulse_rate,target_speed
  CMD_COUNT
};
// Canonical upper-case name as echoed in OK replies ("CSV" for CMD_LEGACY).
const char* commandName(Command c);  // flash string on AVR
// Case-insensitive lookup; CMD_NONE if unknown.
Command lookupCommand(const char* name);

// XOR of all bytes of s[0..len), NMEA style.
uint8_t checksum(const char* s, size_t len);

// Collects bytes into lines. '\r', '\n' and "\r\n" each end a line (PuTTY and the Arduino
// monitor's "CR" setting send a bare '\r'). A line longer than LINE_MAX is
// discarded up to its '\n' and reported once as TOO_LONG; a byte outside printable ASCII
// (0x20..0x7E, or TAB) makes the line BAD_CHAR. The buffer never overflows. markLost() says
// bytes were dropped before they got here (the glue's receive buffer was full): the line in
// progress, or the next one if none is, ends as LOST, whatever it holds.
class LineAssembler {
 public:
  enum Result { NONE, LINE, EMPTY, TOO_LONG, BAD_CHAR, LOST };
  LineAssembler();
  Result push(char c);
  // The completed line (valid after LINE until the next push), NUL-terminated, writable.
  char* line() { return buf_; }
  uint8_t length() const { return len_; }
  void clear();
  void markLost();
  // No line in progress: the last one is complete (or none came yet) and no byte of the next.
  bool idle() const { return done_ || (len_ == 0 && !overflow_ && !bad_char_ && !lost_); }
  // A line known to be torn is still waiting for its end.
  bool tornPending() const { return lost_ && !done_; }

 private:
  char buf_[LINE_MAX + 1];
  uint8_t len_;
  bool overflow_;
  bool bad_char_;
  bool lost_;
  bool done_;  // a line was completed; the next byte starts a new one
  bool after_cr_;  // the last byte was '\r': a '\n' now completes the same line end
};

static const uint8_t kMaxFields = 8;

struct Request {
  char* field[kMaxFields];  // trimmed fields; field[0] is the command name
  uint8_t count;
  bool checksummed;         // the line carried a *XX suffix (or tried to)
};

// Splits a complete line in place. Verifies and strips an optional "*XX" checksum (XOR of the
// bytes before '*', two hex digits, either case). Returns ERR_NONE, ERR_BAD_CHECKSUM or
// ERR_ARG_COUNT (more than kMaxFields fields). out->checksummed is set even on error.
ErrorCode parseRequest(char* line, Request* out);

// Parses an optionally signed decimal ("12", "-0.5", ".25", "3.") into value * 10^decimals,
// rounding extra fraction digits half away from zero. No exponent, no spaces inside.
// ERR_BAD_NUMBER for malformed text, ERR_OUT_OF_RANGE if the scaled value does not fit int32.
ErrorCode parseFixed(const char* s, uint8_t decimals, int32_t* out);
// Writes value / 10^decimals with exactly `decimals` fraction digits ("-1.050"). Returns the
// length; buf needs 13 bytes.
uint8_t formatFixed(char* buf, int32_t value, uint8_t decimals);
// ASCII case-insensitive equality.
bool equalsIgnoreCase(const char* a, const char* b);

// Bounded builder for one outgoing line. Text past REPLY_MAX is dropped (the line stays
// well-formed up to that point); finish() appends "*XX" when asked.
class LineWriter {
 public:
  LineWriter() { clear(); }
  void clear();
  LineWriter& put(const char* s);       // RAM string
  LineWriter& putP(const char* flash);  // flash string on AVR
  LineWriter& putChar(char c);
  LineWriter& field(const char* s) { return putChar(',').put(s); }
  LineWriter& fieldP(const char* flash) { return putChar(',').putP(flash); }
  LineWriter& fieldInt(int32_t v) { return fieldFixed(v, 0); }
  LineWriter& fieldUint(uint32_t v);
  LineWriter& fieldFixed(int32_t v, uint8_t decimals);
  const char* finish(bool with_checksum);
  const char* c_str() const { return buf_; }
  uint8_t length() const { return len_; }

 private:
  char buf_[REPLY_MAX + 4];
  uint8_t len_;
  bool sealed_;  // finish() appended a checksum: nothing more may be added
};

}  // namespace bm

#endif  // BM_PROTOCOL_H
