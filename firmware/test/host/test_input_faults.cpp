// Inputs a real board loses or garbles: serial bytes dropped by a full receive buffer, and a
// bouncing button whose edges the glue had to merge (issue 14, item 6).
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "protocol.h"
#include "rig.h"
#include "rig_sim.h"

using namespace bm;

namespace {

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

TEST(Rig, ATornRequestIsAnsweredWithErr13AndNotRun) {
  RigSim s;
  for (char c : std::string("SPEE")) s.rig.onByte(c, s.now_us);
  s.rig.onInputLost(true);  // bytes of this line are still to come, drained or not
  s.hal.lines.clear();
  for (char c : std::string("D,0.5\n")) s.rig.onByte(c, s.now_us);
  ASSERT_EQ(s.hal.lines.size(), 1u);
  EXPECT_EQ(s.hal.lines[0], "ERR,13,input lost");
  s.run(1.0);
  EXPECT_EQ(s.rig.status().target_mmps, 0) << "the torn line must not run";
  EXPECT_EQ(s.hal.duty, 0);
  EXPECT_EQ(s.command("PING"), "OK,PING") << "the next line is whole";
}

TEST(Rig, ARepeatOfTheSameButtonLevelRestartsTheDebounce) {
  // A 40 ms press whose contact opened and closed again at 20 ms (the glue merged those edges
  // into a second "pressed"): it was never steady for the 30 ms debounce, so it is no press.
  RigSim s;
  s.rig.onButton(true, s.now_us);
  s.run(0.020);
  s.rig.onButton(true, s.now_us);
  s.run(0.020);
  s.rig.onButton(false, s.now_us);
  s.run(0.2);
  EXPECT_TRUE(s.hal.events("BUTTON").empty());
  // A steady 100 ms press is one.
  s.rig.onButton(true, s.now_us);
  s.run(0.1);
  s.rig.onButton(false, s.now_us);
  s.run(0.1);
  EXPECT_EQ(s.hal.events("BUTTON").size(), 1u);
}

TEST(Rig, ALossAtALineEndWithNothingAfterItIsReportedAtOnce) {
  // A burst whose tail was dropped: the last whole line was read, nothing followed the gap.
  RigSim s;
  s.hal.lines.clear();
  for (char c : std::string("PING\n")) s.rig.onByte(c, s.now_us);
  s.rig.onInputLost(true);
  ASSERT_EQ(s.hal.lines.size(), 2u);
  EXPECT_EQ(s.hal.lines[0], "OK,PING");
  EXPECT_EQ(s.hal.lines[1], "ERR,13,input lost") << "the lost request is never silent";
  EXPECT_EQ(s.command("PING"), "OK,PING") << "the host's next request is a line of its own";
  // With more bytes already behind the gap, the next line is the torn one.
  for (char c : std::string("PING\n")) s.rig.onByte(c, s.now_us);
  s.rig.onInputLost(false);
  s.hal.lines.clear();
  for (char c : std::string("TUS\n")) s.rig.onByte(c, s.now_us);
  ASSERT_EQ(s.hal.lines.size(), 1u);
  EXPECT_EQ(s.hal.lines[0], "ERR,13,input lost");
}

TEST(Rig, ATornLineWhoseEndWasLostIsGivenUpAfterASilence) {
  // The burst's last '\n' was dropped too: "STAT" waits for an end that never comes.
  RigSim s;
  for (char c : std::string("STAT")) s.rig.onByte(c, s.now_us);
  s.rig.onInputLost(true);
  s.hal.lines.clear();
  s.run((INPUT_LOST_IDLE_MS - 10) / 1000.0);
  EXPECT_TRUE(s.hal.lines.empty()) << "not while the line may still be arriving";
  s.run(0.020);
  ASSERT_EQ(s.hal.lines.size(), 1u);
  EXPECT_EQ(s.hal.lines[0], "ERR,13,input lost");
  EXPECT_EQ(s.command("PING"), "OK,PING") << "the next request is not joined to the torn one";
}
