#include "protocol.h"

#include <string.h>

#include "pgm.h"

namespace bm {

namespace {

// Fixed-width name tables keep every string in flash on AVR without one symbol per string.
const char kErrorTexts[] BM_PROGMEM = {
    "ok" BM_NEXT "unknown command" BM_NEXT "bad argument count" BM_NEXT
    "bad number" BM_NEXT "out of range" BM_NEXT "line too long" BM_NEXT
    "bad checksum" BM_NEXT "busy" BM_NEXT "invalid state" BM_NEXT
    "unknown key" BM_NEXT "fault latched" BM_NEXT "bad argument" BM_NEXT
    "bad character" BM_NEXT "input lost"};

const char kCommandNames[] BM_PROGMEM = {
    "" BM_NEXT "PING" BM_NEXT "VER" BM_NEXT "SPEED" BM_NEXT "DIR" BM_NEXT "DELAY" BM_NEXT "FOCUS" BM_NEXT "PULSE" BM_NEXT "ARM" BM_NEXT
    "FIRE" BM_NEXT "ABORT" BM_NEXT "STOP" BM_NEXT "HALT" BM_NEXT "CLEAR" BM_NEXT "STATUS" BM_NEXT "GET" BM_NEXT "SET" BM_NEXT "TUNE" BM_NEXT "CSV"};
const uint8_t kCommandNameMax = 6;

char upper(char c) { return (c >= 'a' && c <= 'z') ? (char)(c - 'a' + 'A') : c; }

bool isSpace(char c) { return c == ' ' || c == '\t'; }

int hexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  c = upper(c);
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

char* trim(char* s) {
  while (isSpace(*s)) ++s;
  size_t n = strlen(s);
  while (n > 0 && isSpace(s[n - 1])) s[--n] = '\0';
  return s;
}

const char kHex[] = "0123456789ABCDEF";

}  // namespace

const char* pgmNth(const char* packed, uint8_t n) {
  for (; n > 0; --n) {
    while (pgmChar(packed) != '\0') ++packed;
    ++packed;
  }
  return packed;
}

const char* errorText(ErrorCode code) {
  if ((unsigned)code >= (unsigned)ERR_CODE_COUNT) code = ERR_NONE;
  return pgmNth(kErrorTexts, (uint8_t)code);
}

const char* commandName(Command c) {
  if ((unsigned)c >= (unsigned)CMD_COUNT) c = CMD_NONE;
  return pgmNth(kCommandNames, (uint8_t)c);
}

bool equalsIgnoreCase(const char* a, const char* b) {
  while (*a && *b) {
    if (upper(*a) != upper(*b)) return false;
    ++a;
    ++b;
  }
  return *a == *b;
}

Command lookupCommand(const char* name) {
  char canon[kCommandNameMax + 1];
  size_t n = strlen(name);
  if (n == 0 || n >= sizeof(canon)) return CMD_NONE;
  for (size_t i = 0; i <= n; ++i) canon[i] = upper(name[i]);
  // CMD_LEGACY is recognised by shape (a number first), not by the name "CSV".
  for (uint8_t c = CMD_PING; c < CMD_LEGACY; ++c) {
    if (pgmStrcmp(canon, commandName((Command)c)) == 0) return (Command)c;
  }
  return CMD_NONE;
}

uint8_t checksum(const char* s, size_t len) {
  uint8_t x = 0;
  for (size_t i = 0; i < len; ++i) x ^= (uint8_t)s[i];
  return x;
}

// ---- LineAssembler ------------------------------------------------------------------------

LineAssembler::LineAssembler() { clear(); }

void LineAssembler::clear() {
  len_ = 0;
  buf_[0] = '\0';
  overflow_ = false;
  bad_char_ = false;
  lost_ = false;
  done_ = false;
  after_cr_ = false;
}

void LineAssembler::markLost() {
  if (done_) {  // the gap comes after a finished line: the next one is the torn one
    const bool cr = after_cr_;  // (a '\n' completing that line's "\r\n" still ends nothing)
    clear();
    after_cr_ = cr;
  }
  lost_ = true;
}

LineAssembler::Result LineAssembler::push(char c) {
  // "\r\n" is one line end: the '\n' right after a '\r' ends nothing. It does not start the
  // next line either, so the previous one stays readable.
  if (after_cr_ && c == '\n') {
    after_cr_ = false;
    return NONE;
  }
  // The previous line stays readable until the first byte of the next one arrives.
  if (done_) clear();
  after_cr_ = c == '\r';
  if (c == '\r' || c == '\n') {
    Result r = LINE;
    if (lost_) {
      r = LOST;
    } else if (overflow_) {
      r = TOO_LONG;
    } else if (bad_char_) {
      r = BAD_CHAR;
    } else {
      const char* p = buf_;
      while (isSpace(*p)) ++p;
      if (*p == '\0') r = EMPTY;
    }
    done_ = true;
    return r;
  }
  if (overflow_) return NONE;
  if (len_ >= LINE_MAX) {
    overflow_ = true;
    len_ = 0;
    buf_[0] = '\0';
    return NONE;
  }
  uint8_t u = (uint8_t)c;
  if (!((u >= 0x20 && u <= 0x7E) || c == '\t')) {
    bad_char_ = true;
    c = '?';  // keep the buffer printable and NUL-free
  }
  buf_[len_++] = c;
  buf_[len_] = '\0';
  return NONE;
}

// ---- Request parsing ------------------------------------------------------------------------

ErrorCode parseRequest(char* line, Request* out) {
  out->count = 0;
  out->checksummed = false;
  char* star = strchr(line, '*');
  if (star) {
    out->checksummed = true;
    size_t body = (size_t)(star - line);
    // Spaces may follow the two digits, not precede them ("PING* 10" is malformed).
    char* hex = star + 1;
    size_t n = strlen(hex);
    while (n > 0 && isSpace(hex[n - 1])) hex[--n] = '\0';
    if (n != 2) return ERR_BAD_CHECKSUM;
    int hi = hexValue(hex[0]);
    int lo = hexValue(hex[1]);
    if (hi < 0 || lo < 0) return ERR_BAD_CHECKSUM;
    if ((uint8_t)(hi * 16 + lo) != checksum(line, body)) return ERR_BAD_CHECKSUM;
    *star = '\0';
  }
  char* p = line;
  for (;;) {
    char* comma = strchr(p, ',');
    if (comma) *comma = '\0';
    if (out->count >= kMaxFields) return ERR_ARG_COUNT;
    out->field[out->count++] = trim(p);
    if (!comma) break;
    p = comma + 1;
  }
  return ERR_NONE;
}

// ---- Numbers --------------------------------------------------------------------------------

ErrorCode parseFixed(const char* s, uint8_t decimals, int32_t* out) {
  const bool neg = *s == '-';
  if (neg || *s == '+') ++s;
  // The magnitude in uint32 with an explicit overflow limit (no 64-bit math on AVR), without a
  // division per digit (AVR has no hardware divider); one loop for the digits on both sides of
  // the point and the zeros that pad the fraction to `decimals` (two copies cost 90 bytes).
  uint32_t mag = 0;
  bool any_digit = false, overflow = false, point = false, round_up = false;
  uint8_t frac = 0;
  for (;; ++s) {
    uint8_t d = (uint8_t)(*s - '0');
    if (*s == '.' && !point) {
      point = true;
      continue;
    }
    if (d > 9) {
      if (!any_digit || *s != '\0') return ERR_BAD_NUMBER;
      if (frac >= decimals) break;
      point = true;
      d = 0;  // a zero pads the fraction; s stays on the terminator
      --s;
    } else {
      any_digit = true;
    }
    if (point && frac >= decimals) {
      // The first digit beyond the key's decimals rounds, the rest are dropped.
      if (frac++ == decimals) round_up = d >= 5;
      continue;
    }
    if (point) ++frac;
    if (mag > 214748364UL || (mag == 214748364UL && d > 7u)) overflow = true;
    mag = mag * 10u + d;
  }
  if (round_up) {
    if (mag >= 2147483647UL) overflow = true;
    ++mag;
  }
  if (overflow) return ERR_OUT_OF_RANGE;
  *out = neg ? -(int32_t)mag : (int32_t)mag;
  return ERR_NONE;
}

uint8_t formatFixed(char* buf, int32_t value, uint8_t decimals) {
  char tmp[12];
  uint8_t n = 0;
  bool neg = value < 0;
  uint32_t mag = neg ? (uint32_t)(-(value + 1)) + 1u : (uint32_t)value;
  do {
    tmp[n++] = (char)('0' + mag % 10);
    mag /= 10;
  } while (mag != 0 || n <= decimals);
  uint8_t len = 0;
  if (neg) buf[len++] = '-';
  while (n > 0) {
    buf[len++] = tmp[--n];
    if (n == decimals && decimals > 0) buf[len++] = '.';
  }
  buf[len] = '\0';
  return len;
}

// ---- LineWriter -----------------------------------------------------------------------------

void LineWriter::clear() {
  len_ = 0;
  sealed_ = false;
  buf_[0] = '\0';
}

LineWriter& LineWriter::putChar(char c) {
  if (!sealed_ && len_ < REPLY_MAX) {
    buf_[len_++] = c;
    buf_[len_] = '\0';
  }
  return *this;
}

LineWriter& LineWriter::put(const char* s) {
  while (*s) putChar(*s++);
  return *this;
}

LineWriter& LineWriter::putP(const char* flash) {
  for (;;) {
    char c = pgmChar(flash++);
    if (c == '\0') break;
    putChar(c);
  }
  return *this;
}

LineWriter& LineWriter::fieldUint(uint32_t v) {
  char tmp[11];
  uint8_t n = 0;
  do {
    tmp[n++] = (char)('0' + v % 10);
    v /= 10;
  } while (v != 0);
  putChar(',');
  while (n > 0) putChar(tmp[--n]);
  return *this;
}

LineWriter& LineWriter::fieldFixed(int32_t v, uint8_t decimals) {
  char tmp[14];
  formatFixed(tmp, v, decimals);
  return field(tmp);
}

const char* LineWriter::finish(bool with_checksum) {
  if (with_checksum && !sealed_) {
    sealed_ = true;
    // The checksum suffix may use the 3 bytes reserved beyond REPLY_MAX.
    uint8_t x = checksum(buf_, len_);
    buf_[len_++] = '*';
    buf_[len_++] = kHex[x >> 4];
    buf_[len_++] = kHex[x & 0x0F];
    buf_[len_] = '\0';
  }
  return buf_;
}

}  // namespace bm
