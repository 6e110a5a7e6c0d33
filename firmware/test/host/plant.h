// First-order model of the motor + rod used by the controller and rig tests (plant.h's own motor
// by default, or any of motor_family.h's): the steady-state
// speed is gain * (duty - deadband) and the rod follows it with time constant tau. Its gain and
// deadband deliberately differ from the controller's feed-forward, so the PI part has work to do.
#ifndef BM_TEST_PLANT_H
#define BM_TEST_PLANT_H

#include <math.h>
#include <stdint.h>

#include "motor_family.h"

struct Plant {
  double gain_mmps_per_duty = 15.0;
  double deadband_duty = 12.0;
  double tau_s = 0.8;
  double v_mmps = 0.0;    // speed (magnitude), what the tachometer sees
  double vel_mmps = 0.0;  // velocity, + = clockwise: driving against a turning rod brakes it
  bool blocked = false;   // a hand on the rod

  Plant() {}
  // Any motor of the family (motor_family.h).
  explicit Plant(const MotorParams& m)
      : gain_mmps_per_duty(m.gain_mmps_per_duty), deadband_duty(m.deadband_duty), tau_s(m.tau_s) {}

  void step(uint8_t duty, double dt_s, bool ccw = false) {
    if (blocked) {
      v_mmps = vel_mmps = 0.0;
      return;
    }
    double drive = duty > deadband_duty ? gain_mmps_per_duty * (duty - deadband_duty) : 0.0;
    if (ccw) drive = -drive;
    vel_mmps += (drive - vel_mmps) * (dt_s / tau_s);
    v_mmps = fabs(vel_mmps);
  }
  int32_t measured() const { return (int32_t)lround(v_mmps); }
};

#endif  // BM_TEST_PLANT_H
