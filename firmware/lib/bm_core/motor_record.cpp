#include "motor_record.h"

#include <string.h>

#include "pgm.h"

namespace bm {

namespace {

const char kStatusNames[] BM_PROGMEM = {"NONE" BM_NEXT "OK" BM_NEXT "BAD"};

}  // namespace

const char* recordStatusName(RecordStatus s) {
  if ((unsigned)s > (unsigned)RECORD_BAD) s = RECORD_BAD;
  return pgmNth(kStatusNames, (uint8_t)s);
}

bool motorModelValid(const MotorModel& m) {
  return m.gain_umps_per_count >= kMotorGainMinUmpsPerCount &&
         m.gain_umps_per_count <= kMotorGainMaxUmpsPerCount &&
         m.deadband_counts <= kMotorDeadbandMaxCounts && m.tau_ms >= kMotorTauMinMs &&
         m.tau_ms <= kMotorTauMaxMs;
}

uint8_t crc8(const uint8_t* data, uint8_t len) {
  uint8_t crc = 0xFF;
  while (len--) {
    crc ^= *data++;
    for (uint8_t b = 0; b < 8; ++b) crc = (uint8_t)((crc << 1) ^ ((crc & 0x80) ? 0x31 : 0));
  }
  return crc;
}

// Bytes 4..10 are gain (4), deadband (1), tau (2), little-endian: one 56-bit number.
void encodeMotorRecord(const MotorModel& m, uint8_t out[kMotorRecordSize]) {
  out[0] = 'B';
  out[1] = 'M';
  out[2] = 'T';
  out[3] = kMotorRecordVersion;
  uint32_t v = (uint32_t)m.gain_umps_per_count;
  for (uint8_t i = 4; i < 8; ++i, v >>= 8) out[i] = (uint8_t)v;
  out[8] = m.deadband_counts;
  out[9] = (uint8_t)m.tau_ms;
  out[10] = (uint8_t)(m.tau_ms >> 8);
  out[11] = crc8(out, kMotorRecordSize - 1);
}

RecordStatus decodeMotorRecord(const uint8_t in[kMotorRecordSize], MotorModel* m) {
  if (in[0] != 'B' || in[1] != 'M' || in[2] != 'T') return RECORD_NONE;
  // A later firmware's layout is not guessed at: the defaults are safe, a misread model is not.
  if (in[3] != kMotorRecordVersion || crc8(in, kMotorRecordSize - 1) != in[kMotorRecordSize - 1])
    return RECORD_BAD;
  MotorModel t;
  uint32_t v = 0;
  for (uint8_t i = 8; i > 4; --i) v = (v << 8) | in[i - 1];
  t.gain_umps_per_count = (int32_t)v;
  t.deadband_counts = in[8];
  t.tau_ms = (uint16_t)(in[9] | (uint16_t)in[10] << 8);
  if (!motorModelValid(t)) return RECORD_BAD;
  *m = t;
  return RECORD_OK;
}

RecordStatus loadMotorRecord(ByteStore& store, MotorModel* m) {
  uint8_t buf[kMotorRecordSize];
  for (uint8_t i = 0; i < kMotorRecordSize; ++i) buf[i] = store.storeRead((uint16_t)(kMotorRecordAddr + i));
  return decodeMotorRecord(buf, m);
}

void saveMotorRecord(ByteStore& store, const MotorModel& m) {
  uint8_t buf[kMotorRecordSize];
  encodeMotorRecord(m, buf);
  // The magic goes last: a write cut short by a reset leaves a bad checksum (BAD), never a
  // plausible record with half-new values.
  for (uint8_t i = kMotorRecordSize; i > 0; --i) store.storeWrite((uint16_t)(kMotorRecordAddr + i - 1), buf[i - 1]);
}

}  // namespace bm
