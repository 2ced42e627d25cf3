"""From a case file's name to its reader: ``.raw`` (PSS/E v32/33, dynamics from a ``.dyr``) and
``.m`` (MATPOWER). ``load_case_file`` is what ``plant_server.case.case_for`` calls."""
from __future__ import annotations

import dataclasses
from pathlib import Path

from dess.config.errors import UsageError

SUFFIXES = (".raw", ".m")


def load_case_file(path: str, dyr: str | None = None, strict: bool = False):
    """The Case of ``path`` with the classical machine table from ``dyr`` (PSS/E dynamic data,
    for a .raw or a MATPOWER .m whose bus numbers and machine ids it names); a record
    dess does not model is a note (a warning), or with ``strict`` a UsageError."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in SUFFIXES:
        raise UsageError(f"unknown case {path!r} (ieee39, or a PSS/E .raw or MATPOWER .m file)")
    if not p.is_file():
        raise UsageError(f"case file {path} not found")
    if suffix == ".m":                  # machine ids "1", "2", ... per bus, as PSS/E numbers them
        from plant_server.cases.matpower import read_m
        case = read_m(p)
    else:
        from plant_server.cases.psse_raw import read_raw
        case = read_raw(p)
    if not dyr:
        return case
    from plant_server.cases.dynamics import classical_table
    from plant_server.cases.psse_dyr import check_against, read_dyr
    dd = read_dyr(dyr)
    check_against(dd, case.gen_ids)
    if strict and dd.unsupported:
        raise UsageError(f"{dyr}: records dess does not model (--strict): {dd.unsupported_text()}")
    mach, notes = classical_table(case, dd.dyn, Path(dyr).name)
    return dataclasses.replace(case, mach=mach, dyn=dd.dyn, notes=tuple(dd.notes() + notes))
