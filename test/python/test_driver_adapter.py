"""The driver adapter's conversion and its refusals, on the fixture layouts of
test/fixtures/driver_messages (messages serialised and read back through the definition
text, as the node receives them)."""
import io
import os
import sys

import genpy
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "fixtures"))
import driver_fixtures as fx  # noqa: E402

from uwb_novelty_ekf.driver_adapter import Adapter, AdapterConfig, AdapterError  # noqa: E402

EPOCH = [("A0", 3.2171234), ("A1", 4.0009996), ("A2", 7.5), ("A3", 0.4567)]
STAMP = genpy.Time(12, 340000000)


def received(adapter, msg):
    """What the node does with a message off the wire: deserialise with the adapter's class."""
    buff = io.BytesIO()
    msg.serialize(buff)
    return adapter.deserialize(buff.getvalue())


def adapter_for(layout, **overrides):
    params = dict(fx.adapter_params(layout), **overrides)
    return Adapter.for_definition(AdapterConfig.from_params(params), fx.type_name(layout), fx.definition(layout))


@pytest.mark.parametrize("layout", fx.LAYOUTS)
def test_each_layout_gives_the_epoch_as_the_driver_reports_it(layout):
    adapter = adapter_for(layout)
    messages, expected = fx.driver_messages(layout, fx.classes(layout), STAMP, "tag0", EPOCH)
    got = [adapter.convert(received(adapter, m), genpy.Time(99)) for m in messages]
    assert len(got) == len(expected)
    for (stamp, frame, ranges, _), (e_stamp, e_frame, e_ranges) in zip(got, expected):
        assert stamp == e_stamp and frame == e_frame
        assert [a for a, _ in ranges] == [a for a, _ in e_ranges]
        assert [r for _, r in ranges] == pytest.approx([r for _, r in e_ranges], abs=1e-12)
    # Millimetres are metres after range_scale; float32 metres within their precision.
    flat = [r for _, _, ranges, _ in got for _, r in ranges]
    assert flat == pytest.approx([r for _, r in EPOCH], abs=6e-4)


def test_ranges_below_valid_min_are_left_out_and_counted():
    adapter = adapter_for("AnchorDistances")
    (msg,), _ = fx.driver_messages("AnchorDistances", fx.classes("AnchorDistances"), STAMP, "", EPOCH)
    _, _, ranges, dropped = adapter.convert(received(adapter, msg), STAMP)
    assert dropped == 1 and len(ranges) == len(EPOCH) and all(r > 0 for _, r in ranges)
    _, _, ranges, dropped = adapter_for("AnchorDistances", valid_min=95).convert(msg, STAMP)
    assert dropped == len(EPOCH) + 1 and ranges == []


def test_receipt_stamp_and_frame_id_override():
    adapter = adapter_for("Ranging", stamp="receipt", frame_id="uwb_tag")
    (msg, *_), _ = fx.driver_messages("Ranging", fx.classes("Ranging"), STAMP, "tag0", EPOCH)
    stamp, frame, ranges, _ = adapter.convert(msg, genpy.Time(99, 5))
    assert stamp == genpy.Time(99, 5) and frame == "uwb_tag" and ranges == [("A0", 3217 * 0.001)]


@pytest.mark.parametrize("layout,overrides,words", [
    ("Ranging", {"anchor_id_field": "anchorid"}, ["anchor_id_field", "no field 'anchorid'", "anchorId"]),
    ("AnchorDistances", {"range_field": "id"}, ["range_field", "'id'", "string"]),
    ("AnchorDistances", {"ranges_field": "tag_id"}, ["ranges_field", "not a list of messages"]),
    ("NodeFrame", {"ranges_field": "header"}, ["ranges_field", "std_msgs/Header", "not a list"]),
    ("NodeFrame", {"valid_field": "fp_rssi.x"}, ["valid_field", "'fp_rssi'", "float32", "not a message"]),
    ("Ranging", {"header_field": "seq"}, ["header_field", "int32", "stamp: receipt"]),
    ("NodeFrame", {"anchor_id_field": "dis"}, ["anchor_id_field", "float32"]),
])
def test_paths_the_definition_does_not_fit_are_refused_with_the_field_named(layout, overrides, words):
    with pytest.raises(AdapterError) as e:
        adapter_for(layout, **overrides)
    for w in words:
        assert w in str(e.value)


@pytest.mark.parametrize("params,words", [
    ({"range_field": "range"}, ["anchor_id_field", "required"]),
    ({"anchor_id_field": "id", "range_field": "d", "range_scale": -1.0}, ["range_scale", "> 0"]),
    ({"anchor_id_field": "id", "range_field": "d", "range_scale": "mm"}, ["range_scale", "number"]),
    ({"anchor_id_field": "id", "range_field": "d", "stamp": "now"}, ["stamp", "header | receipt"]),
    ({"anchor_id_field": "id", "range_field": "d", "anchor_id_fromat": "A{}"}, ["unknown", "anchor_id_fromat"]),
    ({"anchor_id_field": "id", "range_field": "d", "anchor_id_format": "A{1}"}, ["anchor_id_format"]),
])
def test_bad_values_are_refused_before_any_message(params, words):
    with pytest.raises(AdapterError) as e:
        AdapterConfig.from_params(params)
    for w in words:
        assert w in str(e.value)
