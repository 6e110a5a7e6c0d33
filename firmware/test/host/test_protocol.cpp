#include "protocol.h"

#include <gtest/gtest.h>
#include <string.h>

#include <string>

using namespace bm;

namespace {

std::string fixed(int32_t v, uint8_t d) {
  char buf[16];
  formatFixed(buf, v, d);
  return buf;
}

// Feeds text and returns the results of every push that was not NONE.
std::vector<LineAssembler::Result> feed(LineAssembler& a, const std::string& s,
                                        std::vector<std::string>* lines = nullptr) {
  std::vector<LineAssembler::Result> out;
  for (char c : s) {
    LineAssembler::Result r = a.push(c);
    if (r != LineAssembler::NONE) {
      out.push_back(r);
      if (lines && r == LineAssembler::LINE) lines->push_back(a.line());
    }
  }
  return out;
}

}  // namespace

TEST(Checksum, XorOfAllBytes) {
  EXPECT_EQ(checksum("PING", 4), 0x50 ^ 0x49 ^ 0x4E ^ 0x47);
  EXPECT_EQ(checksum("", 0), 0);
  EXPECT_EQ(checksum("OK,PING", 7), 0x38);
}

TEST(ParseFixed, AcceptsDecimalForms) {
  int32_t v = 0;
  EXPECT_EQ(parseFixed("1.5", 3, &v), ERR_NONE);
  EXPECT_EQ(v, 1500);
  EXPECT_EQ(parseFixed("-0.25", 3, &v), ERR_NONE);
  EXPECT_EQ(v, -250);
  EXPECT_EQ(parseFixed(".5", 3, &v), ERR_NONE);
  EXPECT_EQ(v, 500);
  EXPECT_EQ(parseFixed("3.", 3, &v), ERR_NONE);
  EXPECT_EQ(v, 3000);
  EXPECT_EQ(parseFixed("+7", 0, &v), ERR_NONE);
  EXPECT_EQ(v, 7);
  EXPECT_EQ(parseFixed("0012", 0, &v), ERR_NONE);
  EXPECT_EQ(v, 12);
}

TEST(ParseFixed, RoundsExtraDigitsHalfAwayFromZero) {
  int32_t v = 0;
  EXPECT_EQ(parseFixed("1.2345", 3, &v), ERR_NONE);
  EXPECT_EQ(v, 1235);
  EXPECT_EQ(parseFixed("1.2344999", 3, &v), ERR_NONE);
  EXPECT_EQ(v, 1234);
  EXPECT_EQ(parseFixed("-1.2345", 3, &v), ERR_NONE);
  EXPECT_EQ(v, -1235);
  EXPECT_EQ(parseFixed("2.5", 0, &v), ERR_NONE);
  EXPECT_EQ(v, 3);
}

TEST(ParseFixed, RejectsMalformed) {
  int32_t v = 42;
  for (const char* bad : {"", "-", ".", "+.", "1e3", "1.2.3", "1,5", " 1", "1 ", "abc", "0x10",
                          "--1", "1-"}) {
    EXPECT_EQ(parseFixed(bad, 3, &v), ERR_BAD_NUMBER) << bad;
  }
  EXPECT_EQ(v, 42) << "a failed parse must not touch the output";
}

TEST(ParseFixed, DetectsOverflow) {
  int32_t v = 0;
  EXPECT_EQ(parseFixed("2147483.647", 3, &v), ERR_NONE);
  EXPECT_EQ(v, 2147483647);
  EXPECT_EQ(parseFixed("-2147483.647", 3, &v), ERR_NONE);
  EXPECT_EQ(v, -2147483647);
  EXPECT_EQ(parseFixed("2147483.648", 3, &v), ERR_OUT_OF_RANGE);
  EXPECT_EQ(parseFixed("2147483.6475", 3, &v), ERR_OUT_OF_RANGE);
  EXPECT_EQ(parseFixed("99999999999999999999", 0, &v), ERR_OUT_OF_RANGE);
  EXPECT_EQ(parseFixed("4294967296", 0, &v), ERR_OUT_OF_RANGE);
}

