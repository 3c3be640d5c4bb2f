"""ROS 2 ``ros2msg`` schemas and fixed CDR layouts as numpy structured dtypes.
Encoding: XCDR1, little endian (the ROS 2 default); fields named pyulog-flat (``q[0]``, ``sp.x``).
"""

from __future__ import annotations

import functools
import re
import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .px4_topics import (
    PX4_PACKAGE,
    ULOG_BASIC_TYPES,
    ULOG_TO_ROS2,
    Field,
    camel_case,
    ros2_field_name,
)

#: ROS 2 primitive -> numpy dtype (``char`` is int8 as in ULog and mcap_ros2; ``byte`` uint8).
ROS2_NUMPY: dict[str, str] = {
    "bool": "?", "byte": "u1", "char": "i1", "int8": "i1", "uint8": "u1", "int16": "<i2",
    "uint16": "<u2", "int32": "<i4", "uint32": "<u4", "int64": "<i8", "uint64": "<u8",
    "float32": "<f4", "float64": "<f8",
}

#: CDR encapsulation header: CDR_LE, options 0.
CDR_HEADER = b"\x00\x01\x00\x00"

SEPARATOR = "=" * 80


def ros2msg_text(format_name: str, formats: dict[str, list[Field]]) -> str:
    """ROS 2 ``.msg`` definition (nested types appended) of a ULog format, padding dropped.

    Parameters
    ----------
    format_name:
        ULog format (uORB message) name, e.g. ``vehicle_attitude``.
    formats:
        All ULog formats by name (to resolve nested types).
    """
    sections: list[str] = []
    nested_seen: list[str] = []

    def body(name: str) -> str:
        lines = []
        for ulog_type, array_size, field_name in _ros2_fields(formats[name]):
            if ulog_type in ULOG_BASIC_TYPES:
                type_text = ULOG_TO_ROS2[ulog_type]
            elif ulog_type == "string":  # not a ULog type: for MAVLink char arrays
                type_text = "string"
            else:
                type_text = camel_case(ulog_type)
                if ulog_type not in nested_seen:
                    nested_seen.append(ulog_type)
            suffix = f"[{array_size}]" if array_size > 0 else ""
            lines.append(f"{type_text}{suffix} {field_name}")
        return "\n".join(lines) + "\n"

    sections.append(body(format_name))
    done = 0
    while done < len(nested_seen):
        nested = nested_seen[done]
        done += 1
        sections.append(f"{SEPARATOR}\nMSG: {PX4_PACKAGE}/{camel_case(nested)}\n{body(nested)}")
    return "".join(sections)


@dataclass(frozen=True)
class SchemaField:
    """One field of a ros2msg definition: ``type_name`` is a primitive, ``string`` or ``pkg/Type``."""

    type_name: str
    name: str
    array_size: int  # 0 scalar, >0 fixed array, -1 sequence (bounded or not)


@dataclass(frozen=True)
class ParsedSchema:
    """A ros2msg schema: its flat fields and fixed dtype, or ``dtype is None`` if variable."""

    name: str
    dtype: np.dtype | None
    flat_names: list[str]


def _ros2_fields(fields: list[Field]) -> list[Field]:
    """ULog fields with padding dropped and ROS 2 field names, made unique by appending ``x``."""
    out: list[Field] = []
    used: set[str] = set()
    for ulog_type, array_size, ulog_name in fields:
        if ulog_name.startswith("_padding"):
            continue
        field_name = ros2_field_name(ulog_name)
        while field_name in used:
            field_name += "x"
        used.add(field_name)
        out.append((ulog_type, array_size, field_name))
    return out


def ros2_renames(fields: list[Field]) -> dict[str, str]:
    """ROS 2 flat field name -> ULog flat field name, for every field whose name changes in the
    schema (:func:`ros2msg_text`; array elements one by one: ``a[0]``)."""
    out = {}
    kept = [f for f in fields if not f[2].startswith("_padding")]
    for (_type, size, ulog_name), (_t, _s, ros2_name) in zip(kept, _ros2_fields(fields),
                                                            strict=True):
        if ros2_name == ulog_name:
            continue
        if size:
            out.update({f"{ros2_name}[{i}]": f"{ulog_name}[{i}]" for i in range(size)})
        else:
            out[ros2_name] = ulog_name
    return out


class _Layout:
    """Primitive fields placed one after another in CDR order, each aligned to its own size."""

    def __init__(self) -> None:
        self.names: list[str] = []
        self.formats: list[str] = []
        self.offsets: list[int] = []
        self.position = 0  # relative to the end of the encapsulation header

    def place(self, element_names: list[str], np_type: str) -> None:
        """Append ``element_names`` (a scalar or a fixed array) of one primitive numpy type."""
        size = _ITEMSIZE.get(np_type) or np.dtype(np_type).itemsize
        start = (self.position + size - 1) // size * size
        count = len(element_names)
        self.names.extend(element_names)
        self.formats.extend([np_type] * count)
        self.offsets.extend(range(4 + start, 4 + start + count * size, size))
        self.position = start + count * size

    def schema(self, name: str) -> ParsedSchema:
        """The fixed layout as a structured dtype behind the 4-byte encapsulation header."""
        dtype = np.dtype({"names": ["_cdr_header", *self.names],
                          "formats": ["V4", *self.formats],
                          "offsets": [0, *self.offsets], "itemsize": 4 + self.position})
        return ParsedSchema(name, dtype, self.names)


