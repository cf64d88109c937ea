"""Turns any UWB driver's messages into uwb_novelty_ekf/UwbRanges, configured by field paths.

Drivers publish their own types: a list of nodes with `id` and `dis` in metres, a list of
anchors with a distance in millimetres, one message per anchor with `anchorId` and
`range`. The adapter subscribes with rospy.AnyMsg and builds the message class from the
definition the publisher sends in its connection header (genpy.dynamic, as rosbag reads
bags), so the driver's message package need not be installed where the adapter runs.

The configuration (the node's private parameters, `AdapterConfig.from_params`) is checked
twice and refused with the parameter and the field named: its values when the node
starts, its field paths and `anchor_id_format` against the driver's message definition
(the types of its fields) as soon as that type is known (the first message, or at
start-up when `driver_type` names an installed type). Nothing is published from a message
type the configuration does not fit.
"""
import dataclasses
import math
import re
import string

import genpy
import genpy.dynamic
import genpy.message

NUMERIC_TYPES = {"float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
                 "byte", "char"}
ID_TYPES = NUMERIC_TYPES - {"float32", "float64"} | {"string"}
VALID_TYPES = NUMERIC_TYPES | {"bool"}
STAMP_SOURCES = ("header", "receipt")
# Ends every refusal of header_field: a driver without a header is the usual cause.
RECEIPT_HINT = "(for a driver without a header: stamp: receipt)"
_ARRAY = re.compile(r"^(.*)\[(\d*)\]$")


class AdapterError(ValueError):
    """A configuration the driver's messages do not fit; the message names the parameter."""


