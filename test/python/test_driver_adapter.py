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

from uwb_novelty_ekf.driver_adapter import Adapter, AdapterConfig, AdapterError, AdapterNode  # noqa: E402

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


@pytest.mark.parametrize("layout,id_format,ids", [
    ("AnchorDistances", "{:s}", ["A0", "A1", "A2", "A3"]),  # string ids
    ("AnchorDistances", "{:>3}", [" A0", " A1", " A2", " A3"]),
    ("NodeFrame", "A{:02d}", ["A00", "A01", "A02", "A03"]),  # uint8 ids
    ("Ranging", "A{0:d}", ["A0"]),  # int32 ids, one message per anchor
    ("NodeFrame", "{:c}", ["\x00", "\x01", "\x02", "\x03"]),  # every uint8 is a character
])
def test_anchor_id_format_fitting_the_id_type_of_the_definition_gives_the_ids(layout, id_format, ids):
    adapter = adapter_for(layout, anchor_id_format=id_format)
    (msg, *_), _ = fx.driver_messages(layout, fx.classes(layout), STAMP, "", EPOCH)
    _, _, ranges, _ = adapter.convert(received(adapter, msg), STAMP)
    assert [a for a, _ in ranges] == ids


@pytest.mark.parametrize("layout,id_format,words", [
    ("AnchorDistances", "A{:02d}", ["anchor_id_format", "'id'", "string"]),  # an integer format, string ids
    ("NodeFrame", "{:s}", ["anchor_id_format", "'id'", "uint8"]),  # a string format, integer ids
    ("Ranging", "{:c}", ["anchor_id_format", "int32"]),  # not every int32 is (negative ones)
    ("NodeFrame", "{[0]}", ["anchor_id_format", "index"]),
    ("AnchorDistances", "{[0]}", ["anchor_id_format", "index"]),  # an empty id would have no [0]
    ("NodeFrame", "{.x}", ["anchor_id_format", "attribute"]),
    ("NodeFrame", "{!x}", ["anchor_id_format", "conversion"]),
    ("NodeFrame", "A", ["anchor_id_format", "one"]),  # every anchor would be 'A'
    ("NodeFrame", "{}{}", ["anchor_id_format", "one"]),
    ("NodeFrame", "{:{}}", ["anchor_id_format", "nested"]),
    ("NodeFrame", "{", ["anchor_id_format"]),
])
def test_anchor_id_format_is_checked_against_the_id_type_of_the_definition(layout, id_format, words):
    with pytest.raises(AdapterError) as e:
        adapter_for(layout, anchor_id_format=id_format)
    for w in words:
        assert w in str(e.value)


HEADERLESS_TYPE = "uwb_fixtures/RangingWithoutHeader"
HEADERLESS_DEFINITION = "int32 anchorId\nint32 range\nuint8 meta\n"


@pytest.mark.parametrize("header_field,words", [
    ("header", ["header_field", "no field 'header'", "stamp: receipt"]),
    ("meta.header", ["header_field", "'meta'", "not a message", "stamp: receipt"]),
])
def test_a_type_without_a_header_is_refused_with_the_receipt_hint(header_field, words):
    config = AdapterConfig.from_params({"anchor_id_field": "anchorId", "range_field": "range",
                                        "header_field": header_field})
    with pytest.raises(AdapterError) as e:
        Adapter.for_definition(config, HEADERLESS_TYPE, HEADERLESS_DEFINITION)
    for w in words:
        assert w in str(e.value)
    # ... and with the hint followed, the type is taken.
    config = AdapterConfig.from_params({"anchor_id_field": "anchorId", "range_field": "range", "stamp": "receipt"})
    adapter = Adapter.for_definition(config, HEADERLESS_TYPE, HEADERLESS_DEFINITION)
    msg = adapter.msg_class(anchorId=3, range=5)
    assert adapter.convert(received(adapter, msg), STAMP) == (STAMP, "", [("3", 5.0)], 0)


