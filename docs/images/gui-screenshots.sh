#!/usr/bin/env bash
# Remake the screenshots of docs/user-guide.md with the app itself (`blurmeter gui --screenshot`),
# against the simulated rig: the window at 1280x720 on a 1280x720 X screen (Xvfb, Qt's xcb
# platform, as a laptop shows it), or offscreen when Xvfb is not installed. Run from the
# repository root:
#   bash docs/images/gui-screenshots.sh
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BM="$ROOT/.venv/bin/blurmeter"
OUT="$ROOT/docs/images"
WORK="$(mktemp -d)"
XVFB_PID=""
trap 'rm -rf "$WORK"; [[ -n $XVFB_PID ]] && kill "$XVFB_PID"' EXIT
cd "$WORK"
if command -v Xvfb >/dev/null; then
  exec 3<> "$WORK/display"
  Xvfb -displayfd 3 -screen 0 1280x720x24 -nolisten tcp >/dev/null 2>&1 &
  XVFB_PID=$!
  until [[ -s "$WORK/display" ]]; do sleep 0.1; done
  export DISPLAY=":$(head -n1 "$WORK/display")" QT_QPA_PLATFORM=xcb
  unset WAYLAND_DISPLAY
else
  export QT_QPA_PLATFORM=offscreen
fi
cat > plan.toml <<'PLAN'
name = "sweep"
levels = "0.1:1.0:0.1"
per_level = 5
direction = "CW"
delay_ms = "auto"

[rig]
focus_ms = 50
release_ms = 20
PLAN
# A finished session and its model, for the browsing and estimate pictures.
"$BM" session run plan.toml --rig "sim://?speedup=max&seed=2" --camera sim --out finished --quiet >/dev/null
"$ROOT/.venv/bin/python" -c "from blurmeter.session import open_session; open_session('finished').model().save('model.json')"
# --after: how far the live session has got when the picture is taken (machine-dependent; the
# committed pictures were taken at 20 s on a busy 2-core machine, late in the sweep).
live=(--rig "sim://?speedup=max&seed=2" --camera sim --session plan.toml --model model.json --after "${AFTER:-20}")
shot() { "$BM" gui --settings "$WORK/gui-$1.ini" --screenshot "$OUT/gui-$1.png" "${@:2}"; }
shot window "${live[@]}"
shot rig "${live[@]}" --panel rig
shot session "${live[@]}" --panel session
shot log --rig "sim://?speedup=max&seed=2&unplug_after=12&replug_after=2" --camera sim --session plan.toml \
     --after 5 --panel log
shot camera --open finished --model model.json --panel camera --after 4
shot calibration --open finished --model model.json --panel calibration --after 4
shot pipeline --panel pipeline --after 2
