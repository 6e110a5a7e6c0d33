// Replays every block of tests/vectors/protocol.txt through a freshly booted Rig with a fake
// Hal and compares the replies (docs/protocol.md section 14 defines the format).
#include <gtest/gtest.h>
#include <stdlib.h>

#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "fake_hal.h"
#include "rig.h"

namespace {

struct Expect {
  bool regex;
  std::string text;
  int line;
};

struct Step {
  std::string bytes;
  int line;
  std::vector<Expect> expects;
};

struct Block {
  std::string title;
  int line;
  std::vector<Step> steps;
};

int hexDigit(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// Decodes the escapes of a ">e" line; returns false on a malformed escape.
bool unescape(const std::string& in, std::string* out) {
  out->clear();
  for (size_t i = 0; i < in.size(); ++i) {
    if (in[i] != '\\') {
      out->push_back(in[i]);
      continue;
    }
    if (++i >= in.size()) return false;
    switch (in[i]) {
      case '\\': out->push_back('\\'); break;
      case 'n': out->push_back('\n'); break;
      case 'r': out->push_back('\r'); break;
      case 't': out->push_back('\t'); break;
      case 'x': {
        if (i + 2 >= in.size()) return false;
        int hi = hexDigit(in[i + 1]);
        int lo = hexDigit(in[i + 2]);
        if (hi < 0 || lo < 0) return false;
        out->push_back((char)(hi * 16 + lo));
        i += 2;
        break;
      }
      default:
        return false;
    }
  }
  return true;
}

std::string vectorsPath() {
  const char* env = getenv("BM_VECTORS");
  return env && *env ? env : BM_VECTORS_FILE;
}

std::vector<Block> loadVectors(std::string* error) {
  std::ifstream f(vectorsPath().c_str());
  std::vector<Block> blocks;
  if (!f) {
    *error = "cannot open " + vectorsPath();
    return blocks;
  }
  std::string raw;
  int lineno = 0;
  bool in_block = false;
  std::string pending_title;
  while (std::getline(f, raw)) {
    ++lineno;
    if (raw.empty()) {
      in_block = false;
      continue;
    }
    if (raw[0] == '#') {
      if (!in_block) pending_title = raw;
      continue;
    }
    if (!in_block) {
      blocks.push_back(Block{pending_title, lineno, {}});
      in_block = true;
    }
    Block& b = blocks.back();
    if (raw.compare(0, 3, ">e ") == 0) {
      std::string bytes;
      if (!unescape(raw.substr(3), &bytes)) {
        *error = "bad escape at line " + std::to_string(lineno);
        return blocks;
      }
      b.steps.push_back(Step{bytes, lineno, {}});
    } else if (raw.compare(0, 2, "> ") == 0) {
      b.steps.push_back(Step{raw.substr(2) + "\n", lineno, {}});
    } else if (raw.compare(0, 3, "<~ ") == 0 || raw.compare(0, 2, "< ") == 0) {
      if (b.steps.empty()) {
        *error = "expectation before any request at line " + std::to_string(lineno);
        return blocks;
      }
      bool rx = raw[1] == '~';
      b.steps.back().expects.push_back(Expect{rx, raw.substr(rx ? 3 : 2), lineno});
    } else {
      *error = "unrecognised line " + std::to_string(lineno) + ": " + raw;
      return blocks;
    }
  }
  return blocks;
}

}  // namespace

TEST(Vectors, FileParsesAndCoversEveryErrorCode) {
  std::string error;
  std::vector<Block> blocks = loadVectors(&error);
  ASSERT_EQ(error, "");
  ASSERT_GE(blocks.size(), 10u);
  std::vector<bool> seen(bm::ERR_CODE_COUNT, false);
  for (const Block& b : blocks)
    for (const Step& s : b.steps)
      for (const Expect& e : s.expects) {
        int code = 0;
        if (sscanf(e.text.c_str(), "ERR,%d,", &code) == 1 && code > 0 && code < bm::ERR_CODE_COUNT)
          seen[code] = true;
      }
  for (int code = 1; code < bm::ERR_CODE_COUNT; ++code) {
    // ERR,10 needs a latched stall/overspeed, which takes time and a plant: see test_rig.cpp.
    if (code == bm::ERR_FAULT) continue;
    // ERR,13 answers bytes the board's receive buffer dropped, which no byte stream can express:
    // see test_input_faults.cpp and the simavr test of a receive-buffer overflow.
    if (code == bm::ERR_INPUT_LOST) continue;
    EXPECT_TRUE(seen[code]) << "no vector for ERR," << code;
  }
}

TEST(Vectors, ReplayThroughRig) {
  std::string error;
  std::vector<Block> blocks = loadVectors(&error);
  ASSERT_EQ(error, "");
  int checked = 0;
  for (const Block& b : blocks) {
    FakeHal hal;
    bm::Rig rig(hal);
    // The clock stands still at 1 s: no reply may depend on time.
    const uint32_t now = 1000000;
    rig.begin(now);
    ASSERT_FALSE(hal.lines.empty());
    ASSERT_EQ(hal.lines[0].compare(0, 11, "#BLURMETER,"), 0);
    hal.clear();
    for (const Step& s : b.steps) {
      for (char c : s.bytes) rig.onByte(c, now);
      rig.poll(now);
      std::vector<std::string> got = hal.replies();
      hal.clear();
      const std::string where = b.title + " (line " + std::to_string(s.line) + ")";
      ASSERT_EQ(got.size(), s.expects.size()) << where;
      for (size_t i = 0; i < got.size(); ++i) {
        const Expect& e = s.expects[i];
        if (e.regex) {
          EXPECT_TRUE(std::regex_match(got[i], std::regex(e.text))) << where << ": " << got[i]
                                                                    << " !~ " << e.text;
        } else {
          EXPECT_EQ(got[i], e.text) << where;
        }
        ++checked;
      }
    }
  }
  EXPECT_GT(checked, 150);
}
