// Inputs a real board loses or garbles: serial bytes dropped by a full receive buffer, and a
// bouncing button whose edges the glue had to merge (issue 14, item 6). The line assembler's
// side of a loss is tested with its other cases in test_protocol.cpp.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "rig.h"
#include "rig_sim.h"

using namespace bm;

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