#: ULog C type -> numpy dtype of its CDR encoding (``char`` int8, ``bool`` one byte).
_ULOG_CDR_NUMPY = {u: ROS2_NUMPY[r] for u, r in ULOG_TO_ROS2.items()}
#: Bytes of each primitive numpy type (its CDR alignment too).
_ITEMSIZE = {t: np.dtype(t).itemsize for t in ROS2_NUMPY.values()}


def fixed_layout(format_name: str, formats: dict[str, list[Field]]) -> ParsedSchema:
    """The CDR dtype of :func:`ros2msg_text`'s schema, computed from the ULog fields directly
    (same walk as :func:`parse_schema` of that text, without parsing it).

    Notes
    -----
    A message whose fields are all primitives, fixed arrays of primitives or nested messages of those
    has one fixed CDR layout (XCDR1, little endian, the ROS 2 default): a 4-byte encapsulation header
    ``00 01 00 00``, then every primitive aligned to its own size relative to the end of that header,
    arrays contiguous after aligning their first element. Such a layout is a numpy structured dtype with
    explicit offsets, so a whole topic encodes (``out[name] = column``) and decodes
    (``np.frombuffer``) in a few numpy calls. Fields are named pyulog-flat (``q[0]``, ``sp.x``).
    Strings and sequences make the layout variable: :func:`parse_schema` reports that and the reader
    falls back to a per-message decoder.
    """
    layout = _Layout()
    variable = False
    fields_of: dict[str, list[Field]] = {}  # a nested type's fields, renamed once per call

    def walk(name: str, prefix: str, depth: int) -> None:
        nonlocal variable
        if depth > 16 or name not in formats:
            variable = True
            return
        fields = fields_of.get(name)
        if fields is None:
            fields = fields_of[name] = _ros2_fields(formats[name])
        for ulog_type, array_size, field_name in fields:
            if ulog_type == "string":
                variable = True
                return
            elements = ([f"{prefix}{field_name}[{i}]" for i in range(array_size)]
                        if array_size > 0 else [prefix + field_name])
            if ulog_type in _ULOG_CDR_NUMPY:
                layout.place(elements, _ULOG_CDR_NUMPY[ulog_type])
            else:
                for element in elements:
                    walk(ulog_type, element + ".", depth + 1)
                    if variable:
                        return

    walk(format_name, "", 0)
    if variable:
        return ParsedSchema(format_name, None, [])
    return layout.schema(format_name)


_FIELD_RE = re.compile(r"^\s*([A-Za-z0-9_/]+(?:<=\d+)?)(\[(<=)?(\d*)\])?\s+([A-Za-z0-9_]+)")


def _parse_definitions(schema_name: str, text: str) -> dict[str, list[SchemaField]]:
    """Split a concatenated ros2msg text into ``{full type name: fields}``."""
    definitions: dict[str, list[SchemaField]] = {}
    parts = re.split(r"^={3,}\s*$", text, flags=re.M)
    for index, part in enumerate(parts):
        match = re.search(r"^MSG:\s+(\S+)\s*$", part, flags=re.M)
        if match:
            name = match.group(1)
            part = part[: match.start()] + part[match.end():]
        elif index == 0:
            name = schema_name
        else:
            continue
        fields: list[SchemaField] = []
        for raw_line in part.splitlines():
            line = raw_line.split("#", 1)[0].strip()
            if not line:
                continue
            match = _FIELD_RE.match(line)
            if not match:
                continue
            type_name, bracket, bounded, size, field_name = match.groups()
            rest = line[match.end():].strip()
            if rest.startswith("="):  # constant
                continue
            if bracket is None:
                array_size = 0
            elif bounded or not size:
                array_size = -1
            else:
                array_size = int(size)
            fields.append(SchemaField(type_name, field_name, array_size))
        definitions[_normalise(name)] = fields
    return definitions


def _normalise(type_name: str) -> str:
    """``pkg/msg/Type`` and ``pkg/Type`` -> ``pkg/Type``."""
    parts = type_name.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) >= 2 else type_name


def _resolve(type_name: str, package: str, definitions: dict[str, list[SchemaField]]) -> str:
    if "/" in type_name:
        return _normalise(type_name)
    return f"{package}/{type_name}"


