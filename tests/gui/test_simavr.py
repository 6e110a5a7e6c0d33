"""The window against the real firmware in simavr (simavr://), in real time: kept short."""

from __future__ import annotations

import pytest

from ..rig.conftest import simavr_available
from .conftest import WAIT_MS


@pytest.fixture
def simavr_url():
    simavr_available()  # the rig tests' check: skip, or fail under BM_REQUIRE_SIM=1
    return "simavr://"


def test_firmware_in_simavr_spins_up_and_stop_halts(make_window, qtbot, simavr_url):
    win = make_window()
    win.rig_panel.set_port(simavr_url)
    with qtbot.waitSignal(win.rig.connected, timeout=WAIT_MS * 2):
        win.rig_panel.connect_button.click()
    assert "firmware" in win.log_panel.entries[-1].text or win.log_panel.count(contains="firmware") == 1
    win.rig_panel.speed.setValue(0.5)
    win.rig_panel.speed_button.click()
    # The firmware's own telemetry reaches the plot: the measured speed climbs towards 0.5 m/s.
    def plotted_max():
        y = win.rig_panel.measured_curve.getData()[1]
        return -1.0 if y is None or len(y) == 0 else float(y.max())

    qtbot.waitUntil(lambda: plotted_max() > 0.25, timeout=WAIT_MS * 2)
    _, measured = win.rig_panel.measured_curve.getData()
    _, target = win.rig_panel.target_curve.getData()
    assert target[-1] == pytest.approx(0.5) and measured.max() > 0.25
    win.stop_action.trigger()
    qtbot.waitUntil(lambda: win.log_panel.count(contains="motor halted") == 1, timeout=WAIT_MS)
    st = win.rig.driver.status()
    assert st.duty == 0 and st.target_mps == 0.0
