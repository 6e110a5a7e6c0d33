// Closed-loop harness for Rig tests: a Plant spun by the fake Hal's duty, beam-break edges at
// the exact (interpolated) slot crossings that pass through the fake INT1 ISR (which takes an
// armed beam-edge shot) before the rig sees them, a glue that fires scheduled shutters on time,
// and a settable micros() start so tests can run across the 32-bit wrap.
#ifndef BM_TEST_RIG_SIM_H
#define BM_TEST_RIG_SIM_H

#include <math.h>
#include <stdint.h>

#include <string>
#include <vector>

#include "fake_hal.h"
#include "plant.h"
#include "rig.h"
#include "tachometer.h"

// The comma-separated fields of a protocol line.
inline std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  size_t start = 0;
  for (;;) {
    size_t c = s.find(',', start);
    out.push_back(s.substr(start, c == std::string::npos ? std::string::npos : c - start));
    if (c == std::string::npos) break;
    start = c + 1;
  }
  return out;
}

struct RigSim {
  FakeHal hal;
  bm::Rig rig{hal};
  Plant plant;
  uint32_t now_us;
  double pos_mm = 0.0;
  bool glue_fires_shutter = true;
  bool glue_isr = true;             // the INT1 ISR takes armed beam-edge shots
  double pulse_frac = 0.3;          // share of a slot the beam stays interrupted (0 = no falls)
  bool beam_high = false;
  std::vector<uint32_t> edges;
  std::vector<uint32_t> falls;
  std::vector<uint32_t> isr_shots;  // edges the ISR started a shot from
  std::vector<uint32_t> fired;

  // The rig as TUNE leaves it: the controller knows plant.h's motor (tests of the rig without a
  // record, and of other motors, set their own: family_steps.h).
  explicit RigSim(uint32_t start_us = 1000000u) : now_us(start_us) {
    rig.begin(now_us);
    rig.setMotorModel(identifiedModel(kMotorFamily[kPlantHMotor]));
    rig.poll(now_us);  // the boot's #TUNE line goes out with the first pass
    hal.clear();
  }

  void send(const std::string& text) {
    for (char c : text) rig.onByte(c, now_us);
  }
  // Sends one line and returns the reply to it (the first non-TEL/EVT line it produced).
  std::string command(const std::string& line) {
    size_t before = hal.lines.size();
    send(line + "\n");
    for (size_t i = before; i < hal.lines.size(); ++i) {
      const std::string& l = hal.lines[i];
      if (l.compare(0, 4, "TEL,") != 0 && l.compare(0, 4, "EVT,") != 0) return l;
    }
    return "";
  }

  // Advances the simulated time in 1 ms steps.
  void run(double seconds, double ping_every_s = 0.0) {
    const double arc_mm = bm::kSlotArcNm * 1e-6;
    const int steps = (int)lround(seconds * 1000.0);
    int ping_steps = ping_every_s > 0 ? (int)lround(ping_every_s * 1000.0) : 0;
    for (int i = 0; i < steps; ++i) {
      plant.step(hal.duty, 1e-3, hal.ccw);
      double before = pos_mm;
      pos_mm += plant.v_mmps * 1e-3;
      double next_slot = (floor(before / arc_mm) + 1.0) * arc_mm;
      if (pos_mm >= next_slot && plant.v_mmps > 0) {
        double frac = (next_slot - before) / (pos_mm - before);
        uint32_t edge = now_us + (uint32_t)lround(frac * 1000.0);
        edges.push_back(edge);
        beam_high = true;
        if (glue_isr && hal.isrEdge(edge)) isr_shots.push_back(edge);
        rig.onBeamBreak(edge);
      }
      // The beam comes back pulse_frac of a slot after it was interrupted.
      double fall_at = floor(pos_mm / arc_mm) * arc_mm + pulse_frac * arc_mm;
      if (beam_high && pulse_frac > 0 && before < fall_at && pos_mm >= fall_at) {
        double frac = (fall_at - before) / (pos_mm - before);
        uint32_t fall = now_us + (uint32_t)lround(frac * 1000.0);
        falls.push_back(fall);
        beam_high = false;
        hal.isrFall(fall);
        rig.onBeamRelease(fall);
      }
      now_us += 1000;
      if (glue_fires_shutter && hal.shutter_pending && !hal.shots.empty() &&
          (int32_t)(now_us - hal.shots.back().at_us) >= 0) {
        // The glue fires on a timer compare: the edge lands exactly at at_us.
        hal.shutter_pending = false;
        fired.push_back(hal.shots.back().at_us);
        rig.onShutterFired(hal.shots.back().at_us);
      }
      if (ping_steps && i % ping_steps == 0) send("PING\n");
      rig.poll(now_us);
    }
  }

  // A spurious pulse of width_us on the beam input at `at_us` (within the next run() step), as
  // the glue would pass it on: a rising edge only if the beam is not already interrupted, and a
  // falling edge at its end (which truncates a real beam break it falls into).
  void glitch(uint32_t at_us, uint32_t width_us) {
    if (!beam_high) {
      if (glue_isr && hal.isrEdge(at_us)) isr_shots.push_back(at_us);
      rig.onBeamBreak(at_us);
    }
    beam_high = false;
    if (hal.isrFall(at_us + width_us) && !isr_shots.empty() && isr_shots.back() == at_us) {
      isr_shots.pop_back();  // the ISR cancelled the shot it had started from the glitch
    }
    rig.onBeamRelease(at_us + width_us);
  }

  // Runs until pred() or the timeout; returns whether pred() became true.
  template <class Pred>
  bool runUntil(Pred pred, double timeout_s, double ping_every_s = 0.5) {
    for (int i = 0; i < (int)(timeout_s * 100); ++i) {
      if (pred()) return true;
      run(0.01, i % (int)(ping_every_s * 100) == 0 ? 0.01 : 0.0);
    }
    return pred();
  }
};

#endif  // BM_TEST_RIG_SIM_H