def parse_schema(schema_name: str, text: str) -> ParsedSchema:
    """Parse a ros2msg schema into its fixed CDR dtype (or ``None`` if it has variable fields).

    Parameters
    ----------
    schema_name:
        e.g. ``px4_msgs/msg/VehicleAttitude``.
    text:
        The schema data (concatenated ros2msg).

    Notes
    -----
    The ``ros2msg`` text is the concatenated form ``ros2 bag record`` stores in MCAP: the top-level
    definition, then for each nested type a line of ``=`` and ``MSG: pkg/Type`` followed by its
    definition.
    """
    definitions = _parse_definitions(_normalise(schema_name), text)
    layout = _Layout()
    variable = False

    def walk(type_key: str, prefix: str, depth: int) -> None:
        nonlocal variable
        if depth > 16 or type_key not in definitions:
            variable = True
            return
        package = type_key.split("/")[0]
        for field in definitions[type_key]:
            base = field.type_name
            if field.array_size < 0 or base.startswith(("string", "wstring")):
                variable = True
                return
            count = max(field.array_size, 1)
            element_names = ([f"{prefix}{field.name}[{i}]" for i in range(count)]
                             if field.array_size > 0 else [prefix + field.name])
            if base in ROS2_NUMPY:
                layout.place(element_names, ROS2_NUMPY[base])
            else:
                nested = _resolve(base, package, definitions)
                for element in element_names:
                    walk(nested, element + ".", depth + 1)
                    if variable:
                        return

    walk(_normalise(schema_name), "", 0)
    if variable:
        return ParsedSchema(schema_name, None, [])
    return layout.schema(schema_name)


def encode_fixed(dtype: np.dtype, columns: dict[str, np.ndarray], count: int) -> np.ndarray:
    """Encode ``count`` messages into an array of the fixed CDR dtype (missing columns are zero).

    One-byte ``bool`` columns are copied byte for byte (ULog bools are raw bytes).

    Parameters
    ----------
    dtype:
        From :func:`parse_schema`.
    columns:
        pyulog-flat name -> array of ``count`` values.
    """
    raw = _raw_bool_dtype(dtype)
    out = np.zeros(count, dtype=raw)
    out["_cdr_header"] = np.frombuffer(CDR_HEADER, dtype="V4")[0]
    for name in dtype.names[1:]:
        column = columns.get(name)
        if column is None:
            continue
        if dtype.fields[name][0].kind == "b":
            column = np.asarray(column)
            # keep the logged byte as is (PX4 logs hold uninitialised bools such as 0x99)
            out[name] = column.view(np.uint8) if column.dtype.itemsize == 1 else column != 0
        else:
            out[name] = column
    return out.view(dtype)


@functools.lru_cache(maxsize=1024)  # one per topic format: a log has ~100
def _raw_bool_dtype(dtype: np.dtype) -> np.dtype:
    """The same layout with bool fields as uint8, so bytes are copied, not canonicalised."""
    if not any(dtype.fields[n][0].kind == "b" for n in dtype.names):
        return dtype
    formats = ["u1" if dtype.fields[n][0].kind == "b" else dtype.fields[n][0] for n in dtype.names]
    return np.dtype({"names": list(dtype.names), "formats": formats,
                     "offsets": [dtype.fields[n][1] for n in dtype.names],
                     "itemsize": dtype.itemsize})


#: ``struct`` code of each ROS 2 primitive (little endian).
_STRUCT_CODES = {"bool": "?", "byte": "B", "char": "b", "int8": "b", "uint8": "B", "int16": "h",
                 "uint16": "H", "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q",
                 "float32": "f", "float64": "d"}


def flat_message_encoder(schema_name: str, text: str) -> Callable[[dict[str, object]], bytes]:
    """CDR encoder (XCDR1, little endian) of a message made of primitives and strings only.

    The bytes are those of mcap_ros2's ``serialize_dynamic`` for the same schema: the 4-byte
    encapsulation header, each primitive aligned to its size relative to the end of that header,
    each string as a 4-byte-aligned uint32 length (UTF-8 bytes + 1), its bytes and a NUL. For the
    converters' own small schemas (:data:`flatuav.logs.conventions.EXTRA_SCHEMAS`), without
    importing mcap_ros2's message generator (a few ms of every conversion's start-up).

    Parameters
    ----------
    schema_name:
        e.g. ``flatuav_msgs/msg/LoggedMessage``.
    text:
        Its ros2msg definition (comments and constants allowed; no arrays, no nested types).

    Returns
    -------
    callable
        ``encode(message) -> bytes``; ``message`` maps every field name to its value.
    """
    fields = _parse_definitions(_normalise(schema_name), text)[_normalise(schema_name)]
    plan: list[tuple[str, struct.Struct | None, int]] = []  # (name, packer or None: string, size)
    for schema_field in fields:
        code = _STRUCT_CODES.get(schema_field.type_name)
        if schema_field.array_size != 0 or (code is None and schema_field.type_name != "string"):
            raise ValueError(f"{schema_name}: field {schema_field.name} "
                             f"({schema_field.type_name}) is not a primitive or a string")
        packer = struct.Struct("<" + code) if code else None
        plan.append((schema_field.name, packer, packer.size if packer else 4))
    length = struct.Struct("<I")

    def encode(message: dict[str, object]) -> bytes:
        out = bytearray(CDR_HEADER)
        for name, packer, size in plan:
            padding = -(len(out) - 4) % size
            if padding:
                out += bytes(padding)
            value = message[name]
            if packer is None:
                raw = value.encode("utf-8")
                out += length.pack(len(raw) + 1)
                out += raw
                out += b"\0"
            else:
                out += packer.pack(value)
        return bytes(out)

    return encode
