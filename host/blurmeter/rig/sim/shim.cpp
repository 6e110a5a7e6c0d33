// C entry points around the firmware's own bm::Rig for the simulated rig (sim://), loaded with
// ctypes by blurmeter/rig/sim/_core.py. Deliberately thin: it touches only Rig's public API and
// the recording FakeHal of the firmware's host tests (firmware/test/host/fake_hal.h), which the
// firmware team keeps in step with hal.h. The glue's timing (beam-edge ISR, shutter timer) is
// modelled in Python, like firmware/test/host/rig_sim.h does in C++.
#include <stdint.h>
#include <string.h>

#include "fake_hal.h"
#include "rig.h"
#if __has_include("motor_record.h")
#include "motor_record.h"
#define BM_HAS_RECORD 1
#endif

namespace {
// The firmware team's next bm_core also wants the end of each beam break (Rig::onBeamRelease,
// FakeHal::isrFall: pulse-width glitch rejection). Call them when they exist, so this shim builds
// against either version unchanged.
template <class H>
auto isrFall(H& h, uint32_t t, int) -> decltype(h.isrFall(t), bool()) { return h.isrFall(t); }
template <class H>
bool isrFall(H&, uint32_t, long) { return false; }
template <class R>
auto release(R& r, uint32_t t, int) -> decltype(r.onBeamRelease(t), int()) { r.onBeamRelease(t); return 1; }
template <class R>
int release(R&, uint32_t, long) { return 0; }

// The dead band in thousandths of a count; a bm_core from before the fractional dead band keeps
// whole counts.
template <class M>
auto setDeadband(M& m, int32_t mcounts, int) -> decltype(m.deadband_mcounts = 0, void()) {
  m.deadband_mcounts = mcounts;
}
template <class M>
void setDeadband(M& m, int32_t mcounts, long) {
  m.deadband_counts = (uint8_t)(mcounts / 1000);
}

// The motor model the speed controller inverts (Rig::setMotorModel, issue 14): what a TUNE record
// gives a real board. Skipped against a bm_core without it.
template <class R>
auto motor(R& r, int32_t gain, int dead, int tau, int) -> decltype(r.setMotorModel(bm::MotorModel()), int()) {
  bm::MotorModel m = bm::MotorModel();
  m.gain_umps_per_count = gain;
  setDeadband(m, dead, 0);
  m.tau_ms = (uint16_t)tau;
  r.setMotorModel(m);
  return 1;
}
template <class R>
int motor(R&, int32_t, int, int, long) { return 0; }

// The EEPROM (FakeHal's, with TUNE's record in it): a reboot makes a fresh Board, and the bytes
// go across as a real board's EEPROM survives a reset. Skipped against a FakeHal without one.
template <class H>
auto eeprom(H& h, uint8_t* buf, int cap, int write, int) -> decltype(h.eeprom.size(), int()) {
  const int n = (int)h.eeprom.size() < cap ? (int)h.eeprom.size() : cap;
  if (write) memcpy(h.eeprom.data(), buf, (size_t)n);
  else memcpy(buf, h.eeprom.data(), (size_t)n);
  return n;
}
template <class H>
int eeprom(H&, uint8_t*, int, int, long) { return 0; }

struct Board {
  FakeHal hal;
  bm::Rig rig{hal};
  size_t taken = 0;  // lines already handed to Python
};
}  // namespace

