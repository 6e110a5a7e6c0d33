// What the 16x4 LCD shows, rendered into a Display's framebuffer (no bus traffic here).
//
//  start-up (10 s, or until the button; paper Appendix I.3)   running
//   blurmeter 0.1.0                                            set 1.500m/s CW
//   r 0.50m cam 1.0m                                           got 1.498m/s ok
//   tol 0.010 m/s                                              pwm  87 shot  12
//   delay    0.000ms                                           WAIT_EDGE
#ifndef BM_SCREEN_H
#define BM_SCREEN_H

#include <stdint.h>

#include "display.h"
#include "rig.h"

// Camera-to-marker distance of the paper's set-up, shown at start-up only (the firmware does not
// compute with it). Override with -DBM_CAMERA_DISTANCE_MM=...
#ifndef BM_CAMERA_DISTANCE_MM
#define BM_CAMERA_DISTANCE_MM 1000
#endif

namespace bm {
namespace screen {

void renderStartup(Display& d, const RigStatus& s);
void renderRunning(Display& d, const RigStatus& s);

}  // namespace screen
}  // namespace bm

#endif  // BM_SCREEN_H