@dataclasses.dataclass
class AdapterConfig:
    """What the adapter reads from where. Paths are dot-separated field names relative to
    the message (`header.stamp`) or, for the per-range fields, to one element of the list
    at `ranges_field` (empty: the message is one range)."""

    driver_topic: str = "uwb/driver"
    driver_type: str = ""
    ranges_field: str = ""
    anchor_id_field: str = ""
    range_field: str = ""
    range_scale: float = 1.0
    valid_field: str = ""
    valid_min: float = 1.0
    anchor_id_format: str = "{}"
    stamp: str = "header"
    header_field: str = "header"
    frame_id: str = ""

    def __post_init__(self):
        self._check_values()

    @classmethod
    def from_params(cls, params):
        """From a dict of the node's private parameters; an unknown key is refused (a typo
        would otherwise leave its default in force silently)."""
        keys = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(params) - set(keys))
        if unknown:
            raise AdapterError("unknown parameter(s) %s (known: %s)" % (", ".join(unknown), ", ".join(keys)))
        return cls(**params)

    def _check_values(self):
        for key in ("anchor_id_field", "range_field"):
            if not isinstance(getattr(self, key), str) or not getattr(self, key):
                raise AdapterError("%s: required (the field path of each range's %s)" % (key, key[:-6]))
        for key in ("driver_topic", "driver_type", "ranges_field", "valid_field", "anchor_id_format",
                    "header_field", "frame_id"):
            if not isinstance(getattr(self, key), str):
                raise AdapterError("%s: must be a string, got %r" % (key, getattr(self, key)))
        if not self.driver_topic:
            raise AdapterError("driver_topic: required (the driver's topic)")
        for key in ("range_scale", "valid_min"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise AdapterError("%s: must be a finite number, got %r" % (key, value))
        if not self.range_scale > 0:
            raise AdapterError("range_scale: must be > 0 (metres per driver unit, e.g. 0.001 for mm), got %r"
                               % self.range_scale)
        if self.stamp not in STAMP_SOURCES:
            raise AdapterError("stamp: must be one of %s, got %r" % (" | ".join(STAMP_SOURCES), self.stamp))
        if self.stamp == "header" and not self.header_field:
            raise AdapterError("header_field: required with stamp: header (the path of the std_msgs/Header)")
        _check_format_shape("anchor_id_format", self.anchor_id_format)


def _check_format_shape(key, fmt):
    """The start-up check of a format of one id, before its type is known: one replacement
    field, of the id itself. An index or attribute of it ('{[0]}', '{.x}') is refused: it
    would fail on some values of any type (an empty string has no [0]), so no check by
    type could tell the format fits every message."""
    try:
        fields = [(name, spec, conversion) for _, name, spec, conversion in string.Formatter().parse(fmt)
                  if name is not None]
    except ValueError as e:
        raise AdapterError("%s: not a format (%s): %r" % (key, e, fmt))
    if len(fields) != 1:
        raise AdapterError("%s: not a format with one '{}' (the id), it has %d: %r" % (key, len(fields), fmt))
    name, spec, conversion = fields[0]
    if name and name[0] in "[.":
        raise AdapterError("%s: the id itself ('{}'), not an index or attribute of it ('{%s}'): %r"
                           % (key, name, fmt))
    if name not in ("", "0"):
        raise AdapterError("%s: the one field is the id, '{}' or '{0}', not '{%s}': %r" % (key, name, fmt))
    if "{" in spec:
        raise AdapterError("%s: nested fields in the format spec are not supported: %r" % (key, fmt))
    if conversion not in (None, "r", "s", "a"):
        raise AdapterError("%s: unknown conversion '!%s' (!r, !s or !a): %r" % (key, conversion, fmt))


def _sample_values(id_type):
    """Values of an id type (one of ID_TYPES) spanning all a format of one field can depend
    on: an empty and a non-empty string; an integer type's two ends ('{:c}' fits every
    uint8, not a negative int32)."""
    if id_type == "string":
        return ["", "A0"]
    bits = 8 if id_type in ("byte", "char") else int(re.search(r"\d+", id_type).group())
    if id_type.startswith("u") or id_type == "char":  # genpy: char is uint8, byte is int8
        return [0, 2 ** bits - 1]
    return [-2 ** (bits - 1), 2 ** (bits - 1) - 1]


def _check_format_against_type(key, fmt, path, msg_class, id_type):
    """The format parameter `key` against the type of the field `path` it formats, as the
    definition gives it: one that passes formats every value of that type, so no message
    fails on it after start-up."""
    for value in _sample_values(id_type):
        try:
            fmt.format(value)
        except Exception as e:  # whatever the format raises, the configuration is at fault
            example = "'{}', 'A{:s}'" if id_type == "string" else "'{}', 'A{:02d}'"
            raise AdapterError("%s: %r does not fit '%s' of %s (type %s): formatting %r raises %s: %s; for %s ids "
                               "e.g. %s" % (key, fmt, path, msg_class._type, id_type, value, type(e).__name__, e,
                                            id_type, example))


def _field_type(msg_class, path, key):
    """The ROS type of `path` in `msg_class` (e.g. 'float32', 'std_msgs/Header',
    'pkg/Node[]'), or AdapterError naming `key` and the fields that are there."""
    current = msg_class
    walked = []
    for name in path.split("."):
        slots = list(getattr(current, "__slots__", []))
        if name not in slots:
            where = "'%s' of %s" % (".".join(walked), msg_class._type) if walked else msg_class._type
            raise AdapterError("%s: no field '%s' in %s (its fields: %s)" % (key, name, where, ", ".join(slots) or "none"))
        slot_type = current._slot_types[slots.index(name)]
        walked.append(name)
        if len(walked) == len(path.split(".")):
            return slot_type
        if _ARRAY.match(slot_type) or "/" not in slot_type and slot_type != "Header":
            raise AdapterError("%s: '%s' of %s is %s, not a message with fields"
                               % (key, ".".join(walked), msg_class._type, slot_type))
        current = _message_class(msg_class, slot_type)


def _full_name(slot_type):
    return "std_msgs/Header" if slot_type == "Header" else slot_type


def _message_class(msg_class, slot_type):
    """The class of a nested field's type: one of the classes genpy.dynamic generated with
    `msg_class` (registered on it by Adapter.for_definition), else the installed one."""
    name = _full_name(slot_type)
    cls = getattr(msg_class, "_uwb_adapter_classes", {}).get(name) or genpy.message.get_message_class(name)
    if cls is None:
        raise AdapterError("no definition of %s (a field of %s)" % (name, msg_class._type))
    return cls


class Adapter:
    """One driver message type and one configuration: checked once, then convert()."""

    def __init__(self, config, msg_class):
        self.config = config
        self.msg_class = msg_class
        self.type = msg_class._type
        self._check_paths()

    @classmethod
    def for_definition(cls, config, type_name, definition):
        """From the publisher's connection header ('type', 'message_definition')."""
        classes = genpy.dynamic.generate_dynamic(type_name, definition)
        for c in classes.values():
            c._uwb_adapter_classes = classes
        return cls(config, classes[type_name])

    def _check_paths(self):
        c = self.config
        element = self.msg_class
        if c.ranges_field:
            list_type = _field_type(self.msg_class, c.ranges_field, "ranges_field")
            m = _ARRAY.match(list_type)
            if not m or "/" not in m.group(1):
                raise AdapterError("ranges_field: '%s' of %s is %s, not a list of messages"
                                   % (c.ranges_field, self.type, list_type))
            element = _message_class(self.msg_class, m.group(1))
        self._element_class = element
        self._check_type(element, c.range_field, "range_field", NUMERIC_TYPES)
        id_type = self._check_type(element, c.anchor_id_field, "anchor_id_field", ID_TYPES)
        _check_format_against_type("anchor_id_format", c.anchor_id_format, c.anchor_id_field, element, id_type)
        if c.valid_field:
            self._check_type(element, c.valid_field, "valid_field", VALID_TYPES)
        if c.stamp == "header":
            # A header-less type fails in the path lookup (no such field) as often as on
            # the type: both get the hint.
            try:
                t = _field_type(self.msg_class, c.header_field, "header_field")
            except AdapterError as e:
                raise AdapterError("%s %s" % (e, RECEIPT_HINT)) from None
            if _full_name(t) != "std_msgs/Header":
                raise AdapterError("header_field: '%s' of %s is %s, not a std_msgs/Header %s"
                                   % (c.header_field, self.type, t, RECEIPT_HINT))

    def _check_type(self, msg_class, path, key, allowed):
        """The type of `path`, one of `allowed`, or AdapterError naming `key`."""
        t = _field_type(msg_class, path, key)
        if t not in allowed:
            raise AdapterError("%s: '%s' of %s is %s, not one of %s"
                               % (key, path, msg_class._type, t, ", ".join(sorted(allowed))))
        return t

    def deserialize(self, buff):
        return self.msg_class().deserialize(buff)

    def convert(self, msg, receipt_stamp):
        """(stamp, frame_id, [(anchor_id, range_m)], dropped): the message's ranges in
        metres, those whose valid field is below valid_min left out (counted in dropped)."""
        c = self.config
        elements = _get(msg, c.ranges_field) if c.ranges_field else [msg]
        ranges, dropped = [], 0
        for e in elements:
            if c.valid_field and not float(_get(e, c.valid_field)) >= c.valid_min:
                dropped += 1
                continue
            anchor = _get(e, c.anchor_id_field)
            if isinstance(anchor, bytes):
                anchor = anchor.decode("utf-8", "replace")
            ranges.append((c.anchor_id_format.format(anchor), float(_get(e, c.range_field)) * c.range_scale))
        if c.stamp == "header":
            header = _get(msg, c.header_field)
            stamp, frame_id = header.stamp, header.frame_id
        else:
            stamp, frame_id = receipt_stamp, ""
        return stamp, c.frame_id or frame_id, ranges, dropped


def _get(msg, path):
    for name in path.split("."):
        msg = getattr(msg, name)
    return msg


class AdapterNode:
    """The ROS node: `driver_topic` (any type) in, `uwb/ranges` (UwbRanges) out.

    A configuration refused at start-up or by the driver's type: one FATAL naming the
    parameter and the field, nothing published, the node exits with status 1. A message
    that cannot be read (a second publisher of another type the paths do not fit, a
    corrupt buffer) or whose ranges are all invalid is not published: counted, warned
    about at most every 5 s."""

    def __init__(self, rospy_module, ranges_msg, anchor_range_msg):
        self.rospy = rospy_module
        self.UwbRanges, self.AnchorRange = ranges_msg, anchor_range_msg
        self.failed = None
        self.adapters = {}  # (type, md5sum) -> Adapter; None for one refused
        self.counts = {"published": 0, "dropped_ranges": 0, "empty_messages": 0, "unreadable_messages": 0}
        self.config = AdapterConfig.from_params(self.rospy.get_param("~", {}))
        if self.config.driver_type:
            try:
                cls = genpy.message.get_message_class(self.config.driver_type)
            except ValueError as e:  # not a name of the form pkg/Msg
                raise AdapterError("driver_type: %s is not a message type name pkg/Msg (%s)"
                                   % (self.config.driver_type, e))
            if cls is None:
                raise AdapterError("driver_type: %s is not an installed message type" % self.config.driver_type)
            self.adapters[(cls._type, cls._md5sum)] = Adapter(self.config, cls)
        self.pub = self.rospy.Publisher("uwb/ranges", self.UwbRanges, queue_size=1000)
        self.sub = self.rospy.Subscriber(self.config.driver_topic, self.rospy.AnyMsg, self.on_message,
                                         queue_size=1000, tcp_nodelay=True)
        self.rospy.loginfo("driver_adapter: %s -> %s (ranges %s, anchor id %s, range %s x %g, stamp %s)",
                           self.sub.resolved_name, self.pub.resolved_name, self.config.ranges_field or "(one per "
                           "message)", self.config.anchor_id_field, self.config.range_field,
                           self.config.range_scale, self.config.stamp)

    def adapter_for(self, msg):
        header = msg._connection_header
        key = (header["type"], header["md5sum"])
        if key not in self.adapters:
            try:
                self.adapters[key] = Adapter.for_definition(self.config, header["type"],
                                                            header["message_definition"])
            except AdapterError as e:
                if not self.adapters:  # the driver's type: the configuration is wrong
                    self.refuse(str(e))
                    return None
                self.rospy.logerr("driver_adapter: a publisher of %s on %s ignored: %s", header["type"],
                                  self.sub.resolved_name, e)
                self.adapters[key] = None
        return self.adapters[key]

    def refuse(self, reason):
        self.failed = reason
        self.sub.unregister()
        self.rospy.logfatal("driver_adapter: configuration refused, nothing published: %s", reason)
        self.rospy.signal_shutdown(reason)

    def on_message(self, msg):
        if self.failed:
            return
        receipt = self.rospy.Time.now()
        adapter = self.adapter_for(msg)
        if adapter is None:
            if not self.failed:  # refused: the FATAL is the one word on it, no WARN after it
                self.count("unreadable_messages")
            return
        try:
            stamp, frame_id, ranges, dropped = adapter.convert(adapter.deserialize(msg._buff), receipt)
        except (genpy.DeserializationError, ValueError, TypeError, AttributeError) as e:
            self.count("unreadable_messages", str(e))
            return
        self.counts["dropped_ranges"] += dropped
        if not ranges:
            self.count("empty_messages")
            return
        out = self.UwbRanges()
        out.header.stamp = stamp
        out.header.frame_id = frame_id
        out.ranges = [self.AnchorRange(anchor_id=a, range=r) for a, r in ranges]
        self.pub.publish(out)
        self.counts["published"] += 1

    def count(self, what, detail=""):
        self.counts[what] += 1
        self.rospy.logwarn_throttle(5.0, "driver_adapter: a driver message not published (%s%s); so far: %s"
                                    % (what.replace("_", " "), ": " + detail if detail else "",
                                       ", ".join("%s %d" % kv for kv in sorted(self.counts.items()))))


def main():
    """Entry point of scripts/driver_adapter."""
    import sys

    import rospy

    from uwb_novelty_ekf.msg import AnchorRange, UwbRanges

    rospy.init_node("driver_adapter")
    try:
        node = AdapterNode(rospy, UwbRanges, AnchorRange)
    except AdapterError as e:
        rospy.logfatal("driver_adapter: configuration refused, not starting: %s", e)
        rospy.sleep(0.5)  # let /rosout carry the reason
        sys.exit(1)
    rospy.spin()
    if node.failed:
        rospy.sleep(0.5)
        sys.exit(1)