extern "C" {

void* bm_new() { return new Board(); }
void bm_free(void* b) { delete static_cast<Board*>(b); }

void bm_begin(void* p, uint32_t now_us) {
  Board* b = static_cast<Board*>(p);
  b->hal.cancelShutter();
  b->hal.shots.clear();
  b->rig.begin(now_us);
}
void bm_byte(void* p, char c, uint32_t now_us) { static_cast<Board*>(p)->rig.onByte(c, now_us); }
void bm_poll(void* p, uint32_t now_us) { static_cast<Board*>(p)->rig.poll(now_us); }
void bm_button(void* p, int pressed, uint32_t now_us) {
  static_cast<Board*>(p)->rig.onButton(pressed != 0, now_us);
}
// A beam edge as the glue sees it: the INT1 ISR may start an armed shot, then the loop hands the
// edge to the rig. Returns 1 if the ISR took a shot from this edge.
int bm_edge(void* p, uint32_t edge_us) {
  Board* b = static_cast<Board*>(p);
  int took = b->hal.isrEdge(edge_us) ? 1 : 0;
  b->rig.onBeamBreak(edge_us);
  return took;
}
// The beam comes back (falling edge). Returns 0 when this firmware does not use falling edges.
int bm_release(void* p, uint32_t edge_us) {
  Board* b = static_cast<Board*>(p);
  isrFall(b->hal, edge_us, 0);
  return release(b->rig, edge_us, 0);
}
void bm_shutter_fired(void* p, uint32_t start_us) {
  Board* b = static_cast<Board*>(p);
  b->hal.shutter_pending = false;
  b->rig.onShutterFired(start_us);
}

// Outputs. The pending shot is the last one scheduled, while shutter_pending is set.
int bm_motor(void* p, int32_t gain_umps_per_count, int deadband_mcounts, int tau_ms) {
  return motor(static_cast<Board*>(p)->rig, gain_umps_per_count, deadband_mcounts, tau_ms, 0);
}
// Writes a TUNE record of this model into the EEPROM with the firmware's own encoder (a board tuned
// before; Rig::begin loads it). Returns 0 against a bm_core without records.
int bm_record(void* p, int32_t gain_umps_per_count, int deadband_mcounts, int tau_ms) {
#ifdef BM_HAS_RECORD
  bm::MotorModel m = bm::MotorModel();
  m.gain_umps_per_count = gain_umps_per_count;
  setDeadband(m, deadband_mcounts, 0);
  m.tau_ms = (uint16_t)tau_ms;
  bm::saveMotorRecord(static_cast<Board*>(p)->hal, m);
  return 1;
#else
  (void)p, (void)gain_umps_per_count, (void)deadband_mcounts, (void)tau_ms;
  return 0;
#endif
}
// Copies the board's EEPROM out (write 0) or in (write 1); returns the bytes copied (0: none).
int bm_eeprom(void* p, uint8_t* buf, int cap, int write) {
  return eeprom(static_cast<Board*>(p)->hal, buf, cap, write, 0);
}
int bm_duty(void* p) { return static_cast<Board*>(p)->hal.duty; }
int bm_ccw(void* p) { return static_cast<Board*>(p)->hal.ccw ? 1 : 0; }
int bm_focus(void* p) { return static_cast<Board*>(p)->hal.focus ? 1 : 0; }
int bm_laser(void* p) { return static_cast<Board*>(p)->hal.laser ? 1 : 0; }
int bm_shutter_pending(void* p, uint32_t* at_us, uint32_t* width_us) {
  Board* b = static_cast<Board*>(p);
  if (!b->hal.shutter_pending || b->hal.shots.empty()) return 0;
  *at_us = b->hal.shots.back().at_us;
  *width_us = b->hal.shots.back().width_us;
  return 1;
}
// Copies the oldest line not yet taken into buf (NUL-terminated); returns its length, or -1.
int bm_take_line(void* p, char* buf, int cap) {
  Board* b = static_cast<Board*>(p);
  if (b->taken >= b->hal.lines.size()) {
    b->hal.lines.clear();
    b->taken = 0;
    return -1;
  }
  const std::string& l = b->hal.lines[b->taken++];
  int n = (int)l.size() < cap - 1 ? (int)l.size() : cap - 1;
  memcpy(buf, l.data(), (size_t)n);
  buf[n] = 0;
  return n;
}

}  // extern "C"
