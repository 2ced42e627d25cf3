"""The wire decoder's fast path: accept-only checks generated from the field table of
``dess.runtime.wire`` (passed in: this module imports nothing of dess), and the id strings of a
run's agents."""
from __future__ import annotations

import functools


@functools.lru_cache(maxsize=16)
def id_strs(n: int) -> frozenset:
    """The ids 1..n as the strings a key or a ``used`` map carries (exactly "1".."n": not "²",
    "01", " 3")."""
    return frozenset(str(j) for j in range(1, n + 1))


def fast_checker(kind: str, spec, plain_types: dict, run_match, max_agents: int, max_step: int,
                 max_list: int, max_str: int = 256):
    """A quick accept-only check for the flat kinds (and ``used`` maps, lists of floats,
    strings and ids, strings up to ``max_str`` characters): every field present with exactly
    its plain type and inside its range. Anything else goes to the full check
    (which accepts an int for a float, or raises the precise WireError).

    Generated from the kind's rows of ``dess.runtime.wire.FIELDS`` (``spec``) as straight-line
    code, one test per field (the hot path of every process: the agents decode each
    measurement they hear, the plant each setpoint); agent ids are checked against the ``n``
    the generated function is given (default ``max_agents``)."""
    plain = ({typ: t.__name__ for typ, t in plain_types.items()}
             | {"used": "dict", "floatlist": "list", "strlist": "list", "intlist": "list"})
    # an optional map (meas.set) is rare: present, it goes to the full check
    if any(typ not in plain and not (typ == "map" and not req) for _n, typ, req, *_r in spec):
        return None
    lines = [f"def fast(obj, run, n={max_agents}):",
             "    if type(obj) is not dict:",
             "        return None",
             "    get = obj.get"]
    required, optional = [], []
    for n, (name, typ, req, lo, hi, _desc) in enumerate(spec):
        x = f"x{n}"
        if typ == "map":                                            # optional (above)
            lines += [f"    if get({name!r}) is not None:", "        return None"]
            continue
        test = f"type({x}) is not {plain[typ]}"
        if typ == "floatlist":
            test += f" or not floats_ok({x}, {lo!r}, {hi!r})"
        elif typ == "strlist":
            test += f" or not strs_ok({x})"
        elif typ == "intlist":
            test += f" or not ids_ok({x}, n)"
        elif typ == "str":
            test += f" or len({x}) > {max_str}"
        elif typ == "id":
            test += f" or not 1 <= {x} <= n"                         # the run's agents
        elif lo is not None:
            test += f" or not {lo!r} <= {x} <= {hi!r}"             # NaN fails too
        if typ == "run":
            test += f" or ({x} != run if run is not None else not match({x}))"
        if typ == "used":
            test += f" or not used_ok({x}, n)"
        lines.append(f"    {x} = get({name!r})")
        if req:
            lines += [f"    if {test}:", "        return None"]
            required.append(f"{name!r}: {x}")
        else:
            lines += [f"    if {x} is not None and ({test}):", "        return None"]
            optional.append((name, x))
    lines.append("    out = {" + ", ".join(required) + "}")
    for name, x in optional:
        lines += [f"    if {x} is not None:", f"        out[{name!r}] = {x}"]
    lines.append("    return out")

    def used_ok(x, n: int) -> bool:
        """Accept-only check of a ``used`` map: ids "1".."n" -> a step number or nil."""
        if type(x) is not dict or len(x) > n:
            return False
        ids = id_strs(n)
        for j, s in x.items():
            if j not in ids or not (s is None or (type(s) is int and 0 <= s <= max_step)):
                return False
        return True

    def floats_ok(x: list, lo: float, hi: float) -> bool:
        """Accept-only check of a float list: at most max_list floats, each in [lo, hi]."""
        if len(x) > max_list:
            return False
        for v in x:
            if type(v) is not float or not lo <= v <= hi:
                return False
        return True

    def strs_ok(x: list) -> bool:
        """Accept-only check of a string list: at most max_list strings."""
        if len(x) > max_list:
            return False
        for v in x:
            if type(v) is not str:
                return False
        return True

    def ids_ok(x: list, n: int) -> bool:
        """Accept-only check of an id list: at most max_list ints, each in 1..n."""
        if len(x) > max_list:
            return False
        for v in x:
            if type(v) is not int or not 1 <= v <= n:
                return False
        return True

    ns = {"match": run_match, "used_ok": used_ok, "floats_ok": floats_ok, "strs_ok": strs_ok,
          "ids_ok": ids_ok}
    exec(compile("\n".join(lines), f"<dess.runtime.wire fast check: {kind}>", "exec"), ns)
    return ns["fast"]
