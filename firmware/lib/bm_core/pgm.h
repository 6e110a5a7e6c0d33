// Constant strings and tables in flash on AVR (RAM is 2 KB there), plain memory on the host.
// Only avr-libc's <avr/pgmspace.h> is used, never an Arduino header.
#ifndef BM_PGM_H
#define BM_PGM_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#if defined(__AVR__)
#include <avr/pgmspace.h>
#define BM_PROGMEM PROGMEM
#define BM_PSTR(s) PSTR(s)
namespace bm {
inline char pgmChar(const char* p) { return (char)pgm_read_byte(p); }
inline uint8_t pgmByte(const uint8_t* p) { return pgm_read_byte(p); }
inline int32_t pgmInt32(const int32_t* p) { return (int32_t)pgm_read_dword(p); }
inline const char* pgmPtr(const char* const* p) { return (const char*)pgm_read_word(p); }
// Case-sensitive compare of a RAM string with a flash string.
inline int pgmStrcmp(const char* ram, const char* flash) { return strcmp_P(ram, flash); }
inline void pgmCopy(void* dst, const void* flash, size_t n) { memcpy_P(dst, flash, n); }
}  // namespace bm
#else
#define BM_PROGMEM
#define BM_PSTR(s) (s)
namespace bm {
inline char pgmChar(const char* p) { return *p; }
inline uint8_t pgmByte(const uint8_t* p) { return *p; }
inline int32_t pgmInt32(const int32_t* p) { return *p; }
inline const char* pgmPtr(const char* const* p) { return *p; }
inline int pgmStrcmp(const char* ram, const char* flash) { return strcmp(ram, flash); }
inline void pgmCopy(void* dst, const void* src, size_t n) { memcpy(dst, src, n); }
}  // namespace bm
#endif

// Separator of the entries of a packed string table: {"first" BM_NEXT "second" BM_NEXT ...}.
#define BM_NEXT "\0"

namespace bm {
// The n-th string of a flash table packed as "first\0second\0...": variable-length entries cost
// no padding (fixed-width tables wasted ~300 bytes of flash). Callers keep n inside the table.
const char* pgmNth(const char* packed, uint8_t n);
}  // namespace bm

#endif  // BM_PGM_H