TEST(FormatFixed, FixedDecimals) {
  EXPECT_EQ(fixed(1500, 3), "1.500");
  EXPECT_EQ(fixed(5, 3), "0.005");
  EXPECT_EQ(fixed(-5, 3), "-0.005");
  EXPECT_EQ(fixed(0, 3), "0.000");
  EXPECT_EQ(fixed(0, 0), "0");
  EXPECT_EQ(fixed(-1234, 0), "-1234");
  EXPECT_EQ(fixed(2147483647, 3), "2147483.647");
  EXPECT_EQ(fixed(INT32_MIN, 3), "-2147483.648");
}

TEST(FormatFixed, RoundTripsThroughParse) {
  for (int32_t v : {0, 1, -1, 999, 1000, 1001, -123456, 60000000, 2147483647}) {
    int32_t back = 0;
    ASSERT_EQ(parseFixed(fixed(v, 3).c_str(), 3, &back), ERR_NONE);
    EXPECT_EQ(back, v);
  }
}

TEST(Commands, CaseInsensitiveLookup) {
  EXPECT_EQ(lookupCommand("PING"), CMD_PING);
  EXPECT_EQ(lookupCommand("ping"), CMD_PING);
  EXPECT_EQ(lookupCommand("Status"), CMD_STATUS);
  EXPECT_EQ(lookupCommand("PINGX"), CMD_NONE);
  EXPECT_EQ(lookupCommand(""), CMD_NONE);
  EXPECT_EQ(lookupCommand("CSV"), CMD_NONE) << "the legacy line is recognised by shape only";
  EXPECT_EQ(lookupCommand("AVERYLONGNAME"), CMD_NONE);
  EXPECT_STREQ(commandName(CMD_LEGACY), "CSV");
  EXPECT_STREQ(errorText(ERR_BAD_CHECKSUM), "bad checksum");
}

TEST(LineAssembler, CrLfAndCrLfPairEachEndOneLine) {
  LineAssembler a;
  std::vector<std::string> lines;
  // PuTTY and the Arduino monitor's "CR" setting end lines with a bare '\r'.
  auto r = feed(a, "PING\r\nSTATUS\nVER\rGET,tol\r\r\nX\n\rY\r", &lines);
  ASSERT_EQ(r.size(), 8u);
  const LineAssembler::Result want[] = {LineAssembler::LINE, LineAssembler::LINE,
                                        LineAssembler::LINE, LineAssembler::LINE,
                                        LineAssembler::EMPTY, LineAssembler::LINE,
                                        LineAssembler::EMPTY, LineAssembler::LINE};
  for (size_t i = 0; i < 8; ++i) EXPECT_EQ(r[i], want[i]) << i;
  ASSERT_EQ(lines.size(), 6u);
  EXPECT_EQ(lines[0], "PING");
  EXPECT_EQ(lines[1], "STATUS");
  EXPECT_EQ(lines[2], "VER");
  EXPECT_EQ(lines[3], "GET,tol");
  EXPECT_EQ(lines[4], "X");
  EXPECT_EQ(lines[5], "Y");
}

TEST(LineAssembler, OverlongLineEndsAtABareCr) {
  LineAssembler a;
  std::vector<std::string> lines;
  auto r = feed(a, std::string(LINE_MAX + 5, 'A') + "\rPING\r", &lines);
  ASSERT_EQ(r.size(), 2u);
  EXPECT_EQ(r[0], LineAssembler::TOO_LONG);
  EXPECT_EQ(r[1], LineAssembler::LINE);
  EXPECT_EQ(lines.back(), "PING");
}

TEST(LineAssembler, EmptyAndBlankLines) {
  LineAssembler a;
  auto r = feed(a, "\n\r\n   \n\t\n");
  ASSERT_EQ(r.size(), 4u);
  for (auto x : r) EXPECT_EQ(x, LineAssembler::EMPTY);
}

