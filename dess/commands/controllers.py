"""``dess controllers``: the controllers that can be named, with their parameters and defaults."""
from __future__ import annotations

import json
import sys


def _spec_list(args):
    """The controllers asked about (``module:Class`` or a name, each once, in the order given), else
    every one available: the built-ins, then those registered under dess.controllers."""
    from agents.plugins import available, resolve
    if not args.spec:
        return available()
    return [resolve(spec) for spec in dict.fromkeys(args.spec)]


def cmd_controllers(args) -> int:
    plugins = _spec_list(args)
    rows = [{"spec": p.spec, "origin": p.origin, "uses_neighbours": p.uses_neighbours,
             "linear": p.has_linear, "doc": (p.cls.__doc__ or "").strip().splitlines()[0] if p.cls.__doc__ else "",
             "parameters": [q.as_dict() for q in p.parameters],
             "scenario_fields": list(getattr(p.cls, "scenario_fields", ())) if p.builtin else [],
             "source_file": p.source, "source_sha256": p.sha256} for p in plugins]
    if args.json:
        sys.stdout.write(json.dumps({"controllers": rows, "entry_point_group": "dess.controllers"}) + "\n")
        return 0
    for r in rows:
        flags = ", ".join(x for x in ("neighbours" if r["uses_neighbours"] else "local",
                                      "linear form" if r["linear"] else "no linear form"))
        tag = f" [{r['source_sha256'][:12]}]" if r["source_sha256"] and r["origin"] != "builtin" else ""
        print(f"{r['spec']}{tag}  ({r['origin']}; {flags})  {r['doc']}")
        if tag:
            print(f"    source {r['source_file']} (SHA-256 {r['source_sha256']})")
        for q in r["parameters"]:
            d = "required" if q["required"] else f"default {q['default']!r}"
            via = f"; scenario field {q['name']}" if q["name"] in r["scenario_fields"] else ""
            print(f"    {q['name']} ({q['type']}, {d}{via})")
    print("select with --controller NAME or --controller module:Class; set parameters with --param NAME=VALUE "
          "or [control.params]; packages register under the entry-point group dess.controllers")
    return 0


def register(sub):
    p = sub.add_parser("controllers", help="the controllers available, with parameters and defaults",
                       description="List the built-in controllers and those registered under the entry-point "
                                   "group dess.controllers, with each parameter and its default. Give "
                                   "module:Class to check and describe a plug-in of your own.")
    p.add_argument("spec", nargs="*", metavar="module:Class",
                   help="describe only these (plug-ins or built-in names); default every one available")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_controllers)
