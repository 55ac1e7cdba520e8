"""The aligned record and other libraries' event arrays (issue 18).

The dtypes below are exactly those the libraries document: dv-processing's
``EventStore.numpy()`` (timestamp <i8 @ 0, x <i2 @ 8, y <i2 @ 10, polarity i1 @ 12,
itemsize 16), faery's ``EVENTS_DTYPE`` (t <u8, x <u2, y <u2, p/on bool, packed 13 bytes)
and tonic's ``make_structured_array`` (x <i2, y <i2, t <i8, p bool); where a library is
installed its own array is used too.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hybridstereo.events import (
    DAVIS346_SIZE,
    EVENT_DTYPE,
    FIELD_ALIASES,
    PACKED_EVENT_DTYPE,
    EventFormatError,
    EventStream,
    structured_fields,
)

DV_DTYPE = np.dtype({"names": ["timestamp", "x", "y", "polarity"], "formats": ["<i8", "<i2", "<i2", "i1"],
                     "offsets": [0, 8, 10, 12], "itemsize": 16})
FAERY_DTYPE = np.dtype([("t", "<u8"), ("x", "<u2"), ("y", "<u2"), (("p", "on"), "?")])
TONIC_DTYPE = np.dtype([("x", "<i2"), ("y", "<i2"), ("t", "<i8"), ("p", "?")])

T = [5, 7, 7, 40]
X = [0, 345, 12, 3]
Y = [259, 0, 4, 100]
P = [1, 0, 0, 1]


def _filled(dtype, names=("t", "x", "y", "p")):
    arr = np.zeros(4, dtype)
    for name, values in zip(names, (T, X, Y, P)):
        arr[name] = values
    return arr


def _assert_known(s: EventStream):
    assert s.t.tolist() == T and s.x.tolist() == X and s.y.tolist() == Y and s.p.tolist() == P
    assert s.events.dtype == EVENT_DTYPE and s.sensor_size == DAVIS346_SIZE and s.shape == (260, 346)


def test_record_is_aligned_16_bytes_with_the_documented_field_types():
    assert EVENT_DTYPE.itemsize == 16 and EVENT_DTYPE.isalignedstruct
    assert {k: EVENT_DTYPE.fields[k][0] for k in "xytp"} == {
        "x": np.dtype(np.uint16), "y": np.dtype(np.uint16), "t": np.dtype(np.int64), "p": np.dtype(np.uint8)}
    # dv-processing's offsets: t, x, y, p at 0, 8, 10, 12
    assert [EVENT_DTYPE.fields[k][1] for k in "txyp"] == [0, 8, 10, 12]
    assert PACKED_EVENT_DTYPE.itemsize == 13


READ_ONLY = pytest.mark.filterwarnings("ignore:The given NumPy array is not writable:UserWarning")


@READ_ONLY  # streams are read-only views; torch says so once, and shares the memory all the same
def test_torch_from_numpy_takes_every_field_without_a_copy():
    s = EventStream.from_arrays(x=X, y=Y, t=T, p=P, width=346, height=260)
    for name in "txyp":
        field = getattr(s, name)
        assert field.flags.aligned
        tensor = torch.from_numpy(field)
        assert tensor.tolist() == field.tolist()
        assert tensor.data_ptr() == field.ctypes.data  # shares memory: no copy
    with pytest.raises(ValueError):  # the old packed record could not do this
        torch.from_numpy(np.zeros(3, PACKED_EVENT_DTYPE)["x"])


def test_dv_processing_array_becomes_a_stream_in_one_call():
    _assert_known(EventStream.from_structured(_filled(DV_DTYPE, ("timestamp", "x", "y", "polarity")),
                                              sensor_size=(346, 260)))


def test_dv_processing_event_store_numpy():
    dv = pytest.importorskip("dv_processing")
    store = dv.EventStore()
    for t, x, y, p in zip(T, X, Y, P):
        store.push_back(t, x, y, bool(p))
    arr = store.numpy()
    assert arr.dtype == DV_DTYPE
    _assert_known(EventStream.from_structured(arr, 346, 260))


def test_faery_array_becomes_a_stream_in_one_call():
    arr = _filled(FAERY_DTYPE, ("t", "x", "y", "on"))
    _assert_known(EventStream.from_structured(arr, 346, 260))


def test_faery_dtype_is_the_documented_one():
    faery = pytest.importorskip("faery")
    assert faery.EVENTS_DTYPE == FAERY_DTYPE


def test_tonic_array_and_sensor_size_become_a_stream_in_one_call():
    arr = _filled(TONIC_DTYPE)
    _assert_known(EventStream.from_structured(arr, sensor_size=(346, 260, 2)))  # tonic's (W, H, P)


def test_tonic_make_structured_array():
    tonic_io = pytest.importorskip("tonic.io")
    arr = tonic_io.make_structured_array(np.array(X), np.array(Y), np.array(T), np.array(P, bool))
    _assert_known(EventStream.from_structured(arr, sensor_size=(346, 260, 2)))


def test_old_packed_layout_is_converted():
    packed = _filled(PACKED_EVENT_DTYPE)
    _assert_known(EventStream.from_structured(packed, 346, 260))
    with pytest.raises(EventFormatError, match="from_structured"):
        EventStream(packed, 346, 260)


def test_from_arrays_takes_other_libraries_field_names():
    _assert_known(EventStream.from_arrays(timestamp=T, x=X, y=Y, polarity=np.array(P, np.int8), width=346,
                                          height=260))
    _assert_known(EventStream.from_arrays(t=np.array(T, np.uint64), x=X, y=Y, on=np.array(P, bool),
                                          sensor_size=(346, 260)))


def test_only_named_conventions_are_converted():
    arr = _filled(np.dtype([("x", "<i2"), ("y", "<i2"), ("t", "<f8"), ("p", "<i2")]))  # seconds and ±1
    arr["t"] = np.array(T) / 1e6  # seconds
    arr["p"] = np.where(np.array(P) > 0, 1, -1)
    with pytest.raises(EventFormatError, match="polarity='pm1'"):
        EventStream.from_structured(arr, 346, 260, t_unit="s")
    with pytest.raises(EventFormatError, match="non-integral"):
        EventStream.from_structured(arr, 346, 260, polarity="pm1")  # seconds, not named
    _assert_known(EventStream.from_structured(arr, 346, 260, t_unit="s", polarity="pm1"))


def test_from_structured_copies_and_never_changes_its_input():
    arr = _filled(DV_DTYPE, ("timestamp", "x", "y", "polarity"))
    before = arr.copy()
    s = EventStream.from_structured(arr, 346, 260)
    assert not np.shares_memory(s.events, arr)
    np.testing.assert_array_equal(arr, before)
    ours = _filled(EVENT_DTYPE)
    assert not np.shares_memory(EventStream.from_structured(ours, 346, 260).events, ours)


@pytest.mark.parametrize("bad, message", [
    (np.zeros(2, [("x", "<u2"), ("y", "<u2"), ("t", "<i8")]), r"lacks fields \['p'\]"),
    (np.zeros(2, [("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("timestamp", "<i8"), ("p", "u1")]),
     "'t' and 'timestamp' both name 't'"),
    (np.zeros(2, np.int64), "structured array"),
])
def test_bad_structured_arrays_raise_naming_the_problem(bad, message):
    with pytest.raises(EventFormatError, match=message):
        EventStream.from_structured(bad, 346, 260)


def test_bad_values_and_arguments_raise():
    neg = _filled(DV_DTYPE, ("timestamp", "x", "y", "polarity"))
    neg["x"][2] = -1
    with pytest.raises(EventFormatError, match="field 'x' has value -1 at index 2"):
        EventStream.from_structured(neg, 346, 260)
    huge = _filled(FAERY_DTYPE, ("t", "x", "y", "on"))
    huge["t"][3] = 2**63
    with pytest.raises(EventFormatError, match="does not fit int64"):
        EventStream.from_structured(huge, 346, 260)
    with pytest.raises(EventFormatError, match="either width/height or sensor_size"):
        EventStream.from_structured(_filled(EVENT_DTYPE), 346, 260, sensor_size=(346, 260))
    with pytest.raises(EventFormatError, match="sensor_size must be"):
        EventStream.from_structured(_filled(EVENT_DTYPE), sensor_size=346)
    with pytest.raises(EventFormatError, match="exactly one of"):
        EventStream.from_arrays(x=X, y=Y, t=T, timestamp=T, p=P, width=346, height=260)
    with pytest.raises(EventFormatError, match="exactly one of"):
        EventStream.from_arrays(x=X, y=Y, t=T, width=346, height=260)


def test_structured_fields_are_views_and_aliases_cover_the_libraries():
    arr = _filled(DV_DTYPE, ("timestamp", "x", "y", "polarity"))
    fields = structured_fields(arr)
    assert all(np.shares_memory(fields[k], arr) for k in "xytp")
    assert {FIELD_ALIASES[n] for n in ("timestamp", "polarity", "on", "t", "p")} == {"t", "p"}
