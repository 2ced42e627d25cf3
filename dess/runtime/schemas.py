"""The wire's message schemas as JSON Schema files, one per message kind: ``<kind>.schema.json``
(draft 2020-12), exported from :data:`dess.runtime.wire.SCHEMAS` - the same table
(:data:`dess.runtime.wire.FIELDS`) that drives the decoder and the MCAP channel schemas.

The repository keeps them under ``schemas/`` for people who write agents in other languages
(docs/protocol.md); a test checks the committed files equal this module's output. Regenerate::

    dess schemas --out schemas/             # or: python -m dess.runtime.schemas --out schemas/
    dess schemas --out schemas/ --check     # exit 1 if a file differs (CI)
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from dess.runtime import wire


def file_name(kind: str) -> str:
    return f"{kind}.schema.json"


def schema_texts() -> dict[str, str]:
    """``{file name: JSON text}`` of every message kind, byte-stable (sorted keys, 2-space
    indent, a final newline)."""
    return {file_name(kind): json.dumps(wire.SCHEMAS[kind], indent=2, sort_keys=True,
                                        ensure_ascii=False) + "\n"
            for kind in wire.KINDS}


def differences(out_dir) -> list[str]:
    """File names under ``out_dir`` that are missing or differ from :func:`schema_texts`."""
    out = Path(out_dir)
    bad = []
    for name, text in schema_texts().items():
        p = out / name
        try:
            same = p.read_text(encoding="utf-8") == text
        except OSError:
            same = False
        if not same:
            bad.append(name)
    return bad


def export(out_dir) -> list[Path]:
    """Write every schema file into ``out_dir`` (created), each atomically; the paths."""
    from dess.config.files import atomic_write_text
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in schema_texts().items():
        atomic_write_text(out / name, text)
        paths.append(out / name)
    return paths


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m dess.runtime.schemas",
                                description="write the wire's JSON Schema files")
    p.add_argument("--out", default="schemas", help="folder (default schemas)")
    p.add_argument("--check", action="store_true", help="only compare; exit 1 if they differ")
    a = p.parse_args(argv)
    if a.check:
        bad = differences(a.out)
        for name in bad:
            sys.stderr.write(f"{Path(a.out) / name}: differs from the wire module\n")
        return 1 if bad else 0
    for path in export(a.out):
        sys.stdout.write(f"{path}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
