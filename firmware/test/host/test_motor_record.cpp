// The TUNE record in EEPROM: round trip, erased store, every single-byte corruption, an unknown
// version, out-of-range values and a write cut short.
#include "motor_record.h"

#include <gtest/gtest.h>

#include <string.h>

#include <vector>

using namespace bm;

namespace {

struct RamStore : ByteStore {
  std::vector<uint8_t> bytes = std::vector<uint8_t>(1024, 0xFF);
  int writes = 0;
  int fail_after = -1;  // writes that land before a simulated reset (-1: all)
  uint8_t storeRead(uint16_t a) override { return bytes.at(a); }
  void storeWrite(uint16_t a, uint8_t v) override {
    if (fail_after >= 0 && writes >= fail_after) return;
    bytes.at(a) = v;
    ++writes;
  }
};

MotorModel sample() {
  MotorModel m;
  m.gain_umps_per_count = 15234;
  m.deadband_mcounts = 12345;
  m.tau_ms = 812;
  return m;
}

}  // namespace

TEST(MotorRecord, Crc8IsTheMaximPolynomialWithInitFF) {
  // CRC-8/NRSC-5 (poly 0x31, init 0xFF, no reflection): check value of "123456789" is 0xF7.
  const char* s = "123456789";
  EXPECT_EQ(crc8((const uint8_t*)s, 9), 0xF7);
}

TEST(MotorRecord, RoundTripsThroughAStore) {
  RamStore st;
  saveMotorRecord(st, sample());
  EXPECT_EQ(st.writes, kMotorRecordSize);
  MotorModel m = {0, 0, 0};
  ASSERT_EQ(loadMotorRecord(st, &m), RECORD_OK);
  EXPECT_EQ(m.gain_umps_per_count, 15234);
  EXPECT_EQ(m.deadband_mcounts, 12345);
  EXPECT_EQ(m.tau_ms, 812);
  // Nothing outside the record is touched.
  for (size_t i = kMotorRecordSize; i < st.bytes.size(); ++i) ASSERT_EQ(st.bytes[i], 0xFF) << i;
}

TEST(MotorRecord, LayoutIsTheDocumentedOne) {
  uint8_t b[kMotorRecordSize];
  encodeMotorRecord(sample(), b);
  EXPECT_EQ(memcmp(b, "BMT", 3), 0);
  EXPECT_EQ(b[3], kMotorRecordVersion);
  EXPECT_EQ(b[4] | b[5] << 8 | b[6] << 16 | b[7] << 24, 15234);
  EXPECT_EQ(b[8] | b[9] << 8 | b[10] << 16 | b[11] << 24, 12345);
  EXPECT_EQ(b[12] | b[13] << 8, 812);
  EXPECT_EQ(b[14], crc8(b, 14));
}

// A version-1 record (whole-count dead band, 12 bytes) written by the firmware before the
// fractional dead band still loads; its bytes beyond the record do not matter.
TEST(MotorRecord, AVersion1RecordStillReads) {
  uint8_t b[kMotorRecordSize] = {'B', 'M', 'T', 1, 0x82, 0x3B, 0, 0, 12, 0x2C, 0x03, 0, 0xAA, 0x55, 0x11};
  b[11] = crc8(b, 11);
  MotorModel m = {0, 0, 0};
  ASSERT_EQ(decodeMotorRecord(b, &m), RECORD_OK);
  EXPECT_EQ(m.gain_umps_per_count, 15234);
  EXPECT_EQ(m.deadband_mcounts, 12000);
  EXPECT_EQ(m.tau_ms, 812);
  b[9] ^= 1;  // its own checksum still guards it
  EXPECT_EQ(decodeMotorRecord(b, &m), RECORD_BAD);
  EXPECT_EQ(m.tau_ms, 812);
}

TEST(MotorRecord, AnErasedStoreHasNoRecordAndLeavesTheModelAlone) {
  RamStore st;
  MotorModel m = sample();
  EXPECT_EQ(loadMotorRecord(st, &m), RECORD_NONE);
  EXPECT_EQ(m.gain_umps_per_count, 15234);
  st.bytes.assign(st.bytes.size(), 0x00);  // zeroed, not erased: still no magic
  EXPECT_EQ(loadMotorRecord(st, &m), RECORD_NONE);
}

