// Recording Hal for the host tests: every output call is kept so tests can assert on it.
#ifndef BM_TEST_FAKE_HAL_H
#define BM_TEST_FAKE_HAL_H

#include <stdint.h>
#include <string.h>

#include <string>
#include <vector>

#include "hal.h"

struct FakeHal : bm::Hal {
  struct Shot {
    uint32_t at_us;
    uint32_t width_us;
  };
  uint8_t duty = 0;
  bool ccw = false;
  bool focus = false;
  bool laser = false;
  bool shutter_pending = false;
  int motor_calls = 0;
  int cancels = 0;
  // Beam-edge shot as the glue's INT1 ISR would take it (see isrEdge()).
  bool edge_armed = false;
  bool edge_taken = false;
  uint32_t edge_not_before = 0;
  uint32_t edge_delay = 0;
  uint32_t edge_width = 0;
  uint32_t taken_edge = 0;
  int arms = 0;
  int disarms = 0;
  std::vector<Shot> shots;
  std::vector<std::string> lines;
  std::vector<bool> focus_log;

  void setMotor(uint8_t d, bool c) override {
    duty = d;
    ccw = c;
    ++motor_calls;
  }
  void setFocus(bool on) override {
    focus = on;
    focus_log.push_back(on);
  }
  void setLaser(bool on) override { laser = on; }
  void scheduleShutter(uint32_t at_us, uint32_t width_us) override {
    shots.push_back(Shot{at_us, width_us});
    shutter_pending = true;
  }
  void cancelShutter() override {
    shutter_pending = false;
    edge_armed = false;
    edge_taken = false;
    ++cancels;
  }
  uint32_t edge_min_pulse = 0;
  void armEdgeShutter(uint32_t not_before_us, uint32_t delay_us, uint32_t width_us,
                      uint32_t min_pulse_us) override {
    ++arms;
    if (edge_taken) return;
    edge_armed = true;
    edge_not_before = not_before_us;
    edge_delay = delay_us;
    edge_width = width_us;
    edge_min_pulse = min_pulse_us;
  }
  bool disarmEdgeShutter(uint32_t* edge_us, uint32_t* at_us) override {
    ++disarms;
    edge_armed = false;
    bool taken = edge_taken;
    edge_taken = false;
    *edge_us = taken_edge;
    *at_us = taken_edge + edge_delay;
    return taken;
  }
  // What the glue's beam-break ISR does with an edge: take the armed shot if the edge is not
  // before not_before (scheduling it like scheduleShutter). Returns whether it took it.
  bool isrEdge(uint32_t edge_us) {
    if (!edge_armed || (int32_t)(edge_us - edge_not_before) < 0) return false;
    edge_armed = false;
    edge_taken = true;
    taken_edge = edge_us;
    shots.push_back(Shot{edge_us + edge_delay, edge_width});
    shutter_pending = true;
    return true;
  }
  // The end of the beam break that started a taken shot, as the glue's ISR handles it: a pulse
  // shorter than min_pulse whose shutter has not opened yet cancels the shot and re-arms.
  bool isrFall(uint32_t fall_us) {
    if (!edge_taken || !shutter_pending || fall_us - taken_edge >= edge_min_pulse) return false;
    if ((int32_t)(fall_us - (taken_edge + edge_delay)) >= 0) return false;  // already open
    edge_taken = false;
    shutter_pending = false;
    shots.pop_back();
    edge_armed = true;
    return true;
  }
  // The EEPROM (1 KiB, erased): kept across Rig::begin() like the board's.
  std::vector<uint8_t> eeprom = std::vector<uint8_t>(1024, 0xFF);
  int eeprom_writes = 0;
  uint8_t storeRead(uint16_t addr) override { return addr < eeprom.size() ? eeprom[addr] : 0xFF; }
  void storeWrite(uint16_t addr, uint8_t value) override {
    if (addr < eeprom.size()) eeprom[addr] = value;
    ++eeprom_writes;
  }
  int reply_count = 0;  // replies sent since construction (not reset by clear())
  void sendLine(const char* line) override {
    lines.push_back(line);
    if (line[0] != '#' && strncmp(line, "TEL,", 4) != 0 && strncmp(line, "EVT,", 4) != 0)
      ++reply_count;
  }

  // Lines that are replies (not telemetry, events or the banner).
  std::vector<std::string> replies() const {
    std::vector<std::string> out;
    for (const std::string& l : lines) {
      if (l.compare(0, 4, "TEL,") == 0 || l.compare(0, 4, "EVT,") == 0 || l.compare(0, 1, "#") == 0)
        continue;
      out.push_back(l);
    }
    return out;
  }
  // Event lines whose name (third field) is `name`.
  std::vector<std::string> events(const std::string& name) const {
    std::vector<std::string> out;
    for (const std::string& l : lines) {
      if (l.compare(0, 4, "EVT,") != 0) continue;
      size_t c2 = l.find(',', 4);
      if (c2 == std::string::npos) continue;
      size_t c3 = l.find(',', c2 + 1);
      std::string n = l.substr(c2 + 1, c3 == std::string::npos ? std::string::npos : c3 - c2 - 1);
      if (n == name) out.push_back(l);
    }
    return out;
  }
  void clear() { lines.clear(); }
};

#endif  // BM_TEST_FAKE_HAL_H
