// Randomised robustness tests of the line assembler, the request parser and the whole Rig:
// random bytes, overlong lines, binary data and mutations of valid commands. Asserts no crash
// (the sanitizer build catches overflows), bounded output and exactly one reply per complete
// non-blank line.
#include <gtest/gtest.h>
#include <string.h>

#include <random>
#include <string>
#include <vector>

#include "fake_hal.h"
#include "protocol.h"
#include "rig.h"

using namespace bm;

namespace {

const char* const kSeeds[] = {
    "PING", "VER", "SPEED,1.5", "DIR,CCW", "DELAY,12.5", "FOCUS,0", "PULSE,1", "ARM", "ARM,3",
    "FIRE", "ABORT", "STOP", "HALT", "CLEAR", "STATUS", "GET,tol", "SET,tol,0.02",
    "SET,tel_ms,20", "SET,beam_evt,1", "SET,kp,1000", "SET,ramp,0", "SET,max_duty,255",
    "12.5,3.3,0,1.2", "0,5,20,0", "PING*10", "SET,wdog_ms,100", "SET,stall_ms,100",
    "SET,overspeed,0.5", "SET,hold_n,1", "SET,tach_n,1", "SET,release_ms,0",
};

std::string mutate(std::mt19937& rng, std::string s) {
  std::uniform_int_distribution<int> op(0, 9);
  std::uniform_int_distribution<int> byte(0, 255);
  int n = 1 + (int)(rng() % 4);
  for (int k = 0; k < n; ++k) {
    size_t pos = s.empty() ? 0 : rng() % (s.size() + 1);
    switch (op(rng)) {
      case 0: if (!s.empty() && pos < s.size()) s[pos] = (char)byte(rng); break;
      case 1: s.insert(pos, 1, (char)byte(rng)); break;
      case 2: if (pos < s.size()) s.erase(pos, 1); break;
      case 3: s.insert(pos, s.substr(0, rng() % (s.size() + 1))); break;
      case 4: s.insert(pos, ","); break;
      case 5: s += "*" + std::string(1, "0123456789ABCDEFxz"[rng() % 18]) +
                   std::string(1, "0123456789abcdef*"[rng() % 17]); break;
      case 6: s.insert(pos, std::string(rng() % 120, (char)('0' + rng() % 10))); break;
      case 7: s.insert(pos, "."); break;
      case 8: s.insert(pos, "-"); break;
      default: s.insert(pos, " "); break;
    }
  }
  return s;
}

std::string randomBytes(std::mt19937& rng, size_t n) {
  std::string s;
  for (size_t i = 0; i < n; ++i) s.push_back((char)(rng() & 0xFF));
  return s;
}

// How many replies a byte stream must produce, from the framing rules alone.
int expectedReplies(const std::string& stream) {
  int replies = 0;
  std::string line;
  bool after_cr = false;
  for (char c : stream) {
    // '\r', '\n' and "\r\n" each end one line.
    if (after_cr && c == '\n') {
      after_cr = false;
      continue;
    }
    after_cr = c == '\r';
    if (c != '\n' && c != '\r') {
      line.push_back(c);
      continue;
    }
    bool blank = line.size() <= LINE_MAX &&
                 line.find_first_not_of(" \t") == std::string::npos;
    if (!blank) ++replies;
    line.clear();
  }
  return replies;
}

}  // namespace

TEST(Fuzz, LineAssemblerStaysBounded) {
  std::mt19937 rng(12345);
  LineAssembler a;
  for (int i = 0; i < 200000; ++i) {
    char c = (rng() % 8 == 0) ? '\n' : (char)(rng() & 0xFF);
    LineAssembler::Result r = a.push(c);
    ASSERT_LE(a.length(), LINE_MAX);
    if (r == LineAssembler::LINE) {
      ASSERT_EQ(strlen(a.line()), a.length()) << "no NUL inside a line";
      Request req;
      char copy[LINE_MAX + 1];
      memcpy(copy, a.line(), a.length() + 1);
      ErrorCode e = parseRequest(copy, &req);
      if (e == ERR_NONE) {
        ASSERT_GE(req.count, 1);
        ASSERT_LE(req.count, kMaxFields);
        for (uint8_t f = 0; f < req.count; ++f) {
          ASSERT_GE(req.field[f], copy);
          ASSERT_LE(req.field[f], copy + LINE_MAX);
        }
      }
    }
  }
}