TEST(LineAssembler, MaxLengthLineIsAccepted) {
  LineAssembler a;
  std::vector<std::string> lines;
  std::string s(LINE_MAX, 'A');
  auto r = feed(a, s + "\n", &lines);
  ASSERT_EQ(r.size(), 1u);
  EXPECT_EQ(r[0], LineAssembler::LINE);
  EXPECT_EQ(lines[0], s);
}

TEST(LineAssembler, OverlongLineGivesOneErrorAndRecovers) {
  LineAssembler a;
  std::vector<std::string> lines;
  auto r = feed(a, std::string(LINE_MAX + 1, 'B') + "\n" + std::string(1000, 'C') + "\nPING\n",
                &lines);
  ASSERT_EQ(r.size(), 3u);
  EXPECT_EQ(r[0], LineAssembler::TOO_LONG);
  EXPECT_EQ(r[1], LineAssembler::TOO_LONG);
  EXPECT_EQ(r[2], LineAssembler::LINE);
  EXPECT_EQ(lines.back(), "PING");
}

TEST(LineAssembler, BinaryBytesMarkTheLineBad) {
  LineAssembler a;
  std::string s = "PI";
  s.push_back('\0');
  s += "NG\n";
  s.push_back((char)0xFF);
  s += "\nOK\n";
  std::vector<std::string> lines;
  auto r = feed(a, s, &lines);
  ASSERT_EQ(r.size(), 3u);
  EXPECT_EQ(r[0], LineAssembler::BAD_CHAR);
  EXPECT_EQ(r[1], LineAssembler::BAD_CHAR);
  EXPECT_EQ(r[2], LineAssembler::LINE);
  EXPECT_EQ(lines.back(), "OK");
}

TEST(LineAssembler, OverlongWinsOverBadChar) {
  LineAssembler a;
  std::string s(10, 'x');
  s.push_back((char)1);
  s += std::string(100, 'y') + "\n";
  auto r = feed(a, s);
  ASSERT_EQ(r.size(), 1u);
  EXPECT_EQ(r[0], LineAssembler::TOO_LONG);
}

// A full receive buffer dropped bytes (issue 14, item 6): markLost() tears one line.
TEST(LineAssembler, ALossMarksTheLineInProgressOnly) {
  LineAssembler a;
  std::vector<std::string> lines;
  auto r = feed(a, "PING\nSTA", &lines);
  a.markLost();  // "TUS\nSPEED,1\n" of two requests went missing here
  auto r2 = feed(a, "D,0.5\nVER\n", &lines);
  r.insert(r.end(), r2.begin(), r2.end());
  ASSERT_EQ(r.size(), 3u);
  EXPECT_EQ(r[0], LineAssembler::LINE);
  EXPECT_EQ(r[1], LineAssembler::LOST) << "STA + D,0.5 is no request";
  EXPECT_EQ(r[2], LineAssembler::LINE);
  EXPECT_EQ(lines, (std::vector<std::string>{"PING", "VER"}));
}

TEST(LineAssembler, ALossRightAfterALineEndTearsTheNextLine) {
  LineAssembler a;
  std::vector<std::string> lines;
  auto r = feed(a, "PING\r", &lines);
  a.markLost();
  // The '\n' completing "\r\n" still ends nothing; the torn bytes that follow are one line.
  auto r2 = feed(a, "\nTUS\nPING\n", &lines);
  r.insert(r.end(), r2.begin(), r2.end());
  ASSERT_EQ(r.size(), 3u);
  EXPECT_EQ(r[0], LineAssembler::LINE);
  EXPECT_EQ(r[1], LineAssembler::LOST);
  EXPECT_EQ(r[2], LineAssembler::LINE);
  EXPECT_EQ(lines, (std::vector<std::string>{"PING", "PING"}));
}

