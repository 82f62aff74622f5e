"""CDR encoding of messages given as mappings, through rosbags' typestore (a public API).

For a message given as a mapping (:func:`encoder_for`), the mapping's fields
are those of the .msg; a field left out takes its default (zero, empty, or a
default nested message), as ROS does. Types the typestore lacks are
registered from the definitions this package finds (:mod:`.msgdefs`).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Callable, Mapping

import numpy as np

from .errors import BagError

_DTYPES = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
           "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32, "int64": np.int64,
           "uint64": np.uint64, "float32": np.float32, "float64": np.float64}


@lru_cache(maxsize=1)  # building the store parses every Jazzy type: ~0.2 s, once a process, not per message
def typestore():
    """rosbags' typestore of ROS 2 Jazzy (its ``types`` are the message classes)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _defaults(msgtype: str, definition: str) -> dict[str, dict[str, str]]:
    """The fields' default values the ros2msg text gives (``float64 w 1``), per type (the typestore drops them)."""
    out: dict[str, dict[str, str]] = {}
    current = msgtype
    for line in definition.splitlines():
        if line.startswith("MSG: "):
            package, _, name = line[5:].strip().partition("/")
            current = f"{package}/msg/{name}"
            continue
        tokens = line.split("#", 1)[0].split()
        if len(tokens) >= 3 and "=" not in line.split("#", 1)[0]:
            out.setdefault(current, {})[tokens[1]] = " ".join(tokens[2:])
    return out


def encoder_for(msgtype: str, definition: str) -> Callable[[Mapping[str, Any]], bytes]:
    """A function from a mapping of ``msgtype`` to its CDR payload (``definition``: its ros2msg schema text)."""
    store = typestore()
    defaults = _defaults(msgtype, definition)
    if msgtype not in store.fielddefs:
        from rosbags.typesys import get_types_from_msg

        try:
            store.register(get_types_from_msg(definition, msgtype))
        except Exception as err:  # noqa: BLE001 - rosbags raises its own parse errors
            raise BagError(f"cannot build a CDR encoder for {msgtype}: {err}") from err

    def build(typename: str, data: Mapping[str, Any]) -> Any:
        _, fields = store.fielddefs[typename]
        given = defaults.get(typename, {})
        values = {}
        for name, (nodetype, details) in fields:
            value = data.get(name) if data is not None else None
            if value is None and name in given and int(nodetype) == 1:
                value = given[name].strip('"')
            values[name] = _value(nodetype, details, value)
        return store.types[typename](**values)

    def _value(nodetype, details, value):
        kind = int(nodetype)
        if kind == 1:  # BASE
            base = details[0]
            if base == "string":
                return "" if value is None else str(value)
            if value is None:
                return False if base == "bool" else 0
            if isinstance(value, (bytes, bytearray)):  # a byte field given as bytes
                return value[0]
            if base == "bool":
                return value if isinstance(value, bool) else str(value).lower() in ("true", "1")
            return float(value) if base.startswith("float") else int(value)
        if kind == 2:  # NAME: a nested message
            return build(details, value or {})
        (sub_type, sub_details), length = details
        items = [] if value is None else list(value)
        if kind == 3 and not items:
            items = [None] * length
        if int(sub_type) == 1 and sub_details[0] != "string":
            return np.array([0 if v is None else v for v in items], dtype=_DTYPES[sub_details[0]])
        return [_value(sub_type, sub_details, v) for v in items]

    def encode(message: Mapping[str, Any]) -> bytes:
        try:
            return bytes(store.serialize_cdr(build(msgtype, message), msgtype))
        except BagError:
            raise
        except Exception as err:  # noqa: BLE001 - a bad mapping is the caller's to hear about, by name
            raise BagError(f"cannot encode a {msgtype}: {type(err).__name__}: {err}") from err

    return encode