TEST(Fuzz, ParseFixedNeverMisbehaves) {
  std::mt19937 rng(777);
  const char alphabet[] = "0123456789.+-e x";
  for (int i = 0; i < 100000; ++i) {
    std::string s;
    size_t n = rng() % 16;
    for (size_t k = 0; k < n; ++k) s.push_back(alphabet[rng() % (sizeof(alphabet) - 1)]);
    int32_t v = 12345;
    uint8_t d = (uint8_t)(rng() % 4);
    ErrorCode e = parseFixed(s.c_str(), d, &v);
    ASSERT_TRUE(e == ERR_NONE || e == ERR_BAD_NUMBER || e == ERR_OUT_OF_RANGE) << s;
    if (e == ERR_NONE) {
      // Whatever parses must format and parse back to the same value.
      char buf[16];
      formatFixed(buf, v, d);
      int32_t back = 0;
      ASSERT_EQ(parseFixed(buf, d, &back), ERR_NONE) << s << " -> " << buf;
      ASSERT_EQ(back, v) << s;
    } else {
      ASSERT_EQ(v, 12345) << "a failed parse leaves the output alone: " << s;
    }
  }
}

TEST(Fuzz, RigAnswersEveryLineExactlyOnce) {
  std::mt19937 rng(20260513);
  FakeHal hal;
  Rig rig(hal);
  uint32_t now = 0xFFFFFFFFu - 3000000u;  // the run crosses the micros() wrap
  rig.begin(now);
  rig.poll(now);  // the boot's #TUNE line
  hal.clear();
  const size_t seeds = sizeof(kSeeds) / sizeof(kSeeds[0]);
  int lines = 0;
  for (int i = 0; i < 100000; ++i) {
    std::string chunk;
    switch (rng() % 6) {
      case 0: chunk = randomBytes(rng, rng() % 200) + "\n"; break;
      case 1: chunk = std::string(LINE_MAX - 2 + rng() % 5, 'A' + rng() % 26) + "\n"; break;
      case 2: chunk = std::string(kSeeds[rng() % seeds]) + (rng() % 2 ? "\r\n" : "\n"); break;
      default: chunk = mutate(rng, kSeeds[rng() % seeds]) + "\n"; break;
    }
    const int want = expectedReplies(chunk);
    const int before = hal.reply_count;
    const size_t first_line = hal.lines.size();
    // Feed in random slices with time passing, beam edges, button edges and shutter confirmations,
    // as the glue would interleave them.
    for (char c : chunk) {
      rig.onByte(c, now);
      if (rng() % 16 == 0) {
        now += rng() % 20000;
        if (rng() % 3 == 0) rig.onBeamBreak(now - rng() % 3000);
        if (rng() % 50 == 0) rig.onButton(rng() % 2, now);
        if (hal.shutter_pending && rng() % 4 == 0) rig.onShutterFired(now);
        rig.poll(now);
      }
    }
    ASSERT_EQ(hal.reply_count - before, want) << "chunk " << i;
    lines += want;
    for (size_t k = first_line; k < hal.lines.size(); ++k) {
      const std::string& l = hal.lines[k];
      ASSERT_LE(l.size(), (size_t)REPLY_MAX + 3);
      ASSERT_EQ(l.find_first_of("\r\n"), std::string::npos);
      ASSERT_TRUE(l.compare(0, 3, "OK,") == 0 || l.compare(0, 4, "ERR,") == 0 ||
                  l.compare(0, 4, "TEL,") == 0 || l.compare(0, 4, "EVT,") == 0)
          << l;
    }
    // The motor gets what the controller decided (a uint8_t is always <= PWM_MAX = 255, so the
    // old check could not fail), and nothing drives it while a fault is latched.
    ASSERT_EQ(hal.duty, rig.status().duty) << "chunk " << i;
    if (rig.status().fault_latched) {
      ASSERT_EQ(hal.duty, 0) << "chunk " << i;
    }
    if (hal.lines.size() > 1000) hal.clear();
  }
  EXPECT_GT(lines, 75000);
}
