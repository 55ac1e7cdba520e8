"""Live input on loopback: two dv-processing NetworkWriters publish a simulated stereo recording at its
real rate; `run` consumes it and its maps equal the offline run on the same events and times."""

import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from hybridstereo.pipeline import DepthPipeline, LiveSourceError, open_live, parse_url, run
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity

pytest.importorskip("dv_processing")

T0 = 1_700_000_000_000_000  # absolute µs of the recording's t = 0
TIMES = tuple(range(100_000, 560_001, 50_000))

PUBLISHER = textwrap.dedent("""
    import os, sys, time
    import numpy as np
    import dv_processing as dv
    data = np.load(sys.argv[1])
    ports = [int(p) for p in sys.argv[2:4]]
    names = ("DAVIS346_00000499", "DAVIS346_00000500")
    writers = [dv.io.NetworkWriter("127.0.0.1", port, dv.io.Stream.EventStream(0, "events", name, (346, 260)))
               for port, name in zip(ports, names)]
    deadline = time.monotonic() + 10
    while any(w.getClientCount() == 0 for w in writers) and time.monotonic() < deadline:
        time.sleep(0.005)
    cams = [data["left"], data["right"]]
    if len(sys.argv) > 4:  # publish only [a, b) µs (absolute)
        a, b = int(sys.argv[4]), int(sys.argv[5])
        cams = [c[(c["t"] >= a) & (c["t"] < b)] for c in cams]
    t_first = min(int(c["t"][0]) for c in cams)
    start = time.perf_counter()
    for a in range(t_first, max(int(c["t"][-1]) for c in cams) + 1, 5_000):  # 5 ms packets at the real rate
        while (time.perf_counter() - start) * 1e6 < a + 5_000 - t_first:
            time.sleep(0.0005)
        for w, c in zip(writers, cams):
            part = c[(c["t"] >= a) & (c["t"] < a + 5_000)]
            if part.size:
                store = dv.EventStore()
                for t, x, y, p in zip(part["t"].tolist(), part["x"].tolist(), part["y"].tolist(), part["p"].tolist()):
                    store.push_back(t, x, y, bool(p))
                w.writeEvents(store)
    time.sleep(0.3)
    print(sum(len(c) for c in cams), flush=True)
    os._exit(0)  # a writer with connected clients waits for them on close: end as a camera unplugged would
""")


def _free_ports(n):
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


@pytest.fixture(scope="module")
def low_rate_pair():
    """0.6 s of blinking dots, ~54 k events/s per camera (≤ 0.3 Mev/s)."""
    disp = slanted_plane_disparity(260, 346, d0=10.0, dx=0.02, dy=0.0)
    return blinking_dot_pair(disp, duration_us=600_000, dot_density=0.005, rng=11)[:2]


def _publish(tmp_path, left, right, ports, offset=T0, part=()):
    path = tmp_path / "events.npz"
    fields = lambda s: np.rec.fromarrays([s.t + offset, s.x, s.y, s.p], names="t,x,y,p")  # noqa: E731
    np.savez(path, left=fields(left), right=fields(right))
    return subprocess.Popen([sys.executable, "-c", PUBLISHER, str(path), *map(str, ports), *map(str, part)],
                            stdout=subprocess.PIPE, text=True)


def test_live_maps_equal_the_offline_run(tmp_path, low_rate_pair):
    from hybridstereo.io.aedat4 import write_aedat4

    left, right = low_rate_pair
    ports = _free_ports(2)
    publisher = _publish(tmp_path, left, right, ports)
    try:
        result = run(f"tcp://127.0.0.1:{ports[0]}", tmp_path / "live", right=f"tcp://127.0.0.1:{ports[1]}",
                     method="sgbm", times_us=TIMES, window_us=50_000, t_offset_us=T0, outputs=("disparity",),
                     disconnect_timeout_s=0.5, realtime=False, keep_frames=True, echo=None)
        published = int(publisher.communicate(timeout=30)[0])
    finally:
        publisher.kill()
    live = result["live"]
    assert live["events_received"] == published == len(left) + len(right)
    # the run ends at its last output time, which may come before it sees the publishers close (measured: a
    # loaded machine counted 0, a quiet one 2); test_a_disconnect_is_survived_and_reported counts disconnects
    assert live["events_dropped"] == 0 and live["disconnects"] in (0, 1, 2)
    assert live["cameras"]["left"]["name"] == "DAVIS346_00000499"
    frames = result["frames"]
    assert [f.t_us for f in frames] == list(TIMES) and result["skipped"]["behind"] == 0  # --no-skip: every output
    assert all(f.latency_ms > 0 for f in frames)

    write_aedat4(tmp_path / "rec.aedat4", {"DAVIS346_00000499": left, "DAVIS346_00000500": right}, t_offset_us=T0)
    with DepthPipeline(tmp_path / "rec.aedat4", method="sgbm", times_us=TIMES, window_us=50_000,
                       left="00000499", right="00000500") as offline:
        expected = {f.t_us: f.disparity for f in offline}
    for f in frames:
        np.testing.assert_array_equal(f.disparity, expected[f.t_us])  # bit-exact: same events, same times


def test_a_source_that_is_not_there_is_named():
    (port,) = _free_ports(1)
    with pytest.raises(LiveSourceError, match=f"tcp://127.0.0.1:{port}: cannot connect"):
        open_live(f"tcp://127.0.0.1:{port}", f"tcp://127.0.0.1:{port}", connect_timeout_s=0.2)
    with pytest.raises(LiveSourceError, match="expected tcp://HOST:PORT"):
        parse_url("udp://1.2.3.4:5")


def test_a_disconnect_is_survived_and_reported(tmp_path, low_rate_pair):
    """The publisher goes away after 0.3 s and comes back with the rest: outputs go on, both counted."""
    import threading

    left, right = low_rate_pair
    ports = _free_ports(2)
    counts = []

    def publishers():
        for part in ((T0, T0 + 300_000), (T0 + 300_000, T0 + 600_000)):
            p = _publish(tmp_path, left, right, ports, part=part)
            try:
                counts.append(int(p.communicate(timeout=30)[0]))
            finally:
                p.kill()

    thread = threading.Thread(target=publishers)
    thread.start()
    try:
        result = run(f"tcp://127.0.0.1:{ports[0]}", None, right=f"tcp://127.0.0.1:{ports[1]}", method="sgbm",
                     rate_hz=10, window_us=50_000, t_offset_us=T0, disconnect_timeout_s=3.0, keep_frames=True,
                     echo=None)
    finally:
        thread.join(timeout=60)
    live = result["live"]
    assert live["disconnects"] == 4 and live["reconnects"] == 2  # each camera: gone, back, gone
    assert live["events_dropped"] == 0
    assert live["events_received"] == sum(counts)  # the second publisher waits for both readers (a camera would not)
    times = [f.t_us for f in result["frames"]]
    assert times and max(times) > 300_000  # outputs after the reconnect
    assert all((t - times[0]) % 100_000 == 0 for t in times)  # the rate grid on the event clock
    # outputs the run fell behind on were skipped and counted (the first ones may come before times[0])
    assert len(times) + result["skipped"]["behind"] >= len(range(times[0], max(times) + 1, 100_000))
