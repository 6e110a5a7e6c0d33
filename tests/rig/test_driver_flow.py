"""The driver never overruns the board's 64-byte receive buffer (issue 14, item 6).

The board's serial receive buffer holds 63 bytes and drops the rest silently (the firmware then
answers ``ERR,13,input lost``: docs/protocol.md section 4). The driver keeps that from happening
by having one request in flight at a time, however many threads use it, the heartbeat included:
the next line goes out only after the previous one's reply came back.
"""

from __future__ import annotations

import threading

from blurmeter.rig import open_rig
from blurmeter.rig.protocol import LINE_MAX


def test_threads_and_the_heartbeat_never_have_two_requests_in_flight():
    with open_rig("sim://?speedup=max&seed=11", heartbeat_s=0.05) as drv:
        lock = threading.Lock()
        flow = {"sent": 0, "answered": 0, "worst": 0, "worst_bytes": 0, "bytes": 0}
        write, handle = drv._ser.write, drv._handle_line

        def counting_write(data: bytes):
            with lock:
                flow["sent"] += data.count(b"\n")
                flow["bytes"] += len(data)
                flow["worst"] = max(flow["worst"], flow["sent"] - flow["answered"])
                flow["worst_bytes"] = max(flow["worst_bytes"], flow["bytes"])
            return write(data)

        def counting_handle(raw: bytes):
            if raw.startswith((b"OK,", b"ERR,")):
                with lock:
                    flow["answered"] += 1
                    flow["bytes"] = 0
            return handle(raw)

        # Installed under the driver's request lock, which a request holds until its reply is
        # in: so no reply to a request sent before the counting can be taken for a later one's.
        with drv._req_lock:
            drv._ser.write = counting_write
            drv._handle_line = counting_handle

        def hammer(i: int) -> None:
            for n in range(40):
                if n % 2:
                    drv.status()
                else:
                    drv.set("delay_ms", float(i * 100 + n))

        threads = [threading.Thread(target=hammer, args=(i,)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        drv.sleep(0.3)  # a few heartbeats on their own
        assert flow["sent"] >= 160
        assert flow["worst"] == 1, flow
        assert flow["worst_bytes"] <= LINE_MAX + 1, flow