class FakeRospy:
    """The part of rospy AdapterNode uses, recording what the node logs and publishes."""

    AnyMsg = object

    class Time:
        @staticmethod
        def now():
            return genpy.Time(99)

    def __init__(self, params):
        self.params, self.fatal, self.warnings, self.published, self.shutdown = params, [], [], [], None

    def get_param(self, name, default):
        return dict(self.params)

    def Publisher(self, topic, msg_class, **kwargs):
        return FakeEndpoint(topic, self.published.append)

    def Subscriber(self, topic, msg_class, callback, **kwargs):
        return FakeEndpoint(topic, None)

    def loginfo(self, text, *args):
        pass

    def logerr(self, text, *args):
        pass

    def logwarn_throttle(self, period, text, *args):
        self.warnings.append(text % args if args else text)

    def logfatal(self, text, *args):
        self.fatal.append(text % args)

    def signal_shutdown(self, reason):
        self.shutdown = reason


class FakeEndpoint:
    """A rospy.Publisher or Subscriber: its name, and what publish() does."""

    def __init__(self, topic, publish):
        self.resolved_name, self.publish = topic, publish

    def unregister(self):
        pass


class FakeRanges:
    """A UwbRanges without the generated message (the workspace need not be built)."""

    def __init__(self):
        self.header = type("Header", (), {})()
        self.ranges = []


def wire_message(layout, msg):
    """msg as rospy.AnyMsg delivers it: the bytes and the publisher's connection header."""
    buff = io.BytesIO()
    msg.serialize(buff)
    any_msg = type("AnyMsg", (), {})()
    any_msg._buff = buff.getvalue()
    any_msg._connection_header = {"type": fx.type_name(layout), "md5sum": msg._md5sum,
                                  "message_definition": fx.definition(layout)}
    return any_msg


def test_a_format_the_driver_type_does_not_fit_is_the_fatal_not_unreadable_messages():
    rospy = FakeRospy(dict(fx.adapter_params("AnchorDistances"), anchor_id_format="A{:02d}"))
    node = AdapterNode(rospy, FakeRanges, lambda **kw: kw)
    (msg,), _ = fx.driver_messages("AnchorDistances", fx.classes("AnchorDistances"), STAMP, "", EPOCH)
    for _ in range(3):
        node.on_message(wire_message("AnchorDistances", msg))
    assert len(rospy.fatal) == 1 and "anchor_id_format" in rospy.fatal[0] and "string" in rospy.fatal[0]
    assert rospy.shutdown and rospy.published == [] and rospy.warnings == []
    assert node.counts["unreadable_messages"] == 0


def test_a_fitting_format_is_published_with_the_ids_it_gives():
    rospy = FakeRospy(dict(fx.adapter_params("NodeFrame"), anchor_id_format="A{:02d}"))
    node = AdapterNode(rospy, FakeRanges, lambda **kw: kw)
    (msg,), _ = fx.driver_messages("NodeFrame", fx.classes("NodeFrame"), STAMP, "tag0", EPOCH)
    node.on_message(wire_message("NodeFrame", msg))
    assert rospy.fatal == [] and len(rospy.published) == 1
    assert [r["anchor_id"] for r in rospy.published[0].ranges] == ["A00", "A01", "A02", "A03"]


@pytest.mark.parametrize("driver_type,words", [
    ("Ranging", ["driver_type", "Ranging"]),  # no package
    ("a/b/c", ["driver_type", "a/b/c"]),
    ("uwb_fixtures/NotInstalled", ["driver_type", "not an installed message type"]),
])
def test_a_driver_type_that_is_no_message_type_name_is_refused_naming_it(driver_type, words):
    with pytest.raises(AdapterError) as e:
        AdapterNode(FakeRospy(dict(fx.adapter_params("Ranging"), driver_type=driver_type)), FakeRanges, dict)
    for w in words:
        assert w in str(e.value)
