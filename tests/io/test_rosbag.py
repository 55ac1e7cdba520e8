"""ROS bags: files built with rosbags' own writer and serializer read back exactly; our writer round-trips."""

import numpy as np
import pytest
from rosbags import rosbag1, rosbag2

from hybridstereo.io import RecordingError, open
from hybridstereo.io.rosbag import EVENT_ARRAY_MSG, BagWriter, encode_event_array, typestore, write_bag

T0_US = 1_650_000_000_123_456


def third_party_bag(path, ros, streams, *, images=(), per_message=700, frame_id="davis", storage=None):
    """Messages built as rosbags objects and serialized by rosbags itself."""
    store = typestore(ros)
    Event = store.types["dvs_msgs/msg/Event"]
    EventArray = store.types["dvs_msgs/msg/EventArray"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Image = store.types["sensor_msgs/msg/Image"]
    ser = store.serialize_ros1 if ros == "ros1" else store.serialize_cdr
    hdr = (lambda sec, nsec, seq: Header(seq=seq, stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id)) \
        if ros == "ros1" else (lambda sec, nsec, seq: Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id))
    if ros == "ros1":
        writer = rosbag1.Writer(path)
    else:
        writer = rosbag2.Writer(path, version=9, storage_plugin=storage or rosbag2.StoragePlugin.SQLITE3)
    writer.open()
    msgs = []
    for topic, s in streams.items():
        conn = writer.add_connection(topic, "dvs_msgs/msg/EventArray", typestore=store)
        for k, a in enumerate(range(0, len(s), per_message)):
            part = s[a:a + per_message]
            evs = [Event(x=int(x), y=int(y), ts=Time(sec=int(t // 10**6), nanosec=int(t % 10**6) * 1000),
                         polarity=bool(p)) for x, y, t, p in zip(part.x, part.y, part.t + T0_US, part.p)]
            last = int(part.t[-1]) + T0_US
            msg = EventArray(header=hdr(last // 10**6, (last % 10**6) * 1000, k), height=s.height, width=s.width,
                             events=evs)
            msgs.append((last * 1000, conn, ser(msg, "dvs_msgs/msg/EventArray")))
    for topic, frames in images:
        conn = writer.add_connection(topic, "sensor_msgs/msg/Image", typestore=store)
        for k, (t, img) in enumerate(frames):
            t_abs = t + T0_US
            msg = Image(header=hdr(t_abs // 10**6, (t_abs % 10**6) * 1000, k), height=img.shape[0],
                        width=img.shape[1], encoding="mono8", is_bigendian=0, step=img.shape[1],
                        data=img.ravel())
            msgs.append((t_abs * 1000, conn, ser(msg, "sensor_msgs/msg/Image")))
    msgs.sort(key=lambda m: m[0])
    for stamp, conn, data in msgs:
        writer.write(conn, stamp, data)
    writer.close()


@pytest.mark.parametrize("ros", ["ros1", "ros2"])
def test_rosbags_written_bag_reads_exactly(tmp_path, make_stream, ros):
    left, right = make_stream(2500, seed=1, t0=30), make_stream(2000, seed=2, t0=0)
    img = (np.arange(260 * 346) % 251).astype(np.uint8).reshape(260, 346)
    path = tmp_path / ("rec.bag" if ros == "ros1" else "rec")
    third_party_bag(path, ros, {"/dvs/left/events": left, "/dvs/right/events": right},
                    images=[("/dvs/left/image_raw", [(1000, img), (40_000, img[::-1].copy())])])
    with open(path) as rec:
        assert rec.format == f"{ros}-bag"
        assert rec.cameras == ("/dvs/left/events", "/dvs/right/events")
        assert rec.sensor_size == (346, 260)
        assert rec.t_offset_us == T0_US + min(left.t[0], right.t[0], 1000)  # earliest event or image
        shift = rec.t_offset_us - T0_US
        for name, s in (("left", left), ("right", right), ("/dvs/left/events", left)):
            back = rec.events(name)
            np.testing.assert_array_equal(back.t + shift, s.t)
            np.testing.assert_array_equal(back.x, s.x)
            np.testing.assert_array_equal(back.y, s.y)
            np.testing.assert_array_equal(back.p, s.p)
        for a, b in ((0, 10_000), (33_333, 99_999), (150_000, 150_001), (-5, 5)):
            np.testing.assert_array_equal(rec.events("left", a, b).t + shift, left.window(a + shift, b + shift).t)
        frames = rec.frames("left")
        assert [t + shift for t, _ in frames] == [1000, 40_000]
        np.testing.assert_array_equal(frames[1][1], img[::-1])
        assert rec.frames("right") == []


@pytest.mark.parametrize("ros", ["ros1", "ros2"])
@pytest.mark.parametrize("n", [0, 1, 2, 3, 17])
def test_encoder_matches_rosbags_serializer(ros, n, make_stream):
    s = make_stream(max(n, 1))[:n]
    store = typestore(ros)
    ours = encode_event_array(s.events, 346, 260, seq=3, frame_id="cam0", stamp_us=1_234_567, ros=ros)
    msg = (store.deserialize_ros1 if ros == "ros1" else store.deserialize_cdr)(ours, "dvs_msgs/msg/EventArray")
    assert (msg.width, msg.height, len(msg.events), msg.header.frame_id) == (346, 260, n, "cam0")
    assert [(e.x, e.y, e.ts.sec * 10**6 + e.ts.nanosec // 1000, int(e.polarity)) for e in msg.events] == \
        [(int(a), int(b), int(c), int(d)) for a, b, c, d in zip(s.x, s.y, s.t, s.p)]
    again = (store.serialize_ros1 if ros == "ros1" else store.serialize_cdr)(msg, "dvs_msgs/msg/EventArray")
    assert bytes(again) == ours


@pytest.mark.parametrize("ros", ["ros1", "ros2"])
def test_write_bag_round_trip(tmp_path, make_stream, ros):
    left, right = make_stream(5000, seed=3), make_stream(4000, seed=4, t0=5)
    path = tmp_path / ("out.bag" if ros == "ros1" else "out")
    write_bag(path, {"/davis/left/events": left, "/davis/right/events": right}, t_offset_us=T0_US, ros=ros,
              events_per_message=333)
    with open(path) as rec:
        assert rec.t_offset_us == T0_US + min(left.t[0], right.t[0])  # earliest event
    with open(path, t_offset_us=T0_US) as rec:
        assert rec.events("left").equals(left) and rec.events("right").equals(right)
        assert rec.events("right", 10_000, 20_000).equals(right.window(10_000, 20_000))
    with open(path, topics=["/davis/right/events"]) as rec:
        assert rec.cameras == ("/davis/right/events",) and rec.t_offset_us == T0_US + right.t[0]


@pytest.mark.parametrize("ros", ["ros1", "ros2"])
def test_bag_writer_interleaved_chunks(tmp_path, make_stream, ros):
    left, right = make_stream(6000, seed=5), make_stream(5000, seed=6)
    path = tmp_path / ("c.bag" if ros == "ros1" else "c")
    with BagWriter(path, {"/l/events": (346, 260), "/r/events": (346, 260)}, ros=ros, events_per_message=250) as w:
        for a in range(0, 6000, 1700):
            w.append_events("/l/events", left[a:a + 1700])
            w.append_events("/r/events", right[a:a + 1700])
        with pytest.raises(RecordingError, match="time order"):
            w.append_events("/l/events", left[:5])
    with open(path, t_offset_us=0) as rec:
        assert rec.events("/l/events").equals(left) and rec.events("/r/events").equals(right)
        assert rec.events("/r/events", 30_000, 90_000).equals(right.window(30_000, 90_000))
    with pytest.raises(ZeroDivisionError):
        with BagWriter(tmp_path / "gone.bag", {"/e": (346, 260)}) as w:
            w.append_events("/e", left)
            1 / 0
    assert not (tmp_path / "gone.bag").exists()


def test_ros2_mcap_storage(tmp_path, make_stream):
    s = make_stream(1500, seed=8)
    path = tmp_path / "mcapbag"
    third_party_bag(path, "ros2", {"/events": s}, storage=rosbag2.StoragePlugin.MCAP)
    (mcap,) = path.glob("*.mcap")
    for target in (path, mcap):  # the folder or its .mcap file
        with open(target) as rec:
            back = rec.events("/events")
            np.testing.assert_array_equal(back.t + rec.t_offset_us - T0_US, s.t)
            np.testing.assert_array_equal(back.x, s.x)
            np.testing.assert_array_equal(back.p, s.p)


def test_msg_definition_is_dvs_msgs():
    assert "dvs_msgs/Event[] events" in EVENT_ARRAY_MSG


def test_bad_bags(tmp_path, make_stream):
    s = make_stream(3000)
    good = tmp_path / "good.bag"
    write_bag(good, {"/dvs/events": s})
    data = good.read_bytes()
    cases = {
        "trunc.bag": (data[: len(data) // 2], "truncated|corrupted|cannot open"),
        "magic.bag": (b"#ROSBAG V1.2\n" + data[13:], "not a ROS1 bag|content"),
        "named.npy": (data, "extension '.npy' says npy but the content is ros1"),
    }
    for name, (content, expect) in cases.items():
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(RecordingError, match=expect) as info:
            with open(p) as rec:
                rec.events(rec.cameras[0])
        assert str(p) in str(info.value)
    with pytest.raises(RecordingError, match="no EventArray topic"):
        open(good, topics=["/nope"])
    # decreasing timestamps across messages
    store = typestore("ros1")
    w = rosbag1.Writer(tmp_path / "dec.bag")
    w.open()
    c = w.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=store)
    w.write(c, 10, encode_event_array(s[1000:1100].events, 346, 260))
    w.write(c, 20, encode_event_array(s[0:100].events, 346, 260))
    w.close()
    with pytest.raises(RecordingError, match="decreases"):
        open(tmp_path / "dec.bag")
