#include "rig.h"

#include "defaults.h"
#include "pgm.h"

namespace bm {

namespace {

const char kFaultNames[] BM_PROGMEM = {
    "NONE" BM_NEXT "WATCHDOG" BM_NEXT "STALL" BM_NEXT "OVERSPEED" BM_NEXT
    "STABLE_TIMEOUT" BM_NEXT "EDGE_TIMEOUT" BM_NEXT "NO_SHUTTER" BM_NEXT "GLITCH_SHOT"};

// Time one slot takes at mm/s (us), for a speed > 0.
uint32_t slotTimeUs(int32_t mmps) { return kSlotArcNm / (uint32_t)mmps; }

bool looksNumeric(const char* s) {
  char c = s[0];
  return (c >= '0' && c <= '9') || c == '-' || c == '+' || c == '.';
}

const char* dirName(bool ccw) { return ccw ? BM_PSTR("CCW") : BM_PSTR("CW"); }

}  // namespace

const char* faultName(Fault f) {
  if ((unsigned)f >= (unsigned)FAULT_COUNT) f = FAULT_NONE;
  return pgmNth(kFaultNames, (uint8_t)f);
}

Rig::Rig(Hal& hal) : hal_(hal), trig_(hal) {
  trig_.setListener(this);
  // status_ .. started_ are plain data starting at 0 / false / FAULT_NONE / ACT_NONE: one memset
  // instead of a store per field (flash is tight on the AVR).
  memset(&status_, 0, (size_t)((const char*)(&started_ + 1) - (const char*)&status_));
}

// ---- Lifecycle and clock ----------------------------------------------------------------------

void Rig::begin(uint32_t now_us) {
  settings_.loadDefaults();
  tune_.abort();
  // The motor model TUNE left in EEPROM, or the safe defaults (kDefaultMotorModel, defaults.h)
  // that loadDefaults() has set; applySettings() below hands it to the controller.
  MotorModel model;
  const RecordStatus record = loadMotorRecord(hal_, &model);
  if (record == RECORD_OK) applyMotorModel(model);
  tach_.reset();
  ctrl_.stopNow();
  gate_.reset();
  rx_.clear();
  applySettings();
  memset(&status_, 0, sizeof(status_));
  last_now_us_ = now_us;
  ms_accum_us_ = 0;
  last_ctrl_us_ = now_us;
  last_tel_ms_ = 0;
  last_rx_ms_ = 0;
  last_byte_ms_ = 0;
  stall_timing_ = false;
  duty_high_ = false;
  have_pending_ = false;
  watchdog_tripped_ = false;
  fault_latched_ = false;
  action_ = ACT_NONE;
  started_ = true;
  hal_.cancelShutter();
  hal_.setFocus(false);
  hal_.setMotor(0, false);
  sendBanner();
  // #TUNE goes out with the first poll(), after the glue's own boot lines (#RESET, #LCD), which
  // hosts expect right after the banner.
  record_info_ = (uint8_t)(record + 1);
  refreshStatus();
}

void Rig::advanceClock(uint32_t now_us) {
  uint32_t d = now_us - last_now_us_;
  // Callers may pass a timestamp slightly older than the last one (queued input): not time travel.
  if ((int32_t)d <= 0) return;
  last_now_us_ = now_us;
  ms_accum_us_ += d;
  status_.uptime_ms += ms_accum_us_ / 1000u;
  ms_accum_us_ %= 1000u;
}

// ---- Outputs ----------------------------------------------------------------------------------

// The banner is one compile-time string (flash): config.h's numbers are plain integer literals.
#define BM_STR_(x) #x
#define BM_STR(x) BM_STR_(x)
void Rig::sendBanner() {
  LineWriter w;
  w.putP(BM_PSTR("#BLURMETER," BM_FW_VERSION ",PROTO," BM_STR(BM_PROTO_VERSION) ",SLOTS," BM_STR(SLOTS_PER_REV)
                 ",RADIUS_MM," BM_STR(MARKER_RADIUS_MM)));
  hal_.sendLine(w.finish(false));
}
#undef BM_STR
#undef BM_STR_

// Not in poll() itself: a line buffer in poll()'s frame would sit under every path from it (the
// PlatformIO build's stack head-room fell from ~180 to 53 bytes).
void Rig::sendRecordInfo() {
  LineWriter w;
  w.putP(BM_PSTR("#TUNE")).fieldP(recordStatusName((RecordStatus)(record_info_ - 1)));
  hal_.sendLine(w.finish(false));
  record_info_ = 0;
}

void Rig::sendError(ErrorCode code, bool with_checksum) {
  LineWriter w;
  w.putP(BM_PSTR("ERR")).fieldUint((uint32_t)code).fieldP(errorText(code));
  hal_.sendLine(w.finish(with_checksum));
}

void Rig::beginEvent(LineWriter& w, const char* flash_name) {
  w.putP(BM_PSTR("EVT")).fieldUint(status_.uptime_ms).fieldP(flash_name);
}

void Rig::sendTelemetry() {
  LineWriter w;
  w.putP(BM_PSTR("TEL")).fieldUint(status_.uptime_ms);
  w.fieldFixed(ctrl_.targetMmps(), 3).fieldFixed(ctrl_.setpointMmps(), 3);
  w.fieldFixed(tach_.speedMmps(), 3).fieldUint(motorDuty());
  w.fieldP(dirName(ctrl_.ccw())).fieldUint(gate_.stable() ? 1 : 0);
  w.fieldP(triggerStateName(trig_.state()));
  hal_.sendLine(w.finish(false));
}

void Rig::sendEvent(const char* flash_name, const char* flash_arg) {
  LineWriter w;
  beginEvent(w, flash_name);
  w.fieldP(flash_arg);
  hal_.sendLine(w.finish(false));
}

void Rig::raiseFault(Fault f) {
  status_.last_fault = f;
  sendEvent(BM_PSTR("FAULT"), faultName(f));
}

void Rig::noteStable() {
  bool s = gate_.stable();
  if (s == status_.stable) return;
  status_.stable = s;
  sendEvent(BM_PSTR("STABLE"), s ? BM_PSTR("1") : BM_PSTR("0"));
}

void Rig::onTriggerState(TriggerState s) {
  status_.trigger = s;
  sendEvent(BM_PSTR("TRIG"), triggerStateName(s));
}

void Rig::onTriggerFault(TriggerFault f) {
  static_assert(FAULT_EDGE_TIMEOUT == FAULT_STABLE_TIMEOUT + 1 && FAULT_NO_SHUTTER == FAULT_STABLE_TIMEOUT + 2 &&
                    TRIG_FAULT_EDGE_TIMEOUT == TRIG_FAULT_STABLE_TIMEOUT + 1 &&
                    TRIG_FAULT_NO_SHUTTER == TRIG_FAULT_STABLE_TIMEOUT + 2,
                "the trigger's faults map onto the rig's in order");
  if (f < TRIG_FAULT_STABLE_TIMEOUT || f > TRIG_FAULT_NO_SHUTTER) return;
  raiseFault((Fault)(FAULT_STABLE_TIMEOUT + (f - TRIG_FAULT_STABLE_TIMEOUT)));
}

void Rig::onShot(const ShotRecord& shot) {
  LineWriter w;
  beginEvent(w, BM_PSTR("SHOT"));
  w.fieldUint(shot.seq).fieldFixed(tach_.speedMmps(), 3).fieldFixed(ctrl_.targetMmps(), 3);
  w.fieldFixed((int32_t)shot.delay_us, 3);
  w.fieldFixed((int32_t)(shot.start_us - shot.edge_us), 3);
  w.fieldP(shot.manual ? BM_PSTR("MANUAL") : BM_PSTR("AUTO"));
  // Protocol 2: the speed over the last slot interval before the shot (the one its edge ends, if
  // the rig has not confirmed that edge yet), which the one-revolution average lags behind.
  int32_t slot = tach_.lastSlotMmps();
  if (!shot.manual && have_pending_ && pending_rise_us_ == shot.edge_us && tach_.hasReference()) {
    const uint32_t period = shot.edge_us - tach_.lastEdgeUs();
    if (period >= TACH_MIN_INTERVAL_US) slot = Tachometer::slotMmps(period);
  }
  w.fieldFixed(slot, 3);
  hal_.sendLine(w.finish(false));
  status_.shot_count = shot.seq;
  if (!shot.manual && shot.edge_us == glitch_rise_us_ && tach_.rejectedEdges() != 0) {
    raiseFault(FAULT_GLITCH_SHOT);
  }
}

void Rig::refreshStatus() {
  status_.target_mmps = ctrl_.targetMmps();
  status_.setpoint_mmps = ctrl_.setpointMmps();
  status_.measured_mmps = tach_.speedMmps();
  status_.delay_us = (uint32_t)settings_.get(KEY_DELAY);
  status_.tol_mmps = settings_.get(KEY_TOL);
  status_.shot_count = trig_.shotCount();
  status_.shots_remaining = trig_.shotsRemaining();
  status_.duty = motorDuty();
  status_.trigger = trig_.state();
  status_.ccw = ctrl_.ccw();
  status_.target_ccw = ctrl_.targetCcw();
  status_.stable = gate_.stable();
  status_.fault_latched = fault_latched_;
  status_.laser = settings_.get(KEY_LASER) != 0;
  status_.focus = !(trig_.state() == TRIG_IDLE || trig_.state() == TRIG_ARMED);
}

// ---- Settings ---------------------------------------------------------------------------------

void Rig::applySettings() {
  ControllerGains g;
  g.ramp_mmps_per_s = settings_.get(KEY_RAMP);
  g.max_speed_mmps = settings_.get(KEY_MAX_SPEED);
  g.max_duty = (uint8_t)settings_.get(KEY_MAX_DUTY);
  ctrl_.setGains(g);
  MotorModel m;
  m.gain_umps_per_count = settings_.get(KEY_MOTOR_GAIN);
  m.deadband_mcounts = settings_.get(KEY_MOTOR_DEADBAND);
  m.tau_ms = (uint16_t)settings_.get(KEY_MOTOR_TAU);
  ctrl_.setMotorModel(m);
  // Lowering max_speed may have clamped the target; keep GET,speed truthful.
  settings_.set(KEY_SPEED, ctrl_.targetMmps());

  tach_.configure((uint8_t)settings_.get(KEY_TACH_N), (uint32_t)settings_.get(KEY_TACH_TO),
                  (uint8_t)settings_.get(KEY_GLITCH));
  gate_.configure(settings_.get(KEY_TOL), (uint16_t)settings_.get(KEY_HOLD_N),
                  (uint32_t)settings_.get(KEY_HOLD_MS));

  TriggerTiming t;
  t.delay_us = (uint32_t)settings_.get(KEY_DELAY);
  t.focus_lead_us = (uint32_t)settings_.get(KEY_FOCUS) * 1000UL;
  t.pulse_us = (uint32_t)settings_.get(KEY_PULSE);
  t.release_us = (uint32_t)settings_.get(KEY_RELEASE) * 1000UL;
  t.stable_timeout_us = (uint32_t)settings_.get(KEY_STABLE_TO) * 1000UL;
  t.edge_timeout_us = (uint32_t)settings_.get(KEY_EDGE_TO) * 1000UL;
  trig_.setTiming(t);

  hal_.setLaser(settings_.get(KEY_LASER) != 0);
}

void Rig::applyMotorModel(const MotorModel& m) {
  settings_.set(KEY_MOTOR_GAIN, m.gain_umps_per_count);
  settings_.set(KEY_MOTOR_DEADBAND, m.deadband_mcounts);
  settings_.set(KEY_MOTOR_TAU, m.tau_ms);
}

// Whether a command that moves the rod or starts a sequence may run now: not with a latched fault,
// not during TUNE, and (`idle_trigger`) not while a shot sequence runs.
ErrorCode Rig::mayStart(bool idle_trigger) const {
  if (fault_latched_) return ERR_FAULT;
  if ((idle_trigger && !trig_.idle()) || tune_.running()) return ERR_BUSY;
  return ERR_NONE;
}

// Whether the rig may go to `mmps` now (SPEED, SET speed and the legacy line alike).
ErrorCode Rig::checkSpeed(int32_t mmps) const {
  if (mmps > settings_.get(KEY_MAX_SPEED)) return ERR_OUT_OF_RANGE;
  if (mmps > 0 && fault_latched_) return ERR_FAULT;
  if (mmps > 0 && tune_.running()) return ERR_BUSY;
  return ERR_NONE;
}

ErrorCode Rig::applySpeed(int32_t mmps) {
  const ErrorCode e = checkSpeed(mmps);
  if (e != ERR_NONE) return e;
  // A host that asks for speed 0 during TUNE wants the motor off: that ends the test, like STOP.
  if (tune_.running()) action_ = ACT_STOP;
  settings_.set(KEY_SPEED, mmps);
  ctrl_.setTarget(mmps, ctrl_.targetCcw());
  // A shot waiting for a speed that is no longer coming would keep the focus line on until its
  // stable timeout (for ever with stable_to_ms 0).
  if (mmps == 0 && !trig_.idle()) action_ = ACT_ABORT;
  return ERR_NONE;
}

ErrorCode Rig::doSetKey(SettingKey k, const char* text, LineWriter& out) {
  int32_t v = 0;
  ErrorCode e = Settings::parse(k, text, &v);
  if (e != ERR_NONE) return e;
  if (k == KEY_SPEED) {
    e = applySpeed(v);
    if (e != ERR_NONE) return e;
  } else {
    settings_.set(k, v);
    applySettings();
  }
  out.fieldFixed(settings_.get(k), Settings::decimals(k));
  return ERR_NONE;
}

// req has its 4 fields (dispatch checked the count).
ErrorCode Rig::doLegacy(Request& req, LineWriter& out) {
  int32_t delay = 0, vref = 0, rate = 0, speed = 0;
  ErrorCode e;
  // Validate every field before changing anything: a bad line must not half-apply.
  if ((e = Settings::parse(KEY_DELAY, req.field[0], &delay)) != ERR_NONE) return e;
  if ((e = Settings::parse(KEY_VREF, req.field[1], &vref)) != ERR_NONE) return e;
  if ((e = Settings::parse(KEY_PULSE_RATE, req.field[2], &rate)) != ERR_NONE) return e;
  if ((e = Settings::parse(KEY_SPEED, req.field[3], &speed)) != ERR_NONE) return e;
  if (speed == 0 && rate > 0) {
    // pulses/s x slot arc = marker speed. rate is pulses per 1000 s (<= 1e6), split so the
    // 32-bit products stay in range: um/s = (rate/1000)*arc_um + (rate%1000)*arc_um/1000.
    const uint32_t r = (uint32_t)rate;
    const uint32_t umps = (r / 1000u) * kSlotArcUm + (r % 1000u) * kSlotArcUm / 1000u;
    speed = (int32_t)((umps + 500u) / 1000u);
  }
  if ((e = checkSpeed(speed)) != ERR_NONE) return e;
  settings_.set(KEY_DELAY, delay);
  settings_.set(KEY_VREF, vref);
  settings_.set(KEY_PULSE_RATE, rate);
  applySettings();
  applySpeed(speed);
  out.fieldFixed(delay, 3).fieldFixed(vref, 3).fieldFixed(rate, 3).fieldFixed(speed, 3);
  return ERR_NONE;
}

// ---- Commands ---------------------------------------------------------------------------------

void Rig::handleLine(char* line) {
  Request req;
  ErrorCode e = parseRequest(line, &req);
  if (e != ERR_NONE) {
    sendError(e, req.checksummed);
    return;
  }
  action_ = ACT_NONE;
  {
    // Scoped so the reply buffer is off the stack before the action writes its events.
    LineWriter out;
    e = dispatch(req, out);
    if (e != ERR_NONE) {
      action_ = ACT_NONE;
      sendError(e, req.checksummed);
      return;
    }
    hal_.sendLine(out.finish(req.checksummed));
  }
  runAction();
  refreshStatus();
}

namespace {

// The arguments each command takes after its name, in Command order: the fewest in the low
// nibble, the most in the high one. Checked before anything else (ERR_ARG_COUNT), one table
// instead of a comparison in every case (flash).
#define BM_ARGS(lo, hi) (uint8_t)((hi) << 4 | (lo))
const uint8_t kArgCounts[CMD_COUNT] BM_PROGMEM = {
    0,             // NONE (never dispatched)
    BM_ARGS(0, 0), // PING
    BM_ARGS(0, 0), // VER
    BM_ARGS(1, 1), // SPEED
    BM_ARGS(1, 1), // DIR
    BM_ARGS(1, 1), // DELAY
    BM_ARGS(1, 1), // FOCUS
    BM_ARGS(1, 1), // PULSE
    BM_ARGS(0, 1), // ARM
    BM_ARGS(0, 0), // FIRE
    BM_ARGS(0, 0), // ABORT
    BM_ARGS(0, 0), // STOP
    BM_ARGS(0, 0), // HALT
    BM_ARGS(0, 0), // CLEAR
    BM_ARGS(0, 0), // STATUS
    BM_ARGS(1, 1), // GET
    BM_ARGS(2, 2), // SET
    BM_ARGS(0, 0), // TUNE
    BM_ARGS(3, 3), // LEGACY: delay_ms,vref,pulse_rate,target_speed (the first is the "name")
};
#undef BM_ARGS

}  // namespace

ErrorCode Rig::dispatch(Request& req, LineWriter& out) {
  const uint8_t nargs = (uint8_t)(req.count - 1);
  const char* arg1 = req.count > 1 ? req.field[1] : "";
  Command cmd = looksNumeric(req.field[0]) ? CMD_LEGACY : lookupCommand(req.field[0]);
  if (cmd == CMD_NONE) return ERR_UNKNOWN_COMMAND;
  const uint8_t args = pgmByte(&kArgCounts[cmd]);
  if (nargs < (args & 15) || nargs > (args >> 4)) return ERR_ARG_COUNT;
  out.putP(BM_PSTR("OK")).fieldP(commandName(cmd));

  ErrorCode e;
  switch (cmd) {
    case CMD_PING:
      return ERR_NONE;
    case CMD_VER:
      out.fieldP(BM_PSTR(BM_FW_VERSION)).fieldUint(BM_PROTO_VERSION);
      return ERR_NONE;
    case CMD_SPEED:
      return doSetKey(KEY_SPEED, arg1, out);
    case CMD_DELAY:
      return doSetKey(KEY_DELAY, arg1, out);
    case CMD_FOCUS:
      return doSetKey(KEY_FOCUS, arg1, out);
    case CMD_PULSE:
      return doSetKey(KEY_PULSE, arg1, out);
    case CMD_DIR: {
      bool ccw;
      if (equalsIgnoreCase(arg1, "CW")) {
        ccw = false;
      } else if (equalsIgnoreCase(arg1, "CCW")) {
        ccw = true;
      } else {
        return ERR_BAD_ARGUMENT;
      }
      if ((e = mayStart(false)) != ERR_NONE) return e;
      // Reversing passes through zero: an armed shot could only wait for its timeout.
      if (ccw != ctrl_.targetCcw() && !trig_.idle()) action_ = ACT_ABORT;
      ctrl_.setTarget(ctrl_.targetMmps(), ccw);
      out.fieldP(dirName(ccw));
      return ERR_NONE;
    }
    case CMD_ARM: {
      int32_t shots = settings_.get(KEY_SHOTS);
      if (nargs == 1) {
        if ((e = Settings::parse(KEY_SHOTS, arg1, &shots)) != ERR_NONE) return e;
      }
      if ((e = mayStart(true)) != ERR_NONE) return e;
      if (ctrl_.targetMmps() <= 0) return ERR_BAD_STATE;
      action_ = ACT_ARM;
      action_shots_ = (uint16_t)shots;
      out.fieldUint((uint32_t)shots);
      return ERR_NONE;
    }
    case CMD_FIRE: {
      TriggerState s = trig_.state();
      if (s == TRIG_DELAY || s == TRIG_SHUTTER || s == TRIG_RELEASE || tune_.running()) return ERR_BUSY;
      action_ = ACT_FIRE;
      return ERR_NONE;
    }
    case CMD_ABORT:
      action_ = ACT_ABORT;
      return ERR_NONE;
    case CMD_STOP:
      action_ = ACT_STOP;
      return ERR_NONE;
    case CMD_HALT:
      action_ = ACT_HALT;
      return ERR_NONE;
    case CMD_CLEAR:
      fault_latched_ = false;
      status_.last_fault = FAULT_NONE;
      return ERR_NONE;
    case CMD_STATUS:
      out.fieldFixed(ctrl_.targetMmps(), 3).fieldFixed(tach_.speedMmps(), 3);
      out.fieldUint(motorDuty()).fieldP(dirName(ctrl_.targetCcw()));
      out.fieldUint(gate_.stable() ? 1 : 0).fieldP(triggerStateName(trig_.state()));
      out.fieldUint(trig_.shotCount()).fieldUint(trig_.shotsRemaining());
      out.fieldP(faultName(status_.last_fault));
      return ERR_NONE;
    case CMD_GET: {
      SettingKey k = Settings::lookup(arg1);
      if (k == KEY_COUNT) return ERR_UNKNOWN_KEY;
      SettingInfo info;
      Settings::info(k, &info);
      out.field(info.name).fieldFixed(settings_.get(k), info.decimals);
      return ERR_NONE;
    }
    case CMD_SET: {
      SettingKey k = Settings::lookup(arg1);
      if (k == KEY_COUNT) return ERR_UNKNOWN_KEY;
      SettingInfo info;
      Settings::info(k, &info);
      out.field(info.name);
      return doSetKey(k, req.field[2], out);
    }
    case CMD_TUNE:
      // From rest only, with the trigger idle; 0.3 m/s of max_speed leaves the test its two levels.
      if ((e = mayStart(true)) != ERR_NONE) return e;
      if (ctrl_.targetMmps() > 0 || ctrl_.duty() > 0 || tach_.speedMmps() > 0 ||
          settings_.get(KEY_MAX_SPEED) < 300 || settings_.get(KEY_MAX_DUTY) == 0) {
        return ERR_BAD_STATE;
      }
      action_ = ACT_TUNE;
      return ERR_NONE;
    case CMD_LEGACY:
      return doLegacy(req, out);
    default:
      return ERR_UNKNOWN_COMMAND;
  }
}

void Rig::runAction() {
  Action a = action_;
  action_ = ACT_NONE;
  switch (a) {
    case ACT_ARM:
      trig_.arm(action_shots_, last_now_us_);
      break;
    case ACT_FIRE:
      trig_.fire(last_now_us_);
      break;
    case ACT_ABORT:
      trig_.abort();
      break;
    case ACT_STOP:
      stopMotor(STOP_RAMP);
      break;
    case ACT_HALT:
      stopMotor(STOP_NOW);
      break;
    case ACT_TUNE:
      tune_.start(last_now_us_, (uint8_t)settings_.get(KEY_MAX_DUTY), settings_.get(KEY_MAX_SPEED));
      break;
    default:
      break;
  }
}

void Rig::stopMotor(StopMode mode) {
  trig_.abort();
  if (tune_.running()) {
    tune_.abort();
    tuneStep(last_now_us_);  // duty 0, EVT TUNE_FAIL,ABORTED
  }
  if (mode == STOP_NOW) {
    ctrl_.stopNow();
    hal_.setMotor(0, ctrl_.ccw());
  } else if (mode == STOP_SAFE) {
    ctrl_.safeStop();
  } else {
    ctrl_.setTarget(0, ctrl_.targetCcw());
  }
  settings_.set(KEY_SPEED, 0);
  stall_timing_ = false;
  duty_high_ = false;
  // Not stable any more, at once: nothing may be timed from a speed that is being abandoned.
  gate_.reset();
  noteStable();
}

// ---- Inputs -----------------------------------------------------------------------------------

void Rig::onByte(char c, uint32_t now_us) {
  if (!started_) return;
  advanceClock(now_us);
  last_byte_ms_ = status_.uptime_ms;
  LineAssembler::Result r = rx_.push(c);
  if (r == LineAssembler::NONE) return;
  // Any complete line, even a bad one, proves the host is alive.
  last_rx_ms_ = status_.uptime_ms;
  watchdog_tripped_ = false;
  switch (r) {
    case LineAssembler::LINE:
      handleLine(rx_.line());
      break;
    case LineAssembler::TOO_LONG:
      sendError(ERR_LINE_TOO_LONG, false);
      break;
    case LineAssembler::BAD_CHAR:
      sendError(ERR_BAD_CHARACTER, false);
      break;
    case LineAssembler::LOST:
      sendError(ERR_INPUT_LOST, false);
      break;
    default:
      break;
  }
}

void Rig::onInputLost(bool drained) {
  if (!started_) return;
  if (drained && rx_.idle()) {
    sendError(ERR_INPUT_LOST, false);
    return;
  }
  rx_.markLost();
}

void Rig::onBeamBreak(uint32_t edge_us) {
  if (!started_) return;
  // A second rising edge without a falling one in between (an edge lost in a full queue): the
  // first pulse lasted at least until this one.
  if (have_pending_) confirmRise(pending_rise_us_);
  pending_rise_us_ = edge_us;
  have_pending_ = true;
}

void Rig::onBeamRelease(uint32_t edge_us) {
  if (!started_) return;
  if (!have_pending_) {
    // The end of a long beam break already confirmed by time.
    if (tach_.hasReference()) {
      tach_.notePulse(edge_us - tach_.lastEdgeUs());
      stall_since_us_ = edge_us;
    }
    return;
  }
  have_pending_ = false;
  const uint32_t width = edge_us - pending_rise_us_;
  if (width < tach_.minPulseUs()) {
    // A glitch: neither a speed reading nor a shot edge. The glue has already cancelled a shot it
    // had started from it, unless the shutter was open already (a delay shorter than the glitch).
    // A shot timed from it is flagged here or, if confirmed only later, by onShot().
    tach_.noteGlitch();
    glitch_rise_us_ = pending_rise_us_;
    const ShotRecord& last = trig_.lastShot();
    if (last.seq != 0 && !last.manual && last.edge_us == glitch_rise_us_) {
      raiseFault(FAULT_GLITCH_SHOT);
    }
    return;
  }
  confirmRise(pending_rise_us_);
  tach_.notePulse(width);
  stall_since_us_ = edge_us;
}

void Rig::confirmRise(uint32_t edge_us) {
  have_pending_ = false;
  if (!tach_.onEdge(edge_us)) return;
  // The controller compares the slot this edge ends (0: none, a restart) with its model.
  ctrl_.onSlot(tach_.lastPeriodUs(), (int32_t)(edge_us - last_ctrl_us_));
  // Restart the stall clock at the edge: the rod moves.
  stall_since_us_ = edge_us;
  if (ctrl_.onTarget()) {
    gate_.update(ctrl_.targetMmps(), tach_.speedMmps(), edge_us);
  } else {
    gate_.reset();
  }
  noteStable();
  tune_.onEdge(edge_us);
  if (settings_.get(KEY_BEAM_EVT)) {
    LineWriter w;
    beginEvent(w, BM_PSTR("BEAM"));
    w.fieldUint(edge_us);
    hal_.sendLine(w.finish(false));
  }
  if (gate_.stable()) trig_.onEdge(edge_us);
  refreshStatus();
}

void Rig::onShutterFired(uint32_t start_us) {
  if (!started_) return;
  trig_.onShutterFired(start_us);
  refreshStatus();
}

void Rig::onButton(bool pressed, uint32_t now_us) {
  if (!started_) return;
  advanceClock(now_us);
  // Every report is an edge of the contact (the glue queues each change), so a repeat of the
  // level already seen still restarts the debounce: the contact opened and closed in between
  // (edges merged by a full queue, or a bounce shorter than the interrupt's latency).
  button_raw_ = pressed;
  button_change_us_ = now_us;
}

void Rig::buttonStep(uint32_t now_us) {
  if (button_raw_ != button_state_ &&
      (int32_t)(now_us - button_change_us_) >= (int32_t)BUTTON_DEBOUNCE_MS * 1000L) {
    button_state_ = button_raw_;
    if (button_state_) {
      button_down_us_ = button_change_us_;
      button_long_done_ = false;
    } else if (!button_long_done_) {
      sendEvent(BM_PSTR("BUTTON"), BM_PSTR("SHORT"));
      TriggerState s = trig_.state();
      if (s == TRIG_IDLE) {
        if (!fault_latched_ && ctrl_.targetMmps() > 0) {
          trig_.arm((uint16_t)settings_.get(KEY_SHOTS), now_us);
        }
      } else if (s == TRIG_ARMED || s == TRIG_FOCUS || s == TRIG_WAIT_STABLE ||
                 s == TRIG_WAIT_EDGE) {
        trig_.fire(now_us);
      }
    }
  }
  if (button_state_ && !button_long_done_ &&
      (uint32_t)(now_us - button_down_us_) >= (uint32_t)BUTTON_LONG_MS * 1000UL) {
    button_long_done_ = true;
    sendEvent(BM_PSTR("BUTTON"), BM_PSTR("LONG"));
    stopMotor(STOP_RAMP);
  }
}

// ---- Periodic work ----------------------------------------------------------------------------

// TUNE drives the motor itself (open loop) while it runs; the controller stays at rest meanwhile.
// Its end (done, failed or aborted) is one event.
void Rig::tuneStep(uint32_t now_us) {
  uint8_t duty;
  MotorModel m;
  const MotorTune::Outcome o = tune_.update(now_us, &duty, &m);
  hal_.setMotor(duty, ctrl_.targetCcw());
  if (o == MotorTune::TUNE_RUNNING) return;
  ctrl_.setRodSpeed(tach_.lastSlotMmps());
  ctrl_.onSlot(0, (int32_t)(tach_.lastEdgeUs() - now_us));
  LineWriter w;
  if (o == MotorTune::TUNE_DONE) {
    applyMotorModel(m);
    applySettings();
    beginEvent(w, BM_PSTR("TUNED"));
    w.fieldFixed(m.gain_umps_per_count, 3).fieldFixed(m.deadband_mcounts, 3).fieldUint(m.tau_ms);
  } else {
    beginEvent(w, BM_PSTR("TUNE_FAIL"));
    w.fieldP(MotorTune::failureName(tune_.failure()));
  }
  hal_.sendLine(w.finish(false));
  // After the event: on the AVR this waits ~3.4 ms per changed byte, with the motor off.
  if (o == MotorTune::TUNE_DONE) saveMotorRecord(hal_, m);
}

void Rig::controlStep() {
  if (tune_.running()) {
    tuneStep(last_now_us_);
    return;
  }
  // The tachometer's timeout outlasts two slots at the setpoint: at 0.05 m/s a slot takes 3.14 s,
  // longer than the 3 s default, which cleared every period before the next one came (no speed
  // reading at all, and the stall rule lost the period it judges by: a jam took 8-9 s to report).
  uint32_t to_ms = (uint32_t)settings_.get(KEY_TACH_TO);
  const int32_t sp = ctrl_.setpointMmps();
  if (sp > 0 && 2u * (slotTimeUs(sp) / 1000u) > to_ms) to_ms = 2u * (slotTimeUs(sp) / 1000u);
  tach_.setTimeoutMs(to_ms);
  uint8_t duty = ctrl_.update(tach_.fastSpeedMmps());
  hal_.setMotor(duty, ctrl_.ccw());
}

void Rig::checkSafety(uint32_t now_us) {
  const bool running = ctrl_.targetMmps() > 0 || ctrl_.setpointMmps() > 0 || ctrl_.duty() > 0 ||
                       tune_.running();

  const uint32_t wdog = (uint32_t)settings_.get(KEY_WDOG);
  if (wdog != 0 && running && !watchdog_tripped_ &&
      (uint32_t)(status_.uptime_ms - last_rx_ms_) > wdog) {
    watchdog_tripped_ = true;
    raiseFault(FAULT_WATCHDOG);
    stopMotor(STOP_SAFE);
  }

  const bool driving = ctrl_.duty() > 0 && ctrl_.setpointMmps() > 0;
  if (settings_.get(KEY_STALL_MS) != 0 && driving) {
    if (!stall_timing_) {
      stall_timing_ = true;
      stall_since_us_ = now_us;
    } else if (stalled(now_us)) {
      fault_latched_ = true;
      raiseFault(FAULT_STALL);
      stopMotor(STOP_NOW);
    }
  } else {
    stall_timing_ = false;
    duty_high_ = false;
  }

  // Only while the motor drives the rod: after a fault (and CLEAR) a rod that is still coasting
  // down from an overspeed is not a new one.
  const int32_t over = settings_.get(KEY_OVERSPEED);
  if (over > 0 && (driving || tune_.running()) && tach_.speedMmps() > over && !fault_latched_) {
    fault_latched_ = true;
    raiseFault(FAULT_OVERSPEED);
    stopMotor(STOP_NOW);
  }
}

// Two rules; the first one to fire wins. (1) Running on target with the rod measured turning: the
// next beam transition is overdue STALL_GAP_MARGIN_MS after it was due at the lowest of the
// setpoint, the last slot speed and the speed the controller expects. Beam clear: the next rise is due one slot after the last rise
// (judging from the fall with the measured share instead tripped a rod slowing 0.2 -> 0.05 m/s,
// whose share, measured against the faster period before it, was 36 % instead of 30 %).
// Interrupted: the fall is due halfway between the measured share and a whole slot after the rise.
// A jam at 0.05 m/s is seen 2.45 s after the last transition at the latest, 0.4 s at 1 m/s. (2) Any
// time the motor drives, from rest included: the duty has been at least stall_duty (or max_duty
// if that is lower) for stall_ms and no transition came in that time. Below that duty a rod that
// does not turn is "not moving yet" (static friction above the model's deadband): the
// controller's breakaway search raises the duty until it turns or reaches stall_duty, which is
// above every family motor's deadband. (A rule "no transition for stall_ms plus two slot times
// whatever the duty" faulted every 40-count-deadband motor during its spin-up.)
// stall_since_us_ is the later of the drive start and the last transition.
bool Rig::stalled(uint32_t now_us) {
  const uint32_t quiet = now_us - stall_since_us_;
  if ((int32_t)quiet <= 0) return false;
  if (ctrl_.onTarget() && tach_.lastPeriodUs() != 0) {
    // The speed the rod should have: the lowest of the setpoint, the last slot's and what the
    // controller expects (it may be slowing the rod itself after it learned a surplus).
    int32_t v = ctrl_.setpointMmps();
    const int32_t slot = tach_.lastSlotMmps();
    if (slot < v) v = slot;
    if (ctrl_.expectedMmps() < v) v = ctrl_.expectedMmps();
    if (v > 0) {
      uint32_t due = slotTimeUs(v);  // arc_nm / v_mmps is us
      const uint32_t rise = tach_.lastEdgeUs();
      const uint32_t share = tach_.pulseSharePermille();
      if (stall_since_us_ == rise && share != 0) due = due / 2000u * (share + 1000u);
      if ((uint32_t)(now_us - rise) > due + (uint32_t)STALL_GAP_MARGIN_MS * 1000UL) return true;
    }
  }
  int32_t duty_min = settings_.get(KEY_STALL_DUTY);
  const int32_t max_duty = settings_.get(KEY_MAX_DUTY);
  if (max_duty > 0 && max_duty < duty_min) duty_min = max_duty;
  if (ctrl_.duty() < duty_min) {
    duty_high_ = false;
    return false;
  }
  if (!duty_high_) {
    duty_high_ = true;
    duty_high_since_us_ = now_us;
  }
  const uint32_t stall_us = (uint32_t)settings_.get(KEY_STALL_MS) * 1000UL;
  return quiet > stall_us && (uint32_t)(now_us - duty_high_since_us_) > stall_us;
}

void Rig::poll(uint32_t now_us) {
  if (!started_) return;
  advanceClock(now_us);
  if (record_info_) sendRecordInfo();
  // A torn line whose end was dropped too would join the host's next request: a host's bytes of
  // one line come back to back, so one silent for INPUT_LOST_IDLE_MS is given up now.
  if (rx_.tornPending() && status_.uptime_ms - last_byte_ms_ >= INPUT_LOST_IDLE_MS) {
    rx_.clear();
    sendError(ERR_INPUT_LOST, false);
  }

  if (have_pending_ &&
      (uint32_t)(now_us - pending_rise_us_) >= tach_.minPulseUs() + BEAM_CONFIRM_MARGIN_US) {
    confirmRise(pending_rise_us_);
  }
  // A rising edge still proving itself is a slot the rod has (very likely) passed: the decay
  // bound and the timeout are judged at that edge, not later.
  if (tach_.poll(have_pending_ ? pending_rise_us_ : now_us)) {
    // The timeout is a reading too: "no rotation" must break a stable streak.
    if (ctrl_.onTarget()) {
      gate_.update(ctrl_.targetMmps(), 0, now_us);
    } else {
      gate_.reset();
    }
  }
  if (!ctrl_.onTarget()) gate_.reset();
  gate_.poll(now_us);
  noteStable();

  const uint32_t period_us = (uint32_t)CONTROL_PERIOD_MS * 1000UL;
  uint32_t since = now_us - last_ctrl_us_;
  if ((int32_t)since >= (int32_t)period_us) {
    // The steps stay on a 20 ms grid, the controller's model's clock (one step per pass, so a late
    // pass is caught up by the next ones); after a long gap (the glue blocked on I2C) the grid
    // restarts at now instead of racing through the missed steps.
    last_ctrl_us_ = since > 4 * period_us ? now_us : last_ctrl_us_ + period_us;
    controlStep();
  }

  checkSafety(now_us);
  trig_.update(now_us, ctrl_.onTarget() && ctrl_.targetMmps() > 0, gate_.stable(),
               tach_.plausibleEdgeUs(now_us), tach_.minPulseUs());
  buttonStep(now_us);

  const uint32_t tel = (uint32_t)settings_.get(KEY_TEL);
  if (tel != 0 && (uint32_t)(status_.uptime_ms - last_tel_ms_) >= tel) {
    last_tel_ms_ = status_.uptime_ms;
    sendTelemetry();
  }
  refreshStatus();
}

}  // namespace bm
