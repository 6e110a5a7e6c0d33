#include "settings.h"

#include <gtest/gtest.h>

#include "defaults.h"

using namespace bm;

TEST(Settings, DefaultsMatchDefaultsHeader) {
  Settings s;
  EXPECT_EQ(s.get(KEY_TOL), 10) << "paper tolerance 0.01 m/s";
  EXPECT_EQ(s.get(KEY_WDOG), 2000);
  EXPECT_EQ(s.get(KEY_TEL), DEFAULT_TELEMETRY_MS);
  EXPECT_EQ(s.get(KEY_PULSE), DEFAULT_PULSE_MS * 1000);
  EXPECT_EQ(s.get(KEY_SPEED), 0);
}

TEST(Settings, EveryDefaultIsInsideItsOwnRange) {
  for (int k = 0; k < KEY_COUNT; ++k) {
    SettingInfo i;
    Settings::info((SettingKey)k, &i);
    EXPECT_EQ(Settings::check((SettingKey)k, i.def), ERR_NONE) << i.name;
    EXPECT_LE(i.min, i.max) << i.name;
  }
}

TEST(Settings, NamesAreUniqueAndFoundCaseInsensitively) {
  for (int k = 0; k < KEY_COUNT; ++k) {
    SettingInfo i;
    Settings::info((SettingKey)k, &i);
    EXPECT_EQ(Settings::lookup(i.name), (SettingKey)k) << i.name;
    std::string upper(i.name);
    for (char& c : upper) c = (char)toupper(c);
    EXPECT_EQ(Settings::lookup(upper.c_str()), (SettingKey)k) << upper;
  }
  EXPECT_EQ(Settings::lookup("nope"), KEY_COUNT);
}

TEST(Settings, ParseUsesTheKeyScale) {
  Settings s;
  EXPECT_EQ(s.parseAndSet(KEY_DELAY, "12.5"), ERR_NONE);
  EXPECT_EQ(s.get(KEY_DELAY), 12500) << "delay_ms is stored in microseconds";
  EXPECT_EQ(s.parseAndSet(KEY_TOL, "0.02"), ERR_NONE);
  EXPECT_EQ(s.get(KEY_TOL), 20);
  EXPECT_EQ(s.parseAndSet(KEY_STABLE_TO, "3600000"), ERR_NONE) << "integer keys beyond milli range";
  EXPECT_EQ(s.get(KEY_STABLE_TO), 3600000);
}

TEST(Settings, IntegerKeysRefuseFractions) {
  Settings s;
  EXPECT_EQ(s.parseAndSet(KEY_HOLD_N, "2.5"), ERR_BAD_NUMBER);
  EXPECT_EQ(s.parseAndSet(KEY_HOLD_N, "3.0"), ERR_NONE);
  EXPECT_EQ(s.get(KEY_HOLD_N), 3);
}

TEST(Settings, RangeErrorsLeaveTheValue) {
  Settings s;
  EXPECT_EQ(s.parseAndSet(KEY_TOL, "0"), ERR_OUT_OF_RANGE);
  EXPECT_EQ(s.parseAndSet(KEY_MAX_DUTY, "256"), ERR_OUT_OF_RANGE);
  EXPECT_EQ(s.parseAndSet(KEY_SPEED, "-1"), ERR_OUT_OF_RANGE);
  EXPECT_EQ(s.parseAndSet(KEY_TOL, "x"), ERR_BAD_NUMBER);
  EXPECT_EQ(s.get(KEY_TOL), DEFAULT_TOLERANCE_MMPS);
  EXPECT_EQ(s.get(KEY_MAX_DUTY), DEFAULT_MAX_DUTY);
}

TEST(Settings, ZeroOrAtLeastMinimum) {
  Settings s;
  EXPECT_EQ(s.parseAndSet(KEY_TEL, "0"), ERR_NONE);
  EXPECT_EQ(s.parseAndSet(KEY_TEL, "5"), ERR_OUT_OF_RANGE);
  EXPECT_EQ(s.parseAndSet(KEY_TEL, "20"), ERR_NONE);
  EXPECT_EQ(s.get(KEY_TEL), 20);
}

TEST(Settings, IntegerKeysRefuseEveryFraction) {
  int32_t v = -1;
  // Rounded to 3 decimals these were 2.000 and 3000000.500 -> 3000001: both must be refused.
  EXPECT_EQ(Settings::parse(KEY_HOLD_N, "1.9995", &v), ERR_BAD_NUMBER);
  EXPECT_EQ(Settings::parse(KEY_HOLD_N, "2.0001", &v), ERR_BAD_NUMBER);
  EXPECT_EQ(Settings::parse(KEY_STABLE_TO, "3000000.5", &v), ERR_BAD_NUMBER);
  EXPECT_EQ(Settings::parse(KEY_STABLE_TO, "1.0000000001", &v), ERR_BAD_NUMBER);
  EXPECT_EQ(v, -1);
  EXPECT_EQ(Settings::parse(KEY_HOLD_N, "2.000", &v), ERR_NONE);
  EXPECT_EQ(v, 2);
  EXPECT_EQ(Settings::parse(KEY_STABLE_TO, "3600000.", &v), ERR_NONE);
  EXPECT_EQ(v, 3600000);
  EXPECT_EQ(Settings::parse(KEY_STABLE_TO, "3600001", &v), ERR_OUT_OF_RANGE);
  EXPECT_EQ(Settings::parse(KEY_HOLD_N, "2.x", &v), ERR_BAD_NUMBER);
}
