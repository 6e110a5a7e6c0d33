#include "trigger.h"

#include <string.h>

#include "config.h"
#include "pgm.h"

namespace bm {

namespace {

const char kStateNames[] BM_PROGMEM = {
    "IDLE" BM_NEXT "ARMED" BM_NEXT "FOCUS" BM_NEXT "WAIT_STABLE" BM_NEXT
    "WAIT_EDGE" BM_NEXT "DELAY" BM_NEXT "SHUTTER" BM_NEXT "RELEASE"};

const char kFaultNames[] BM_PROGMEM = {
    "NONE" BM_NEXT "STABLE_TIMEOUT" BM_NEXT "EDGE_TIMEOUT" BM_NEXT "NO_SHUTTER"};

// "a is at or after b" on the wrapping micros() clock (valid for differences below 35 minutes).
bool reached(uint32_t now_us, uint32_t deadline_us) { return (int32_t)(now_us - deadline_us) >= 0; }

uint32_t later(uint32_t a_us, uint32_t b_us) { return reached(a_us, b_us) ? a_us : b_us; }

}  // namespace

const char* triggerStateName(TriggerState s) {
  if ((unsigned)s >= (unsigned)TRIG_STATE_COUNT) s = TRIG_IDLE;
  return pgmNth(kStateNames, (uint8_t)s);
}

const char* triggerFaultName(TriggerFault f) {
  if ((unsigned)f > (unsigned)TRIG_FAULT_NO_SHUTTER) f = TRIG_FAULT_NONE;
  return pgmNth(kFaultNames, (uint8_t)f);
}

Trigger::Trigger(Hal& hal) : hal_(hal), listener_(0) {
  // Every member from timing_ to manual_ is plain data whose start value is 0 (TRIG_IDLE, false):
  // one memset instead of a store per field (flash is tight on the AVR).
  memset(&timing_, 0, (size_t)((const char*)(&manual_ + 1) - (const char*)&timing_));
  timing_.pulse_us = 100000UL;
}

void Trigger::setTiming(const TriggerTiming& t) {
  timing_ = t;
  if (state_ == TRIG_WAIT_EDGE) armEdge();
}

void Trigger::armEdge() {
  hal_.armEdgeShutter(edge_not_before_us_, timing_.delay_us, timing_.pulse_us, edge_min_pulse_us_);
}

void Trigger::enter(TriggerState s, uint32_t now_us) {
  state_ = s;
  entered_us_ = now_us;
  if (listener_) listener_->onTriggerState(s);
}

bool Trigger::arm(uint16_t shots, uint32_t now_us) {
  if (state_ != TRIG_IDLE) return false;
  remaining_ = shots < 1 ? 1 : shots;
  manual_ = false;
  armed_us_ = now_us;
  enter(TRIG_ARMED, now_us);
  return true;
}

bool Trigger::fire(uint32_t now_us) {
  switch (state_) {
    case TRIG_DELAY:
    case TRIG_SHUTTER:
    case TRIG_RELEASE:
      return false;
    case TRIG_IDLE:
    case TRIG_ARMED:
      manual_ = true;
      remaining_ = 0;
      hal_.setFocus(true);
      enter(TRIG_FOCUS, now_us);
      return true;
    case TRIG_FOCUS:
      // Focus is already on: the lead time keeps counting from when it went on.
      manual_ = true;
      remaining_ = 0;
      return true;
    default:  // WAIT_STABLE, WAIT_EDGE: the focus lead has already elapsed
      remaining_ = 0;
      // A beam edge that beat the command has already started the shot: that one it is.
      if (takeEdgeShot()) return true;
      manual_ = true;
      schedule(now_us, now_us);
      return true;
  }
}

void Trigger::abort() {
  hal_.cancelShutter();
  hal_.setFocus(false);
  remaining_ = 0;
  manual_ = false;
  if (state_ != TRIG_IDLE) {
    state_ = TRIG_IDLE;
    if (listener_) listener_->onTriggerState(TRIG_IDLE);
  }
}

void Trigger::fail(TriggerFault f) {
  if (listener_) listener_->onTriggerFault(f);
  abort();
}

void Trigger::schedule(uint32_t at_us, uint32_t edge_us) {
  hal_.scheduleShutter(at_us, timing_.pulse_us);
  adopt(edge_us, at_us);
}

void Trigger::adopt(uint32_t edge_us, uint32_t at_us) {
  edge_us_ = edge_us;
  scheduled_us_ = at_us;
  shot_delay_us_ = at_us - edge_us;
  enter(TRIG_DELAY, edge_us);
}

// Disarming first means the interrupt cannot take a shot after this point, so a shot scheduled
// by the caller afterwards is the only one.
bool Trigger::takeEdgeShot() {
  uint32_t edge_us, at_us;
  if (!hal_.disarmEdgeShutter(&edge_us, &at_us)) return false;
  adopt(edge_us, at_us);
  return true;
}

void Trigger::onEdge(uint32_t edge_us) {
  // Only an edge captured after WAIT_EDGE began counts: one that was still queued from before
  // would time the shot from a position the marker passed before the rig was ready.
  if (state_ != TRIG_WAIT_EDGE || !reached(edge_us, entered_us_)) return;
  // Normally the interrupt has taken this very edge; if the edge came before the glue was armed,
  // the shot is scheduled from here (late for delays shorter than the loop's latency).
  if (!takeEdgeShot()) schedule(edge_us + timing_.delay_us, edge_us);
}

void Trigger::onShutterFired(uint32_t start_us) {
  // With a short delay the pulse can start before the loop has processed its edge.
  if (state_ == TRIG_WAIT_EDGE) takeEdgeShot();
  if (state_ != TRIG_DELAY) return;
  ++seq_;
  last_.seq = seq_;
  last_.edge_us = edge_us_;
  last_.start_us = start_us;
  last_.delay_us = shot_delay_us_;
  last_.manual = manual_;
  if (!manual_ && remaining_ > 0) --remaining_;
  if (listener_) listener_->onShot(last_);
  enter(TRIG_SHUTTER, start_us);
}

void Trigger::update(uint32_t now_us, bool ready, bool stable, uint32_t edge_not_before_us,
                     uint32_t edge_min_pulse_us) {
  // Several transitions may be due at once (zero lead time, zero release time).
  for (uint8_t guard = 0; guard < TRIG_STATE_COUNT; ++guard) {
    TriggerState before = state_;
    bool auto_timed_out = !manual_ && timing_.stable_timeout_us != 0 &&
                          (uint32_t)(now_us - armed_us_) > timing_.stable_timeout_us;
    switch (state_) {
      case TRIG_IDLE:
        return;
      case TRIG_ARMED:
        if (auto_timed_out) {
          fail(TRIG_FAULT_STABLE_TIMEOUT);
        } else if (ready) {
          hal_.setFocus(true);
          enter(TRIG_FOCUS, now_us);
        }
        break;
      case TRIG_FOCUS:
        if (auto_timed_out) {
          fail(TRIG_FAULT_STABLE_TIMEOUT);
        } else if ((uint32_t)(now_us - entered_us_) >= timing_.focus_lead_us) {
          if (manual_) {
            schedule(now_us, now_us);
          } else {
            enter(TRIG_WAIT_STABLE, now_us);
          }
        }
        break;
      case TRIG_WAIT_STABLE:
        if (auto_timed_out) {
          fail(TRIG_FAULT_STABLE_TIMEOUT);
        } else if (stable) {
          // Armed before the state event is written, so an edge meanwhile still takes the fast path.
          edge_not_before_us_ = later(now_us, edge_not_before_us);
          edge_min_pulse_us_ = edge_min_pulse_us;
          armEdge();
          enter(TRIG_WAIT_EDGE, now_us);
        }
        break;
      case TRIG_WAIT_EDGE:
        // Leaving WAIT_EDGE otherwise than by a shot: a shot the interrupt has taken meanwhile
        // goes ahead rather than being cut short.
        if (!stable) {
          if (!takeEdgeShot()) enter(TRIG_WAIT_STABLE, now_us);
        } else if (timing_.edge_timeout_us != 0 &&
                   (uint32_t)(now_us - entered_us_) > timing_.edge_timeout_us) {
          if (!takeEdgeShot()) fail(TRIG_FAULT_EDGE_TIMEOUT);
        }
        break;
      case TRIG_DELAY:
        if (reached(now_us, scheduled_us_ + timing_.pulse_us +
                                (uint32_t)SHUTTER_CONFIRM_MARGIN_MS * 1000UL)) {
          fail(TRIG_FAULT_NO_SHUTTER);
        }
        break;
      case TRIG_SHUTTER:
        if (reached(now_us, entered_us_ + timing_.pulse_us)) {
          // Release is timed from the planned end of the pulse, not from this poll.
          enter(TRIG_RELEASE, entered_us_ + timing_.pulse_us);
        }
        break;
      case TRIG_RELEASE:
        if (reached(now_us, entered_us_ + timing_.release_us)) {
          hal_.setFocus(false);
          if (!manual_ && remaining_ > 0) {
            armed_us_ = now_us;
            enter(TRIG_ARMED, now_us);
          } else {
            manual_ = false;
            enter(TRIG_IDLE, now_us);
          }
        }
        break;
      default:
        abort();
        return;
    }
    if (state_ == before) return;
  }
}

}  // namespace bm
