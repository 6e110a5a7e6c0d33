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
         m.deadband_mcounts >= 0 && m.deadband_mcounts <= kMotorDeadbandMaxMcounts && m.tau_ms >= kMotorTauMinMs &&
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

// The record is little-endian, as both the AVR and the hosts that run bm_core are: the fields are
// copied as they lie in memory (byte loops cost 60 bytes of flash more).
#if __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "motor_record.cpp copies little-endian fields"
#endif

void encodeMotorRecord(const MotorModel& m, uint8_t out[kMotorRecordSize]) {
  out[0] = 'B';
  out[1] = 'M';
  out[2] = 'T';
  out[3] = kMotorRecordVersion;
  memcpy(out + 4, &m.gain_umps_per_count, 4);
  memcpy(out + 8, &m.deadband_mcounts, 4);
  memcpy(out + 12, &m.tau_ms, 2);
  out[14] = crc8(out, kMotorRecordSize - 1);
}

RecordStatus decodeMotorRecord(const uint8_t in[kMotorRecordSize], MotorModel* m) {
  if (in[0] != 'B' || in[1] != 'M' || in[2] != 'T') return RECORD_NONE;
  // A later firmware's layout is not guessed at: the defaults are safe, a misread model is not.
  const bool v1 = in[3] == 1;
  const uint8_t size = v1 ? kMotorRecordV1Size : kMotorRecordSize;
  if ((!v1 && in[3] != kMotorRecordVersion) || crc8(in, size - 1) != in[size - 1]) return RECORD_BAD;
  MotorModel t;
  memcpy(&t.gain_umps_per_count, in + 4, 4);
  memcpy(&t.deadband_mcounts, in + 8, 4);
  if (v1) t.deadband_mcounts = in[8] * 1000L;
  memcpy(&t.tau_ms, in + size - 3, 2);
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