TEST(LineAssembler, ALostLineEndsAsLostEvenWhenBlankOrOverlong) {
  LineAssembler a;
  a.markLost();
  EXPECT_EQ(feed(a, "\n"), (std::vector<LineAssembler::Result>{LineAssembler::LOST}));
  a.markLost();
  EXPECT_EQ(feed(a, std::string(LINE_MAX + 3, 'x') + "\n"),
            (std::vector<LineAssembler::Result>{LineAssembler::LOST}));
  EXPECT_EQ(feed(a, "\n"), (std::vector<LineAssembler::Result>{LineAssembler::EMPTY}))
      << "one loss, one error";
}

TEST(ParseRequest, SplitsAndTrimsFields) {
  char line[] = " SET , tol ,0.02 ";
  Request req;
  ASSERT_EQ(parseRequest(line, &req), ERR_NONE);
  ASSERT_EQ(req.count, 3);
  EXPECT_STREQ(req.field[0], "SET");
  EXPECT_STREQ(req.field[1], "tol");
  EXPECT_STREQ(req.field[2], "0.02");
  EXPECT_FALSE(req.checksummed);
}

TEST(ParseRequest, EmptyFieldsAreKept) {
  char line[] = "SET,,";
  Request req;
  ASSERT_EQ(parseRequest(line, &req), ERR_NONE);
  ASSERT_EQ(req.count, 3);
  EXPECT_STREQ(req.field[1], "");
  EXPECT_STREQ(req.field[2], "");
}

TEST(ParseRequest, VerifiesChecksum) {
  char good[] = "PING*10";
  Request req;
  ASSERT_EQ(parseRequest(good, &req), ERR_NONE);
  EXPECT_TRUE(req.checksummed);
  ASSERT_EQ(req.count, 1);
  EXPECT_STREQ(req.field[0], "PING");

  char lower[] = "SET,tol,0.015*1f";
  EXPECT_EQ(checksum("SET,tol,0.015", 13), 0x1F);
  EXPECT_EQ(parseRequest(lower, &req), ERR_NONE);

  // Spaces may follow the two digits (docs/protocol.md), not precede them.
  char trailing[] = "PING*10 \t ";
  EXPECT_EQ(parseRequest(trailing, &req), ERR_NONE);
  for (const char* bad : {"PING*11", "PING*", "PING*1", "PING*100", "PING*G0", "PING*10*10",
                          "PING* 10", "PING*\t10", "PING*1 0"}) {
    char buf[32];
    strcpy(buf, bad);
    EXPECT_EQ(parseRequest(buf, &req), ERR_BAD_CHECKSUM) << bad;
    EXPECT_TRUE(req.checksummed) << bad;
  }
}

TEST(ParseRequest, TooManyFields) {
  char ok[] = "A,1,2,3,4,5,6,7";
  Request req;
  EXPECT_EQ(parseRequest(ok, &req), ERR_NONE);
  EXPECT_EQ(req.count, kMaxFields);
  char bad[] = "A,1,2,3,4,5,6,7,8";
  EXPECT_EQ(parseRequest(bad, &req), ERR_ARG_COUNT);
}

TEST(LineWriter, BuildsFieldsAndChecksum) {
  LineWriter w;
  w.put("OK").field("PING");
  EXPECT_STREQ(w.finish(true), "OK,PING*38");
  LineWriter v;
  v.put("OK").fieldFixed(1500, 3).fieldUint(4000000000u).fieldInt(-3);
  EXPECT_STREQ(v.finish(false), "OK,1.500,4000000000,-3");
}

TEST(LineWriter, BoundedAndSealed) {
  LineWriter w;
  for (int i = 0; i < 100; ++i) w.put("0123456789");
  EXPECT_EQ(w.length(), REPLY_MAX);
  const char* s = w.finish(true);
  EXPECT_EQ(strlen(s), (size_t)REPLY_MAX + 3);
  w.finish(true);
  w.put("more");
  EXPECT_EQ(strlen(w.c_str()), (size_t)REPLY_MAX + 3) << "nothing may follow the checksum";
}