TEST(MotorRecord, EverySingleBitFlipAfterTheMagicIsBad) {
  uint8_t good[kMotorRecordSize];
  encodeMotorRecord(sample(), good);
  for (uint8_t i = 3; i < kMotorRecordSize; ++i) {
    for (uint8_t bit = 0; bit < 8; ++bit) {
      uint8_t b[kMotorRecordSize];
      memcpy(b, good, sizeof(b));
      b[i] ^= (uint8_t)(1u << bit);
      MotorModel m = {1, 2, 3};
      EXPECT_EQ(decodeMotorRecord(b, &m), RECORD_BAD) << "byte " << (int)i << " bit " << (int)bit;
      EXPECT_EQ(m.gain_umps_per_count, 1) << "a bad record must not change the model";
    }
  }
}

TEST(MotorRecord, ADamagedMagicIsNoRecord) {
  uint8_t b[kMotorRecordSize];
  encodeMotorRecord(sample(), b);
  b[1] = 'X';
  MotorModel m;
  EXPECT_EQ(decodeMotorRecord(b, &m), RECORD_NONE);
}

TEST(MotorRecord, AnotherVersionIsBadEvenWithARightChecksum) {
  uint8_t b[kMotorRecordSize];
  encodeMotorRecord(sample(), b);
  for (uint8_t version : {0, 3, 255}) {
    b[3] = version;
    b[14] = crc8(b, 14);
    MotorModel m;
    EXPECT_EQ(decodeMotorRecord(b, &m), RECORD_BAD) << (int)version;
  }
  b[3] = kMotorRecordVersion + 1;
  b[14] = crc8(b, 14);
  MotorModel m;
  EXPECT_EQ(decodeMotorRecord(b, &m), RECORD_BAD);
}

TEST(MotorRecord, OutOfRangeValuesWithARightChecksumAreBad) {
  MotorModel cases[] = {{kMotorGainMinUmpsPerCount - 1, 10, 500},
                        {kMotorGainMaxUmpsPerCount + 1, 10, 500},
                        {15000, kMotorDeadbandMaxMcounts + 1, 500}, {15000, -1, 500}, {15000, 10, kMotorTauMinMs - 1},
                        {15000, 10, kMotorTauMaxMs + 1}, {-5, 10, 500}};
  for (const MotorModel& c : cases) {
    uint8_t b[kMotorRecordSize];
    encodeMotorRecord(c, b);
    MotorModel m;
    EXPECT_EQ(decodeMotorRecord(b, &m), RECORD_BAD) << c.gain_umps_per_count << " " << c.deadband_mcounts << " " << c.tau_ms;
  }
  MotorModel edge = {kMotorGainMaxUmpsPerCount, kMotorDeadbandMaxMcounts, kMotorTauMaxMs};
  uint8_t b[kMotorRecordSize];
  encodeMotorRecord(edge, b);
  MotorModel m;
  EXPECT_EQ(decodeMotorRecord(b, &m), RECORD_OK);
}

TEST(MotorRecord, AWriteCutShortNeverReadsAsAPlausibleRecord) {
  MotorModel old_m = {9000, 30000, 1500};
  // Cut before the first write the old record stands, as it should; after any later one, neither.
  for (int cut = 1; cut < kMotorRecordSize; ++cut) {
    RamStore st;
    saveMotorRecord(st, old_m);
    st.writes = 0;
    st.fail_after = cut;
    saveMotorRecord(st, sample());
    MotorModel m = {0, 0, 0};
    RecordStatus s = loadMotorRecord(st, &m);
    // Written from the end: the magic and version (the same in both) go last, so a cut record
    // is either bad or, once everything that differs is written, the whole new one.
    if (s == RECORD_OK) {
      EXPECT_GE(cut, 10) << "cut after " << cut << " writes";
      EXPECT_EQ(m.gain_umps_per_count, sample().gain_umps_per_count);
      EXPECT_EQ(m.tau_ms, sample().tau_ms);
    } else {
      EXPECT_EQ(s, RECORD_BAD) << "cut after " << cut << " writes";
    }
  }
  RamStore fresh;
  fresh.fail_after = kMotorRecordSize - 1;  // everything but the magic's first byte
  saveMotorRecord(fresh, sample());
  MotorModel m;
  EXPECT_EQ(loadMotorRecord(fresh, &m), RECORD_NONE);
}

TEST(MotorRecord, StatusNames) {
  EXPECT_STREQ(recordStatusName(RECORD_NONE), "NONE");
  EXPECT_STREQ(recordStatusName(RECORD_OK), "OK");
  EXPECT_STREQ(recordStatusName(RECORD_BAD), "BAD");
}
