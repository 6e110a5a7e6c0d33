#!/usr/bin/env bash
# The main job: a complete simulated calibration session. The simulated rig (sim://, the
# firmware's own logic under a motor model) sweeps 0.0 ... 1.0 m/s; at each level it waits for a
# stable speed, the trigger delay is tuned automatically, the simulated camera renders each shot
# from the rig's true speed and marker position, every image is analysed as it arrives, and the
# finished session fits the MAQ -> velocity calibration on the speed the tachometer measured at
# each shot (the reference, docs/reference.md; not the level label) and prints its table.
# The same command with a real port and camera runs a real session:
#   blurmeter session run PLAN --rig /dev/ttyACM0 --camera folder:/path/to/tether
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/bootstrap.sh"
BM="$ROOT/.venv/bin/blurmeter"
OUT="$ROOT/runs/demo"
mkdir -p "$OUT"
cat > "$OUT/plan.toml" <<'PLAN'
name = "demo"
levels = "0:1:0.1"       # m/s, inclusive
per_level = 3
direction = "CW"
delay_ms = "auto"        # find the beam-break -> shutter delay that centres the marker
settle_timeout_s = 60
on_unstable = "skip"

[rig]                    # firmware settings pushed after every connect and reset
tol = 0.01               # the paper's stability tolerance, m/s
focus_ms = 100           # a phone-class camera focuses fast
release_ms = 50

[camera]
exposure_s = 0.0166667   # 1/60 s, the paper's exposure (Appendix H)

[pipeline]
preset = "reference"
PLAN
rm -rf "$OUT/session"
"$BM" session run "$OUT/plan.toml" --rig "sim://?speedup=max&seed=1" --camera sim --out "$OUT/session"
