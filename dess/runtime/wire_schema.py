"""JSON schemas of the wire's message kinds (the MCAP recorder stores them beside each channel),
generated from the field table ``dess.runtime.wire.FIELDS`` (passed in: this module imports
nothing of dess)."""
from __future__ import annotations

_JSON_TYPE = {"int": "integer", "id": "integer", "float": "number", "bool": "boolean",
              "str": "string", "run": "string"}


def _ids_pattern(n: int) -> str:
    """A regular expression for exactly the decimal strings "1".."n" (no leading zeros)."""
    digits = len(str(n))
    if n == 10 ** (digits - 1):                          # 10, 100, ..., 10000
        return f"^([1-9][0-9]{{0,{digits - 2}}}|{n})$"
    return f"^({'|'.join(map(str, range(1, n + 1)))})$"


def json_schema(kind: str, fields, *, version: int, run_pattern: str, max_list: int,
                n_gen: int, max_step: int) -> dict:
    """The JSON schema of one message kind from its rows of ``dess.runtime.wire.FIELDS``."""
    props: dict[str, dict] = {}
    required = []
    for name, typ, req, lo, hi, desc in fields:
        if typ in _JSON_TYPE:
            p: dict = {"type": _JSON_TYPE[typ]}
            if typ == "run":
                p["pattern"] = run_pattern
            elif typ == "str":
                p["maxLength"] = 256
        elif typ == "used":       # exactly the ids 1..n_gen, as the decoder accepts them
            p = {"type": "object", "maxProperties": n_gen, "additionalProperties": False,
                 "patternProperties": {_ids_pattern(n_gen): {
                     "type": ["integer", "null"], "minimum": 0, "maximum": max_step}}}
        elif typ == "strlist":
            p = {"type": "array", "items": {"type": "string"}, "maxItems": max_list}
        elif typ == "intlist":
            p = {"type": "array", "items": {"type": "integer", "minimum": 1, "maximum": n_gen},
                 "maxItems": max_list}
        elif typ == "maplist":
            p = {"type": "array", "items": {"type": "object"}, "maxItems": max_list}
        elif typ == "floatlist":
            p = {"type": "array", "items": {"type": "number", "minimum": lo, "maximum": hi},
                 "maxItems": max_list}
            lo = hi = None
        elif typ == "map":
            p = {"type": "object"}
        else:  # pragma: no cover - table error
            raise AssertionError(typ)
        if lo is not None:
            p["minimum"] = lo
        if hi is not None:
            p["maximum"] = hi
        p["description"] = desc
        props[name] = p
        if req:
            required.append(name)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"dess/wire/v{version}/{kind}",
        "title": f"dess {kind} (wire v{version}, msgpack map)",
        "type": "object",
        "properties": props,
        "required": required,
        "additionalProperties": True,
    }
