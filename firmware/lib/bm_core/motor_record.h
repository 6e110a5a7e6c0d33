// The motor model learned by TUNE, kept in non-volatile memory (the ATmega328P's EEPROM on the
// board): encode, decode and verify a small versioned record with a checksum against an abstract
// byte store. Hardware-free: the glue implements ByteStore with avr/eeprom.h, the tests with RAM.
//
// Layout at kMotorRecordAddr (little-endian, kMotorRecordSize bytes), version 2:
//   0  'B' 'M' 'T'   magic (an erased EEPROM reads 0xFF: no record)
//   3  version       kMotorRecordVersion
//   4  gain          uint32, um/s per duty count (MotorModel::gain_umps_per_count)
//   8  deadband      uint32, thousandths of a duty count (MotorModel::deadband_mcounts)
//  12  tau           uint16, ms
//  14  crc8          CRC-8 (polynomial 0x31, init 0xFF) of bytes 0..13
// Version 1 (firmware 0.3.0, before the fractional dead band of 0.3.1) is still read: the same up to byte 7,
// then deadband uint8 in whole counts (8), tau (9), crc8 of bytes 0..10 (11).
#ifndef BM_MOTOR_RECORD_H
#define BM_MOTOR_RECORD_H

#include <stdint.h>

#include "motor_model.h"

namespace bm {

// Non-volatile bytes. Writes may be slow (3.4 ms per byte on the AVR); a write of an unchanged
// byte should be skipped by the implementation (EEPROM wear).
class ByteStore {
 public:
  virtual uint8_t storeRead(uint16_t addr) = 0;
  virtual void storeWrite(uint16_t addr, uint8_t value) = 0;

 protected:
  ~ByteStore() {}
};

static const uint16_t kMotorRecordAddr = 0;
static const uint8_t kMotorRecordSize = 15;
static const uint8_t kMotorRecordVersion = 2;
static const uint8_t kMotorRecordV1Size = 12;

// A record's values must lie within motor_model.h's limits (the GET/SET keys' ranges too).
bool motorModelValid(const MotorModel& m);

enum RecordStatus {
  RECORD_NONE = 0,  // no magic: never tuned (or erased)
  RECORD_OK,        // magic, known version, checksum and values right
  RECORD_BAD        // magic, but an unknown version, a wrong checksum or values out of range
                    // (versions 1 and 2 are known)
};
const char* recordStatusName(RecordStatus s);  // "NONE", "OK", "BAD"; flash string on AVR

uint8_t crc8(const uint8_t* data, uint8_t len);
void encodeMotorRecord(const MotorModel& m, uint8_t out[kMotorRecordSize]);
// RECORD_OK fills *m; otherwise *m is left alone.
RecordStatus decodeMotorRecord(const uint8_t in[kMotorRecordSize], MotorModel* m);
RecordStatus loadMotorRecord(ByteStore& store, MotorModel* m);
void saveMotorRecord(ByteStore& store, const MotorModel& m);

}  // namespace bm

#endif  // BM_MOTOR_RECORD_H
